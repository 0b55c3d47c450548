"""The HDVs' named drivers (``HDV_DRIVERS``): the paper's stays the default, the calibrated one
is a world option carried by its own route files, the env and the commands."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from kdqn_sumo.env import EnvConfig, RoundaboutEnv, default_route_file
from kdqn_sumo.world.scenario import HDV_DRIVERS, HDV_TYPE, MODES
from scenarios.generate import config_file, render, render_config, route_file

OTHERS = sorted(d for d in HDV_DRIVERS if d != "paper")


def _hdv_vtype(path: Path) -> dict[str, str]:
    return next(v.attrib for v in ET.parse(path).getroot().iter("vType") if v.get("id") == HDV_TYPE)


def test_the_paper_driver_is_the_default_and_adds_nothing():
    assert HDV_DRIVERS["paper"] == {} and EnvConfig().hdv_driver == "paper"
    assert EnvConfig(mode="hard").route_path == route_file("hard")  # scenarios/hard.rou.xml
    assert "calibrated" in HDV_DRIVERS


@pytest.mark.parametrize("driver", OTHERS)
@pytest.mark.parametrize("mode", sorted(MODES))
def test_each_drivers_files_are_regenerated_exactly(mode, driver):
    assert route_file(mode, driver).name == f"{mode}_{driver}.rou.xml"
    assert route_file(mode, driver).read_text() == render(mode, driver)
    assert config_file(mode, driver).read_text() == render_config(mode, driver)
    assert f'value="{mode}_{driver}.rou.xml"' in config_file(mode, driver).read_text()


@pytest.mark.parametrize("driver", OTHERS)
@pytest.mark.parametrize("mode", sorted(MODES))
def test_the_drivers_vtype_carries_its_attributes_and_nothing_else_changes(mode, driver):
    paper, other = _hdv_vtype(route_file(mode)), _hdv_vtype(route_file(mode, driver))
    assert {k: v for k, v in other.items() if k in HDV_DRIVERS[driver]} == HDV_DRIVERS[driver]
    assert {k: v for k, v in other.items() if k not in HDV_DRIVERS[driver]} == paper
    assert not set(HDV_DRIVERS[driver]) & set(paper)  # none of them overrides the paper's
    # everything but the HDV type's line is the paper's file (flows, routes, the ego)
    strip = re.compile(rf'<vType id="{HDV_TYPE}".*?/>|<!--.*?-->')
    assert strip.sub("", route_file(mode, driver).read_text()) == strip.sub(
        "", route_file(mode).read_text()
    )
    assert EnvConfig(mode=mode, hdv_driver=driver).route_path == default_route_file(mode, driver)


def test_an_unknown_driver_is_a_clear_error():
    with pytest.raises(
        ValueError,
        match=re.escape("unknown HDV driver 'bogus' (expected one of: paper, calibrated"),
    ):
        EnvConfig(hdv_driver="bogus")
    with pytest.raises(ValueError, match="hdv_driver and route_file exclude each other"):
        EnvConfig(hdv_driver="calibrated", route_file="x.rou.xml")


def test_a_custom_merge_rate_writes_the_drivers_vtype():
    env = RoundaboutEnv(mode="normal", merge_rate_veh_h=360.0, hdv_driver="calibrated",
                        inspector=False, mpc=False)  # fmt: skip
    try:
        assert env._route_path.name == "normal_custom.rou.xml"
        vt = _hdv_vtype(env._route_path)
        assert {k: vt[k] for k in HDV_DRIVERS["calibrated"]} == HDV_DRIVERS["calibrated"]
    finally:
        env.close()


def test_run_refuses_an_unknown_driver_in_one_line(cli, tmp_path):
    code, out, err = cli("run", "--hdv-driver", "bogus", "--csv", tmp_path / "x.csv")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "--hdv-driver" in err and "calibrated" in err
    assert not (tmp_path / "x.csv").exists()
    code, _, err = cli("run", "--hdv-driver", "calibrated", "--route-file", route_file("hard"),
                       "--csv", tmp_path / "x.csv")  # fmt: skip
    assert code == 2 and len(err.strip().splitlines()) == 1 and "exclude each other" in err


def test_run_with_the_calibrated_driver_records_it(cli, tmp_path):
    csv = tmp_path / "run.csv"
    code, _, err = cli(
        "run", "--mode", "hard", "--hdv-driver", "calibrated", "--policy", "idm",
        "--episodes", "1", "--seed", "3", "--csv", csv, "--no-progress",
    )  # fmt: skip
    assert code == 0, err
    env = json.loads(csv.with_suffix(".config.json").read_text())["env"]
    assert env["hdv_driver"] == "calibrated" and env["mode"] == "hard"


def test_train_records_the_driver_and_eval_and_resume_respect_it(cli, tmp_path):
    out = tmp_path / "run"
    code, _, err = cli(
        "train", "--algo", "dqn", "--hdvs", "2", "--merge-rate", "0", "--episodes", "1",
        "--hdv-driver", "calibrated", "--no-mpc", "--out", out,
    )  # fmt: skip
    assert code == 0, err
    assert json.loads((out / "config.json").read_text())["run"]["hdv_driver"] == "calibrated"
    from kdqn_sumo.cli.evaluate import load_policy

    assert load_policy(out / "checkpoint.pt").info["env_kwargs"]["hdv_driver"] == "calibrated"
    code, _, err = cli(
        "train", "--algo", "dqn", "--hdvs", "2", "--merge-rate", "0", "--episodes", "2",
        "--no-mpc", "--out", out, "--resume",
    )  # fmt: skip
    assert code == 2 and "hdv_driver='calibrated'" in err


@pytest.mark.parametrize("mode", sorted(MODES))
def test_the_calibrated_drivers_config_runs_without_collisions(mode, tmp_path):
    import subprocess

    import sumolib

    out = tmp_path / "collision.xml"
    args = [sumolib.checkBinary("sumo"), "-c", str(config_file(mode, "calibrated")), "--end", "600",
            "--collision-output", str(out), "--tripinfo-output", str(tmp_path / "t.xml"),
            "--summary-output", str(tmp_path / "s.xml"), "--seed", "1"]  # fmt: skip
    proc = subprocess.run(args, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert ET.parse(out).getroot().findall("collision") == []
