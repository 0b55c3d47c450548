"""Emergency vehicles (issue 32) in the world: the observation's marker, the demand's route file,
the CSV's columns, the aggregate, the command line's checks, and an episode in SUMO (the marker,
the ego kept out of SUMO's blue-light reactions, their time lost). The inspector's response:
test_inspector_emergency.py.
"""

from __future__ import annotations

import csv
import math
from dataclasses import replace

import numpy as np
import pytest
from scenes import G, on_ring

from kdqn_sumo.world.idm import IdmConfig
from kdqn_sumo.world.metrics import CSV_COLUMNS, EMERGENCY_COLUMNS, EpisodeCsv, EpisodeRecorder
from kdqn_sumo.world.records import VEHICLE_LENGTH
from kdqn_sumo.world.scenario import MODES, route_xml

FASTER = 3


def behind_on_ring(vid: str, ego_deg: float, lane: int, gap: float, speed: float, **kw):
    """A ring vehicle ``gap`` metres (bumper to bumper) behind a point at ``ego_deg`` on
    ``lane``."""
    back = math.degrees((gap + VEHICLE_LENGTH) / G.lane_radius(lane))
    return on_ring(vid, ego_deg - back, lane, speed, **kw)


def as_hdv(vehicles):
    return [replace(v, emergency=False) for v in vehicles]


# --- the observation -------------------------------------------------------------------------


def test_observation_marks_emergency_vehicles_as_an_opt_in_feature() -> None:
    from kdqn_sumo.env import EnvConfig
    from kdqn_sumo.world.observation import Observer

    ego = on_ring("ego", 130.0, 0, 15.0)
    hdv = behind_on_ring("hdv", 130.0, 0, 5.0, 15.0)
    ev = behind_on_ring("ev", 130.0, 0, 20.0, 20.0, emergency=True)
    plain = Observer(EnvConfig())
    marked = Observer(EnvConfig(observe_emergency=True))
    both = Observer(EnvConfig(observe_emergency=True, observe_lane=True))
    assert plain.shape == (38,) and marked.shape == (44,) and both.shape == (45,)
    o = marked.observe(ego, [ev, hdv], 0)
    slots = o[8:].reshape(6, 6)  # presence, forward, left, speed, heading, emergency
    assert slots[0, 0] == 1.0 and slots[0, 5] == 0.0  # the HDV, nearest
    assert slots[1, 0] == 1.0 and slots[1, 5] == 1.0  # the emergency vehicle
    assert not slots[2:].any()
    # without the flag the observation is exactly as before, the emergency vehicle an HDV
    p = plain.observe(ego, [ev, hdv], 0)
    assert np.array_equal(p, plain.observe(ego, as_hdv([ev, hdv]), 0))
    assert np.array_equal(p[8:].reshape(6, 5), slots[:, :5])


# --- the demand, the CSV ---------------------------------------------------------------------


def test_route_file_has_sumos_emergency_vehicles_only_with_a_rate() -> None:
    idm = IdmConfig()
    plain = route_xml(MODES["normal"], G, idm, 3.0, 6.0)
    with_ev = route_xml(replace(MODES["normal"], emergency_rate=60 / 3600), G, idm, 3.0, 6.0)
    assert 'vClass="emergency"' not in plain and "bluelight" not in plain
    assert 'vClass="emergency"' in with_ev and '"has.bluelight.device" value="true"' in with_ev
    assert with_ev.count('type="emergency"') == 12  # every entrance to every other outlet
    assert 'probability="0.005556"' in with_ev  # 60 veh/h per entrance over 3 outlets
    # the HDVs' lines are the same
    assert set(plain.splitlines()) <= set(with_ev.splitlines())


def test_csv_has_the_emergency_columns_only_with_emergency_vehicles(tmp_path) -> None:
    def row(info_extra):
        rec = EpisodeRecorder(algo="faster", mode="normal", seed=0, episode=0, phase="eval")
        rec.step(1.0, True, False, {"arrived": True, "speed": 10.0, **info_extra})
        return rec.row()

    plain = EpisodeCsv(tmp_path / "plain.csv", [row({})])
    plain.flush()
    with_ev = EpisodeCsv(
        tmp_path / "ev.csv", [row({"emergency": {"vehicles": 2, "time_lost_s": 3.21}})]
    )
    with_ev.flush()
    with open(tmp_path / "plain.csv") as fh:
        assert next(csv.reader(fh)) == list(CSV_COLUMNS)
    with open(tmp_path / "ev.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[-2:] == list(EMERGENCY_COLUMNS)
    assert rows[0]["emergency_vehicles"] == "2" and rows[0]["emergency_time_lost_s"] == "3.21"


def test_aggregate_reads_csvs_with_and_without_the_emergency_columns() -> None:
    import pandas as pd

    from kdqn_sumo.cli.aggregate import episode_metrics

    base = {c: 0 for c in ("collision", "arrived", "sim_time_s", "distance_m", "avg_speed_mps",
                           "travel_time_s", "inspector_overrides", "mpc_fallbacks", "reward")}  # fmt: skip
    old = pd.DataFrame([base, base])
    assert "eval_emergency_time_lost_s" not in episode_metrics(old)
    new = old.assign(emergency_vehicles=[1, 3], emergency_time_lost_s=[2.0, 6.0])
    m = episode_metrics(new)
    assert m["eval_emergency_vehicles_per_episode"] == 2.0
    assert m["eval_emergency_time_lost_s"] == 2.0  # 8 s over 4 vehicles


# --- the command line ------------------------------------------------------------------------


@pytest.mark.parametrize("rate", ["-1", "5000", "nan"])
def test_a_bad_emergency_rate_is_one_line_and_exit_2(cli, tmp_path, rate) -> None:
    out = tmp_path / "run.csv"
    code, _, err = cli(
        "run", "--policy", "faster", "--mode", "normal", "--episodes", "1", "--seed", "0",
        "--csv", str(out), "--emergency-rate", rate,
    )  # fmt: skip
    assert code == 2 and "emergency" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


# --- in SUMO ---------------------------------------------------------------------------------


def _episode(env, seed: int):
    obs, info = env.reset(seed=seed)
    marked, lc_modes, done = [], set(), False
    import libsumo

    while not done:
        obs, _, term, trunc, info = env.step(FASTER)
        marked.append(bool(obs[8:].reshape(6, 6)[:, 5].any()))
        if "ego" in libsumo.vehicle.getIDList():
            lc_modes.add(libsumo.vehicle.getLaneChangeMode("ego"))
        done = term or trunc
    return marked, lc_modes, info


def test_env_with_emergency_vehicles_marks_them_keeps_the_ego_ours_and_counts_time_lost() -> None:
    import gymnasium as gym

    env = gym.make(
        "kdqn_sumo/Roundabout-v0", mode="normal", emergency_rate_veh_h=600.0,
        observe_emergency=True,
    )  # fmt: skip
    try:
        assert env.observation_space.shape == (44,)
        marked, lc_modes, info = _episode(env, 4)  # (without the guard: {0, 1605})
        assert any(marked)  # SUMO's emergency vehicles are seen as such
        # SUMO's blue-light device gives the vehicles ahead of one lane-change mode 1605; the
        # ego stays on mode 0 (our controller's)
        assert lc_modes == {0}
        ev = info["emergency"]
        assert ev["vehicles"] >= 1 and ev["time_lost_s"] >= 0.0
        again = _episode(env, 4)  # the same seed, the same episode
        assert again[2]["emergency"] == ev and again[0] == marked
    finally:
        env.close()


def test_run_idm_with_emergency_vehicles_writes_their_columns(cli, tmp_path) -> None:
    out = tmp_path / "idm.csv"
    code, _, err = cli(
        "run", "--policy", "idm", "--mode", "normal", "--episodes", "2", "--seed", "0",
        "--csv", str(out), "--emergency-rate", "300", "--no-progress",
    )  # fmt: skip
    assert code == 0, err
    with open(out) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 and all(r["emergency_vehicles"] != "" for r in rows)


@pytest.mark.parametrize("kind", ["run", "train"])
def test_a_study_cell_can_set_the_emergency_flags(kind: str) -> None:
    from kdqn_sumo.cli.study_spec import spec_from_dict

    learner = {"policy": ["faster", "idm"]} if kind == "run" else {"algo": ["kdqn"]}
    raw = {
        "kind": kind, "episodes": 2, **({"eval_episodes": 2} if kind == "train" else {}),
        "grid": {**learner, "mode": ["normal"], "seed": [0], "emergency-rate": [30.0]},
        "variant": [{"name": "response"}, {"name": "no_response", "no-emergency-response": True}],
    }  # fmt: skip
    cells = spec_from_dict(raw).cells()
    argv = [c.commands()[0] for c in cells]
    assert all("--emergency-rate" in a and "30.0" in a for a in argv)
    assert sum("--no-emergency-response" in a for a in argv) == len(cells) // 2
    with pytest.raises(Exception, match="emergency"):
        spec_from_dict({**raw, "grid": {**raw["grid"], "emergency-rate": [-5.0]}}).cells()


def test_the_emergency_options_reach_training_the_checkpoint_eval_and_resume(cli, tmp_path):
    import json

    from kdqn_sumo.cli.evaluate import load_policy

    out = tmp_path / "run"
    code, _, err = cli(
        "train", "--algo", "dqn", "--mode", "normal", "--episodes", "2", "--no-mpc",
        "--emergency-rate", "300", "--observe-emergency", "--no-emergency-response",
        "--out", out,
    )  # fmt: skip
    assert code == 0, err
    run = json.loads((out / "config.json").read_text())["run"]
    assert run["emergency_rate_veh_h"] == 300.0 and run["observe_emergency"] is True
    assert run["emergency_response"] is False
    with open(out / "episodes.csv") as fh:
        assert list(EMERGENCY_COLUMNS) == next(csv.reader(fh))[-2:]
    policy = load_policy(out / "checkpoint.pt")
    kw = policy.info["env_kwargs"]
    assert (kw["emergency_rate_veh_h"], kw["observe_emergency"], kw["emergency_response"]) == (
        300.0,
        True,
        False,
    )
    assert policy.info["obs_dim"] == 44
    code, _, err = cli(
        "eval", "--checkpoint", out / "checkpoint.pt", "--episodes", "1", "--csv",
        tmp_path / "eval.csv",
    )  # fmt: skip
    assert code == 0, err
    code, _, err = cli(
        "train", "--algo", "dqn", "--mode", "normal", "--episodes", "3", "--no-mpc",
        "--out", out, "--resume",
    )  # fmt: skip
    assert code == 2 and "emergency_rate_veh_h=300.0" in err
    # a run without them records none of the three (its files keep their bytes)
    plain = tmp_path / "plain"
    code, _, err = cli(
        "train", "--algo", "dqn", "--mode", "normal", "--episodes", "1", "--no-mpc",
        "--out", plain,
    )  # fmt: skip
    assert code == 0, err
    run = json.loads((plain / "config.json").read_text())["run"]
    assert not {"emergency_rate_veh_h", "observe_emergency", "emergency_response"} & set(run)
    code, _, err = cli(
        "train", "--algo", "dqn", "--env", "CartPole-v1", "--episodes", "1",
        "--emergency-rate", "30", "--out", tmp_path / "cp",
    )  # fmt: skip
    assert code == 2 and "--emergency-rate" in err
