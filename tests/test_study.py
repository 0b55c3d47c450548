"""`kdqn-sumo study`: specs, cells, both backends, resume, failures, aggregation, provenance."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from kdqn_sumo.cli.aggregate import aggregate_study, mean_ci95
from kdqn_sumo.cli.provenance import stale_warnings
from kdqn_sumo.cli.study import REPO_ROOT, child_env, code_version, load_spec, spec_from_dict
from kdqn_sumo.errors import UserError

# Two fixed-policy cells of two short episodes each, without the safety layer (fast).
TINY = """kind = "run"
episodes = 2
[grid]
policy = ["faster", "idle"]
mode = ["normal"]
seed = [3]
[[variant]]
name = "plain"
no-inspector = true
no-mpc = true
"""

# Training cells on CartPole: a few seconds each, checkpointed, resumable.
TRAIN = """kind = "train"
episodes = 120
eval_episodes = 3
[grid]
algo = ["dqn"]
env = ["CartPole-v1"]
seed = [0, 1, 2]
"""


def _write(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _csvs(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted((folder / "cells").rglob("*.csv"))
    }


def _study(*args: str | Path, check: bool = False) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "kdqn_sumo.cli", "study", *map(str, args), "--no-progress"],
        capture_output=True,
        text=True,
        check=check,
        timeout=600,
    )


# --- the spec ------------------------------------------------------------------------------------


def test_a_grid_crossed_with_variants_gives_one_cell_per_combination(tmp_path):
    spec = load_spec(_write(tmp_path, TINY + '[[variant]]\nname = "layer"\n'))
    cells = spec.cells()
    assert len(cells) == 2 * 1 * 1 * 2
    assert len({c.id for c in cells}) == 4
    plain = [c for c in cells if c.variant == "plain"]
    assert all(c.flags["no-inspector"] is True and c.flags["no-mpc"] is True for c in plain)
    assert all("no-inspector" not in c.flags for c in cells if c.variant == "layer")
    argv = plain[0].commands()[0]
    assert argv[:1] == ["run"] and "--no-inspector" in argv and "--csv" in argv
    assert argv[argv.index("--seed") + 1] == "3" and argv[argv.index("--episodes") + 1] == "2"


def test_a_train_cell_is_a_training_then_a_greedy_evaluation_on_its_seed(tmp_path):
    cell = load_spec(_write(tmp_path, TRAIN)).cells()[1]
    train, evaluate = cell.commands()
    assert train[0] == "train" and train[train.index("--episodes") + 1] == "120"
    assert evaluate[0] == "eval" and evaluate[evaluate.index("--seed") + 1] == "1"
    assert evaluate[evaluate.index("--episodes") + 1] == "3"
    assert cell.commands(resume=True)[0][-1] == "--resume"


@pytest.mark.parametrize(
    ("text", "names"),
    [
        ('kind = "run"\nepisodes = 2\ncolour = 1\n[grid]\nseed = [0]\n', "colour"),
        ('kind = "walk"\nepisodes = 2\n[grid]\nseed = [0]\n', "kind"),
        ('kind = "run"\nepisodes = 0\n[grid]\nseed = [0]\n', "episodes"),
        ('kind = "run"\n[grid]\nseed = [0]\n', "episodes"),
        ('kind = "run"\nepisodes = 2\n[grid]\n', "grid"),
        ('kind = "run"\nepisodes = 2\n', "grid"),
        ('kind = "run"\nepisodes = 2\n[grid]\nseed = []\n', "grid.seed"),
        ('kind = "run"\nepisodes = 2\n[grid]\nspeed = [1]\n', "grid.speed"),
        ('kind = "run"\nepisodes = 2\n[grid]\ncsv = ["x.csv"]\n', "grid.csv"),
        ('kind = "run"\nepisodes = 2\n[grid]\nmode = ["normal", "jammed"]\n', "mode"),
        ('kind = "run"\nepisodes = 2\n[grid]\npolicy = ["fastest"]\n', "policy"),
        ('kind = "run"\nepisodes = 2\n[grid]\nhorizon = ["eight"]\n', "--horizon"),
        ('kind = "run"\nepisodes = 2\n[grid]\nno-mpc = [1]\n', "grid.no-mpc"),
        ('kind = "run"\nepisodes = 2\neval_episodes = 5\n[grid]\nseed = [0]\n', "eval_episodes"),
        ('kind = "train"\nepisodes = 2\n[grid]\nseed = [0]\n', "grid.algo"),
        ('kind = "train"\nepisodes = 2\n[grid]\nalgo = ["sac"]\n', "--algo"),
        (
            'kind = "run"\nepisodes = 2\n[grid]\nseed = [0]\n[[variant]]\nname = "a"\n'
            '[[variant]]\nname = "a"\n',
            "variant[1].name",
        ),
        (
            'kind = "run"\nepisodes = 2\n[grid]\nseed = [0]\n[[variant]]\nname = "a"\nseed = 1\n',
            "variant[0].seed",
        ),
        ('kind = "run"\nepisodes = 2\n[grid]\nseed = [0]\n[[variant]]\nno-mpc = true\n', "name"),
        ('kind = "run"\nepisodes = [2\n', "not valid TOML"),
    ],
)
def test_a_bad_spec_is_one_line_naming_the_key_exit_2_and_nothing_written(
    tmp_path, cli, text, names
):
    spec = _write(tmp_path, text)
    with pytest.raises(UserError) as info:
        load_spec(spec)
    assert names in str(info.value)
    out = tmp_path / "study"
    code, stdout, stderr = cli("study", spec, "--out", out)
    assert code == 2 and stdout == ""
    assert stderr.startswith("kdqn-sumo study: error:") and len(stderr.strip().splitlines()) == 1
    assert names in stderr and "Traceback" not in stderr
    assert not out.exists()


def test_bad_command_line_options_are_refused_before_anything_is_written(tmp_path, cli):
    spec = _write(tmp_path, TINY)
    for extra in (("--workers", "0"), ("--ray-address", "127.0.0.1:1")):
        code, _, stderr = cli("study", spec, "--out", tmp_path / "s", *extra)
        assert code == 2 and extra[0] in stderr
    code, _, stderr = cli("study", tmp_path / "missing.toml", "--out", tmp_path / "s")
    assert code == 2 and "missing.toml" in stderr
    assert not (tmp_path / "s").exists()


def test_path_flags_are_made_absolute_so_that_cells_can_run_in_their_own_folder(tmp_path):
    (tmp_path / "overrides.json").write_text('{"lr": 0.001}')
    text = TRAIN.replace("seed = [0, 1, 2]", 'seed = [0]\nconfig = ["overrides.json"]')
    cell = spec_from_dict(__import__("tomllib").loads(text), "spec", cwd=tmp_path).cells()[0]
    assert cell.flags["config"] == str(tmp_path / "overrides.json")
    assert "--config" not in cell.commands(resume=True)[0]  # the checkpoint has the config


def test_a_flag_value_can_name_the_cells_other_flags(tmp_path):
    # a trained policy per seed and mode: {seed} and {mode} are filled in per cell, and the cell
    # is named by the training cell the checkpoint comes from
    for mode in ("normal", "hard"):
        for seed in (0, 1):
            d = tmp_path / "cells" / f"algo-kdqn__mode-{mode}__seed-{seed}__layer"
            d.mkdir(parents=True)
            (d / "checkpoint.pt").write_bytes(b"")
    text = """
kind = "run"
episodes = 5
[grid]
policy = ["cells/algo-kdqn__mode-{mode}__seed-{seed}__layer/checkpoint.pt"]
mode = ["normal", "hard"]
seed = [0, 1]
"""
    cells = spec_from_dict(__import__("tomllib").loads(text), "spec", cwd=tmp_path).cells()
    assert len(cells) == 4
    for c in cells:
        want = tmp_path / "cells" / f"algo-kdqn__mode-{c.flags['mode']}__seed-{c.seed}__layer"
        assert c.flags["policy"] == str(want / "checkpoint.pt")
        assert c.id.startswith(f"policy-algo-kdqn__mode-{c.flags['mode']}__seed-{c.seed}__layer")
    with pytest.raises(UserError, match=r"\{world\} in a flag's value names no other flag"):
        spec_from_dict(
            __import__("tomllib").loads(text.replace("{mode}", "{world}")), "spec", cwd=tmp_path
        )


# --- running ---------------------------------------------------------------------------------


def test_a_local_study_runs_every_cell_records_it_and_aggregates(tmp_path, cli):
    spec = _write(tmp_path, TINY)
    out = tmp_path / "study"
    code, stdout, stderr = cli("study", spec, "--out", out, "--workers", "2", "--no-progress")
    assert code == 0, stderr
    record = json.loads((out / "study.json").read_text())
    assert (out / "study.toml").read_text() == TINY
    assert [c["status"] for c in record["cells"]] == ["done", "done"]
    for cell in record["cells"]:
        assert cell["seconds"] > 0 and cell["commit"] == code_version() and cell["error"] == ""
        assert cell["flags"]["mode"] == "normal" and cell["flags"]["variant"] == "plain"
        df = pd.read_csv(out / "cells" / cell["id"] / "run.csv")
        assert len(df) == 2 and set(df.algo) == {cell["flags"]["policy"]}
        assert set(df.seed) == {3}
    assert stdout.count("done ") == 2 and "summary.csv" in stdout
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary.columns) == [
        "policy", "mode", "variant", "metric", "mean", "ci95_low", "ci95_high", "n_seeds",
    ]  # fmt: skip
    assert {"eval_collision_rate", "eval_arrival_rate", "eval_speed_mps"} <= set(summary.metric)
    assert (summary.n_seeds == 1).all() and summary.ci95_low.isna().all()  # one seed: no interval
    assert "## normal mode" in (out / "summary.md").read_text()
    assert (out / "metrics_normal.png").stat().st_size > 0

    # The same command again finds every cell finished and runs none.
    code, stdout, _ = cli("study", spec, "--out", out, "--no-progress")
    assert code == 0 and "2 finished, 0 to run" in stdout and "done " not in stdout


def test_a_training_cell_keeps_its_greedy_policy_small_enough_to_commit(tmp_path, cli):
    spec = _write(tmp_path, TRAIN.replace("episodes = 120", "episodes = 20").replace(
        "seed = [0, 1, 2]", "seed = [0]"))  # fmt: skip
    out = tmp_path / "study"
    code, _, stderr = cli("study", spec, "--out", out, "--no-progress")
    assert code == 0, stderr
    cell = out / "cells" / "algo-dqn__env-CartPole-v1__seed-0"
    policy, checkpoint = cell / "policy.pt", cell / "checkpoint.pt"
    from kdqn_sumo.learning.learner import load_checkpoint

    assert set(load_checkpoint(policy)["agent"]) == {"algo", "q_net"}  # no replay, no optimizer
    assert policy.stat().st_size * 5 < checkpoint.stat().st_size
    # The policy alone evaluates to the cell's own eval.csv, episode for episode.
    code, _, stderr = cli("eval", "--checkpoint", policy, "--episodes", "3", "--seed", "0",
                          "--csv", tmp_path / "again.csv")  # fmt: skip
    assert code == 0, stderr
    assert (tmp_path / "again.csv").read_bytes() == (cell / "eval.csv").read_bytes()
    # A cell finished before policies were kept gets one when the study is run again.
    policy.unlink()
    code, stdout, _ = cli("study", spec, "--out", out, "--no-progress")
    assert code == 0 and "1 finished, 0 to run" in stdout and policy.is_file()


def test_a_different_spec_into_a_study_folder_is_refused(tmp_path, cli):
    out = tmp_path / "study"
    assert cli("study", _write(tmp_path, TINY), "--out", out, "--no-progress")[0] == 0
    before = (out / "study.json").read_bytes()
    other = _write(tmp_path, TINY.replace("seed = [3]", "seed = [4]"), "other.toml")
    code, _, stderr = cli("study", other, "--out", out)
    assert code == 2 and "holds another study" in stderr
    assert (out / "study.json").read_bytes() == before
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("mine")
    code, _, stderr = cli("study", other, "--out", tmp_path / "notes")
    assert code == 2 and "holds no study.json" in stderr


def test_a_failing_cell_is_recorded_and_the_others_go_on(tmp_path, cli):
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"not a checkpoint")
    text = TINY.replace('policy = ["faster", "idle"]', f'policy = ["faster", "{bad}"]')
    out = tmp_path / "study"
    code, _, stderr = cli("study", _write(tmp_path, text), "--out", out, "--no-progress")
    assert code == 1
    cells = {c["flags"]["policy"]: c for c in json.loads((out / "study.json").read_text())["cells"]}
    assert cells["faster"]["status"] == "done"
    failed = cells[str(bad)]
    assert failed["status"] == "failed" and "broken.pt" in failed["error"]
    assert "1 cell(s) failed" in stderr and failed["id"] in stderr
    assert (out / "summary.csv").is_file()  # the finished cells are still aggregated


def test_ray_and_local_backends_write_the_same_cells_byte_for_byte(tmp_path):
    if not os.environ.get("CI"):
        pytest.importorskip("ray")
    spec = _write(tmp_path, TINY)
    local = _study(spec, "--out", tmp_path / "local", "--workers", "2", check=True)
    ray_run = _study(spec, "--out", tmp_path / "ray", "--workers", "2", "--backend", "ray")
    assert ray_run.returncode == 0, ray_run.stderr
    assert "ray, 2 workers" in ray_run.stdout and "local, 2 workers" in local.stdout
    assert _csvs(tmp_path / "local") == _csvs(tmp_path / "ray") and _csvs(tmp_path / "ray")
    for name in ("run.config.json",):
        for cell in (tmp_path / "local" / "cells").iterdir():
            assert (cell / name).read_bytes() == (
                tmp_path / "ray" / "cells" / cell.name / name
            ).read_bytes()


@pytest.mark.slow
def test_an_interrupted_study_resumes_to_the_same_csvs_as_an_uninterrupted_one(tmp_path):
    spec = _write(tmp_path, TRAIN)
    whole = tmp_path / "whole"
    _study(spec, "--out", whole, "--workers", "1", check=True)

    out = tmp_path / "parts"
    proc = subprocess.Popen(
        [sys.executable, "-m", "kdqn_sumo.cli", "study", str(spec), "--out", str(out),
         "--workers", "1", "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    record = out / "study.json"
    while time.monotonic() < deadline:  # wait for one finished cell and the next one started
        if (
            record.is_file()
            and '"done"' in record.read_text()
            and any(
                (c / "episodes.csv").is_file() and not (c / "eval.csv").is_file()
                for c in (out / "cells").iterdir()
            )
        ):
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "run the same command to resume" in stderr
    statuses = [c["status"] for c in json.loads(record.read_text())["cells"]]
    assert statuses.count("done") >= 1 and "pending" in statuses and "failed" not in statuses
    interrupted = [c for c in (out / "cells").iterdir() if not (c / "eval.csv").is_file()]
    assert any((c / "checkpoint.pt").is_file() for c in interrupted)  # saved on the way out

    again = _study(spec, "--out", out, "--workers", "1", check=True)
    assert f"{statuses.count('done')} finished" in again.stdout
    assert _csvs(out) == _csvs(whole) and len(_csvs(whole)) == 6
    logs = "".join((c / "cell.log").read_text() for c in interrupted)
    assert "--resume" in logs


# --- aggregation -------------------------------------------------------------------------------


def _fake_run_cell(
    folder: Path, collisions: list[int], distance: float, time_s: float, reward: float = 1.0
) -> None:
    folder.mkdir(parents=True)
    n = len(collisions)
    pd.DataFrame(
        {
            "algo": "faster", "mode": "hard", "seed": 0, "episode": range(n), "phase": "eval",
            "steps": 10, "sim_time_s": time_s, "reward": reward, "collision": collisions,
            "arrived": [1 - c for c in collisions], "truncated": 0, "avg_speed_mps": 99.0,
            "travel_time_s": [time_s if c == 0 else "" for c in collisions],
            "lane_changes": 0, "inspector_overrides": 2, "mpc_fallbacks": 1, "min_ttc_s": 3.0,
            "mpc_solves": 10, "distance_m": distance,
        }
    ).to_csv(folder / "run.csv", index=False)  # fmt: skip


def _fake_study(tmp_path: Path, commit: str) -> Path:
    out = tmp_path / "fake"
    spec = {"kind": "run", "episodes": 4, "grid": {"policy": ["faster"], "mode": ["hard"],
            "seed": [0, 1, 2]}, "variant": []}  # fmt: skip
    cells = []
    for seed, coll in enumerate(([0, 0, 0, 1], [0, 1, 1, 0], [0, 0, 0, 0])):
        cid = f"policy-faster__mode-hard__seed-{seed}"
        _fake_run_cell(
            out / "cells" / cid, coll, distance=100.0 * (seed + 1), time_s=10.0, reward=seed + 1
        )
        cells.append({"id": cid, "flags": {"policy": "faster", "mode": "hard", "seed": seed},
                      "status": "done", "seconds": 1.0, "commit": commit, "error": ""})  # fmt: skip
    (out / "study.json").write_text(json.dumps({"format": "x", "spec": spec, "cells": cells}))
    return out


def test_the_summary_is_the_mean_and_t_interval_over_seeds(tmp_path):
    out = _fake_study(tmp_path, code_version())
    aggregate_study(out)
    s = pd.read_csv(out / "summary.csv").set_index("metric")
    t975 = 4.302652729911275  # Student's t, 0.975 quantile, 2 degrees of freedom
    # rewards 1, 2, 3 (unbounded): mean 2, sd 1
    row = s.loc["eval_reward"]
    assert row["mean"] == pytest.approx(2.0)
    assert row["ci95_low"] == pytest.approx(2.0 - t975 / math.sqrt(3), rel=1e-5)
    assert row["ci95_high"] == pytest.approx(2.0 + t975 / math.sqrt(3), rel=1e-5)
    assert row["n_seeds"] == 3 and row["policy"] == "faster" and row["mode"] == "hard"
    # collision rates 25 %, 50 %, 0 %: mean 25, sd 25; the interval is clipped at 0 %
    half = t975 * 25.0 / math.sqrt(3)
    row = s.loc["eval_collision_rate"]
    assert row["mean"] == pytest.approx(25.0) and row["ci95_low"] == 0.0
    assert row["ci95_high"] == pytest.approx(25.0 + half, rel=1e-5)
    # pooled speed: distance over time, not the per-episode average column
    assert s.loc["eval_speed_mps", "mean"] == pytest.approx((10 + 20 + 30) / 3)
    assert s.loc["eval_mean_speed_mps", "mean"] == pytest.approx(99.0)
    assert s.loc["eval_mpc_fallback_rate", "mean"] == pytest.approx(10.0)
    assert s.loc["eval_overrides_per_episode", "mean"] == pytest.approx(2.0)
    assert s.loc["eval_travel_time_s", "mean"] == pytest.approx(10.0)
    md = (out / "summary.md").read_text()
    assert "## hard mode" in md and f"25.00 [0.00, {25 + half:.2f}]" in md


def test_report_on_a_study_aggregates_it_in_place_and_warns_of_older_code(tmp_path, cli):
    out = _fake_study(tmp_path, "0" * 40)
    assert stale_warnings(json.loads((out / "study.json").read_text()))
    code, stdout, stderr = cli("report", out)
    assert code == 0 and (out / "summary.csv").is_file() and "Study summary" in stdout
    assert "older code" in stderr and "older code" in (out / "summary.md").read_text()
    fresh = _fake_study(tmp_path / "b", code_version())
    code, _, stderr = cli("report", fresh)
    assert code == 0 and "older code" not in stderr


@given(st.lists(st.floats(-1e6, 1e6), min_size=2, max_size=30))
def test_the_interval_is_centred_on_the_mean_and_holds_it(values):
    mean, low, high, n = mean_ci95(values)
    assert n == len(values)
    assert mean == pytest.approx(float(np.mean(values)), abs=1e-6)
    assert low <= mean + 1e-9 and mean <= high + 1e-9
    assert (high - mean) == pytest.approx(mean - low, abs=1e-6)
    if max(values) == min(values):
        assert high - low == pytest.approx(0.0, abs=1e-9)


def test_no_finite_value_gives_no_mean():
    assert math.isnan(mean_ci95([math.nan])[0]) and mean_ci95([])[3] == 0


def test_a_rate_interval_is_clipped_to_0_100_percent(tmp_path):
    out = _fake_study(tmp_path, code_version())
    for cell in (out / "cells").iterdir():  # collisions 0, 0 and 1 in 4: mean 8.3 %, sd 14.4 %
        df = pd.read_csv(cell / "run.csv")
        df["collision"] = [0, 0, 0, 1] if cell.name.endswith("0") else [0, 0, 0, 0]
        df.to_csv(cell / "run.csv", index=False)
    aggregate_study(out)
    row = pd.read_csv(out / "summary.csv").set_index("metric").loc["eval_collision_rate"]
    assert row["ci95_low"] == 0.0 and row["mean"] == pytest.approx(25.0 / 3)
    assert row["ci95_high"] == pytest.approx(25.0 / 3 + 4.302652729911275 * 14.433756 / 3**0.5)


def test_traffic_measures_are_aggregated_and_drawn_against_density(tmp_path):
    out = _fake_study(tmp_path, code_version())
    for k, cell in enumerate(sorted((out / "cells").iterdir())):
        df = pd.read_csv(cell / "run.csv")
        df["ring_density_veh_per_km"] = 20.0 * (k + 1)
        df["ring_flow_veh_per_h"] = 1000.0 * (k + 1)
        df["ring_speed_mps"] = 10.0
        # one episode may lack it: the mean is over those that have it
        df["entry_wait_s"] = [4.0] + [np.nan] * (len(df) - 1)
        df.to_csv(cell / "run.csv", index=False)
    paths = aggregate_study(out)
    s = pd.read_csv(out / "summary.csv").set_index("metric")
    assert s.loc["ring_density_veh_per_km", "mean"] == pytest.approx(40.0)
    assert s.loc["ring_flow_veh_per_h", "mean"] == pytest.approx(2000.0)
    assert s.loc["entry_wait_s", "mean"] == pytest.approx(4.0)
    assert out / "density.png" in paths and (out / "density.png").stat().st_size > 0


def test_the_summary_counts_the_ego_collisions_by_sumos_role_and_type(tmp_path):
    out = _fake_study(tmp_path, code_version())
    # seed 0: one collision (episode 3), seed 1: two (episodes 1, 2), seed 2: none
    for cid, roles in (("policy-faster__mode-hard__seed-0", ["", "", "", "victim"]),
                       ("policy-faster__mode-hard__seed-1", ["", "collider", "victim", ""])):  # fmt: skip
        path = out / "cells" / cid / "run.csv"
        df = pd.read_csv(path)
        df["collision_role"] = roles
        df["collision_type"] = [
            ("collision" if r == "victim" else "side") if r else "" for r in roles
        ]
        df.to_csv(path, index=False)
    aggregate_study(out)
    table = pd.read_csv(out / "collisions.csv")
    got = {(r.collision_role, r.collision_type): r.episodes for r in table.itertuples()}
    assert got == {("victim", "collision"): 2, ("collider", "side"): 1}
    md = (out / "summary.md").read_text()
    assert (
        "## Ego collisions (SUMO's record)" in md
        and "| faster | hard | victim | collision | 2 |" in md
    )


def test_a_commit_marked_behaviour_unchanged_does_not_make_cells_stale(tmp_path):
    from kdqn_sumo.cli.provenance import behaviour_changes

    def git(*argv):
        return subprocess.run(
            ["git", "-C", str(tmp_path), *argv], capture_output=True, text=True, check=True
        ).stdout.strip()

    def commit(path, text, message):
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text(text)
        git("add", path)
        git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", message)
        return git("rev-parse", "HEAD")

    git("init", "-q")
    base = commit("kdqn_sumo/env.py", "a = 1\n", "the env")
    commit("kdqn_sumo/env.py", "a = 1  # moved\n", "a refactor\n\nBehaviour: unchanged")
    commit("kdqn_sumo/cli/report.py", "b = 2\n", "the report (result-neutral)")
    commit("kdqn_sumo/world/drawing.py", "d = 2\n", "the drawing (result-neutral)")
    # a result-neutral module at its path before the sub-packages (a cell's older history)
    commit("kdqn_sumo/report.py", "b = 3\n", "the report at its old path")
    commit("kdqn_sumo/cli.py", "c = 1\n", "the dispatcher at its old path")
    commit("kdqn_sumo/cli/__init__.py", "c = 2\n", "the dispatcher")
    assert behaviour_changes(base, tmp_path) == []
    changed = commit("kdqn_sumo/env.py", "a = 2\n", "a new rule")
    assert behaviour_changes(base, tmp_path) == [changed]
    # not an ancestor of HEAD: the trees are compared
    git("checkout", "-q", "--orphan", "other")
    other = commit("kdqn_sumo/env.py", "a = 2\n", "elsewhere")
    git("checkout", "-q", changed)
    assert behaviour_changes(other, tmp_path) == []
    git("checkout", "-q", base)
    assert behaviour_changes(other, tmp_path) == [f"{other}..HEAD"]


def _measured(out: Path, density: float) -> None:
    for cell in (out / "cells").iterdir():
        df = pd.read_csv(cell / "run.csv")
        df["ring_density_veh_per_km"] = density
        df["ring_flow_veh_per_h"] = 50.0 * density
        df["ring_speed_mps"] = 10.0
        df["entry_wait_s"] = 2.0
        df.to_csv(cell / "run.csv", index=False)


def _as_checkpoint_policy(out: Path, template: str) -> None:
    """Make the fake study's policy a checkpoint per seed, as studies/density_kdqn.toml has."""
    record = json.loads((out / "study.json").read_text())
    record["spec"]["grid"]["policy"] = [template]
    for c in record["cells"]:
        c["flags"]["policy"] = template.replace("{seed}", str(c["flags"]["seed"]))
    (out / "study.json").write_text(json.dumps(record))


def test_a_checkpoint_per_seed_groups_as_one_policy_named_by_its_training_cell(tmp_path):
    out = _fake_study(tmp_path, code_version())
    _as_checkpoint_policy(out, "/x/cells/seed-{seed}__mode-hard__algo-kdqn__layer/policy.pt")
    aggregate_study(out)
    s = pd.read_csv(out / "summary.csv")
    assert set(s["policy"]) == {"mode-hard__algo-kdqn__layer"} and set(s["n_seeds"]) == {3}


def test_report_of_several_studies_puts_their_groups_side_by_side(tmp_path, cli):
    ref = _fake_study(tmp_path / "ref", code_version())
    trained = _fake_study(tmp_path / "trained", code_version())
    _as_checkpoint_policy(trained, "/x/cells/seed-{seed}__mode-normal__algo-kdqn__layer/policy.pt")
    _measured(ref, 20.0)
    _measured(trained, 30.0)
    code, stdout, _ = cli("report", ref, trained, "--out", tmp_path / "both")
    assert code == 0, stdout
    s = pd.read_csv(tmp_path / "both" / "summary.csv")
    density = s[s["metric"] == "ring_density_veh_per_km"].set_index("policy")["mean"]
    assert density.to_dict() == {"faster": 20.0, "mode-normal__algo-kdqn__layer": 30.0}
    assert (tmp_path / "both" / "density.png").stat().st_size > 0
    assert str(ref) in (tmp_path / "both" / "summary.md").read_text()
    assert not (ref / "summary.csv").exists()  # each study's own report is left alone
    code, _, stderr = cli("report", ref, trained, "--out", tmp_path / "x", "--against", ref)
    assert code == 2 and "one study" in stderr


# --- reusing the cells of another study -----------------------------------------------------------


def test_reuse_adopts_only_finished_cells_that_ran_the_same_commands(tmp_path):
    from kdqn_sumo.cli.study import StudyState, reuse_finished

    src = _fake_study(tmp_path, "a" * 40)  # run cells: faster, hard, seeds 0-2, 4 episodes
    record = json.loads((src / "study.json").read_text())
    record["cells"][1]["status"] = "pending"  # seed 1 did not finish there
    for cell in (src / "cells").iterdir():
        (cell / "run.config.json").write_text("{}")  # a finished run cell has both files
    (src / "study.json").write_text(json.dumps(record))
    spec = spec_from_dict({"kind": "run", "episodes": 4,
                           "grid": {"seed": [0, 1, 2], "mode": ["hard"], "policy": ["faster"]},
                           "variant": [{"name": "full"}, {"name": "T3", "horizon": 3}]})  # fmt: skip
    out = tmp_path / "ablation"
    out.mkdir()
    state = StudyState.open(out, spec)
    adopted = reuse_finished(state, [src])
    assert adopted == ["seed-0__mode-hard__policy-faster__full",
                       "seed-2__mode-hard__policy-faster__full"]  # fmt: skip
    rec = state.records[adopted[0]]
    assert rec["status"] == "done" and rec["commit"] == "a" * 40
    assert rec["reused_from"] == os.path.join(
        "..", "fake", "cells", "policy-faster__mode-hard__seed-0"
    )
    assert state.finished(adopted[0]) and not state.finished(
        "seed-1__mode-hard__policy-faster__full"
    )
    copied = (out / "cells" / adopted[0] / "run.csv").read_bytes()
    assert copied == (src / "cells" / "policy-faster__mode-hard__seed-0" / "run.csv").read_bytes()
    saved = json.loads((out / "study.json").read_text())
    assert sum(c["status"] == "done" for c in saved["cells"]) == 2
    assert reuse_finished(state, [src]) == []  # nothing left to adopt
    with pytest.raises(UserError, match="not a readable study"):
        reuse_finished(state, [tmp_path / "nowhere"])


def test_remake_stale_sets_aside_only_the_matching_cells_older_code_made(tmp_path):
    from kdqn_sumo.cli.study import StudyState, set_aside_stale, spec_from_dict

    out = _fake_study(tmp_path, code_version())
    record = json.loads((out / "study.json").read_text())
    for c in record["cells"][:2]:
        c["commit"] = "0" * 40  # seeds 0 and 1: code that is not this one's history
    (out / "study.json").write_text(json.dumps(record))
    for cell in (out / "cells").iterdir():
        (cell / "run.config.json").write_text("{}")
    before = {c: (out / "cells" / c / "run.csv").read_bytes() for c in os.listdir(out / "cells")}
    spec = spec_from_dict(record["spec"])
    state = StudyState.open(out, spec)
    assert set_aside_stale(state, ["*seed-[12]"]) == [
        ("policy-faster__mode-hard__seed-1", out / "0000000" / "cells"
         / "policy-faster__mode-hard__seed-1"),
    ]  # fmt: skip
    # seed 0: stale but not asked for; seed 2: asked for but made by this code
    assert state.finished("policy-faster__mode-hard__seed-0")
    assert state.finished("policy-faster__mode-hard__seed-2")
    assert not state.finished("policy-faster__mode-hard__seed-1")
    saved = {c["id"]: c for c in json.loads((out / "study.json").read_text())["cells"]}
    assert saved["policy-faster__mode-hard__seed-1"]["status"] == "pending"
    archive = json.loads((out / "0000000" / "study.json").read_text())
    assert archive["spec"] == record["spec"]
    assert [c["status"] for c in archive["cells"]] == ["pending", "done", "pending"]
    assert archive["cells"][1] == record["cells"][1]
    moved = out / "0000000" / "cells" / "policy-faster__mode-hard__seed-1" / "run.csv"
    assert moved.read_bytes() == before["policy-faster__mode-hard__seed-1"]
    assert aggregate_study(out / "0000000")  # a study record of its own
    # A second cell of the same commit joins the archive; one already there is not overwritten.
    assert [c for c, _ in set_aside_stale(state, ["*"])] == ["policy-faster__mode-hard__seed-0"]
    assert sum(c["status"] == "done" for c in
               json.loads((out / "0000000" / "study.json").read_text())["cells"]) == 2  # fmt: skip
    (out / "cells" / "policy-faster__mode-hard__seed-1").mkdir()
    (out / "cells" / "policy-faster__mode-hard__seed-1" / "run.csv").write_text("x")
    (out / "cells" / "policy-faster__mode-hard__seed-1" / "run.config.json").write_text("{}")
    state.records["policy-faster__mode-hard__seed-1"].update(status="done", commit="0" * 40)
    with pytest.raises(UserError, match="already exists"):
        set_aside_stale(state, ["*"])
    assert moved.read_bytes() == before["policy-faster__mode-hard__seed-1"]
    assert state.finished("policy-faster__mode-hard__seed-1")


def test_remake_stale_makes_the_cells_again_and_reuse_skips_stale_ones(tmp_path, cli):
    from kdqn_sumo.cli.study import StudyState, reuse_finished, spec_from_dict

    spec = _write(tmp_path, TINY)
    out = tmp_path / "study"
    assert cli("study", spec, "--out", out, "--no-progress")[0] == 0
    record = json.loads((out / "study.json").read_text())
    old = {c["id"]: (out / "cells" / c["id"] / "run.csv").read_bytes() for c in record["cells"]}
    for c in record["cells"]:
        c["commit"] = "0" * 40
    (out / "study.json").write_text(json.dumps(record))
    idle = next(c for c in old if "idle" in c)

    # --reuse with --remake-stale adopts no stale cell of the source
    other = tmp_path / "other"
    other.mkdir()
    state = StudyState.open(other, spec_from_dict(record["spec"]))
    assert reuse_finished(state, [out], fresh=["*"]) == []
    assert len(reuse_finished(state, [out])) == 2  # (without it, it does)

    code, stdout, stderr = cli("study", spec, "--out", out, "--no-progress",
                               "--remake-stale", "policy-idle*")  # fmt: skip
    assert code == 0, stderr
    assert f"stale   {idle}  set aside in 0000000" in stdout
    assert "1 finished, 1 to run" in stdout
    cells = {c["id"]: c for c in json.loads((out / "study.json").read_text())["cells"]}
    assert cells[idle]["commit"] == code_version() and cells[idle]["status"] == "done"
    assert next(c["commit"] for i, c in cells.items() if i != idle) == "0" * 40
    # made again by the same code from the same seed: the same episodes
    assert (out / "cells" / idle / "run.csv").read_bytes() == old[idle]
    assert (out / "0000000" / "cells" / idle / "run.csv").read_bytes() == old[idle]
    code, stdout, _ = cli("study", spec, "--out", out, "--no-progress", "--remake-stale")
    assert code == 0 and "1 finished, 1 to run" in stdout and "set aside" in stdout


def test_training_curves_put_the_variants_in_rows_of_panels(tmp_path):
    """The comparison's layout: one line per algorithm, one row of panels per variant (with the
    layer and plain differ in scale); one row when only the algorithm varies."""
    import matplotlib.image

    def fake(out: Path, variants: list[str]) -> Path:
        cells = []
        for algo in ("kdqn", "dqn"):
            for variant in variants:
                for seed in (0, 1):
                    cid = f"seed-{seed}__algo-{algo}__{variant}"
                    _fake_run_cell(out / "cells" / cid, [0, 1, 0, 0], 100.0, 10.0)
                    run = pd.read_csv(out / "cells" / cid / "run.csv")
                    run.to_csv(out / "cells" / cid / "eval.csv", index=False)
                    run.assign(phase="train").to_csv(out / "cells" / cid / "episodes.csv")
                    cells.append({"id": cid, "status": "done", "seconds": 1.0, "error": "",
                                  "commit": code_version(), "flags": {"seed": seed, "algo": algo,
                                  "mode": "hard", "variant": variant}})  # fmt: skip
        spec = {"kind": "train", "episodes": 4, "grid": {"seed": [0, 1], "mode": ["hard"],
                "algo": ["kdqn", "dqn"]}, "variant": [{"name": v} for v in variants]}  # fmt: skip
        (out / "study.json").write_text(json.dumps({"format": "x", "spec": spec, "cells": cells}))
        aggregate_study(out)
        return out / "training_hard.png"

    two = matplotlib.image.imread(fake(tmp_path / "a", ["layer", "plain"]))
    one = matplotlib.image.imread(fake(tmp_path / "b", ["layer"]))
    assert two.shape[1] == one.shape[1] and two.shape[0] > 1.8 * one.shape[0]


def test_the_density_plot_draws_no_line_for_a_group_no_study_has(tmp_path, cli, monkeypatch):
    """Side by side, a study run in one world only must not add the other world's empty lines
    (the pivot of the long table holds every combination of keys)."""
    import matplotlib.axes

    labels = []
    real = matplotlib.axes.Axes.errorbar
    monkeypatch.setattr(matplotlib.axes.Axes, "errorbar",
                        lambda self, *a, **k: labels.append(k.get("label")) or real(self, *a, **k))  # fmt: skip
    ref = _fake_study(tmp_path / "ref", code_version())
    record = json.loads((ref / "study.json").read_text())  # the reference in two worlds
    record["spec"]["grid"]["world"] = ["paper", "physical"]
    for i, c in enumerate(record["cells"]):
        c["flags"]["world"] = "paper" if i < 2 else "physical"
    (ref / "study.json").write_text(json.dumps(record))
    trained = _fake_study(tmp_path / "trained", code_version())
    _as_checkpoint_policy(trained, "/x/cells/seed-{seed}__mode-normal__algo-kdqn__layer/policy.pt")
    record = json.loads((trained / "study.json").read_text())  # the trained policy in one
    record["spec"]["grid"]["world"] = ["paper"]
    for c in record["cells"]:
        c["flags"]["world"] = "paper"
    (trained / "study.json").write_text(json.dumps(record))
    _measured(ref, 20.0)
    _measured(trained, 30.0)
    code, stdout, _ = cli("report", ref, trained, "--out", tmp_path / "both")
    assert code == 0, stdout
    assert {x for x in labels if not str(x).startswith("_")} == {"faster world=paper", "faster world=physical",
                           "mode-normal__algo-kdqn__layer world=paper"}  # fmt: skip


def test_a_cells_commands_import_the_package_whose_commit_the_study_records(tmp_path, monkeypatch):
    # Another kdqn_sumo earlier on the path (as an editable install of the main checkout is
    # for a study run from a worktree) is not what the cell runs: this process's package is.
    other = tmp_path / "elsewhere" / "kdqn_sumo"
    other.mkdir(parents=True)
    (other / "__init__.py").write_text("")
    monkeypatch.setenv("PYTHONPATH", str(other.parent))
    out = subprocess.run(
        [sys.executable, "-c", "import kdqn_sumo; print(kdqn_sumo.__file__)"],
        cwd=tmp_path, env=child_env(), capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    assert Path(out) == REPO_ROOT / "kdqn_sumo" / "__init__.py"
    assert child_env()["PYTHONPATH"].split(os.pathsep) == [str(REPO_ROOT), str(other.parent)]


@pytest.mark.parametrize(
    "spec", sorted((REPO_ROOT / "studies").glob("*.toml")), ids=lambda p: p.stem
)
def test_every_committed_spec_parses_into_cells(spec: Path) -> None:
    """Each spec in studies/ is checked as `kdqn-sumo study` would check it (every cell's
    command line parsed by its command), so a flag renamed in the code breaks here, not hours
    into a re-make."""
    cells = load_spec(spec, cwd=REPO_ROOT).cells()
    assert cells and len({c.id for c in cells}) == len(cells)
    assert all(c.commands() for c in cells)


def test_a_second_driver_on_a_running_study_folder_is_refused(tmp_path, cli):
    """While one `kdqn-sumo study` holds its folder, a second one on the same folder says so
    in one line and exits 2, writing nothing; once the first is gone, the folder is free."""
    from kdqn_sumo.io import exclusive_dir

    spec = _write(tmp_path, TINY)
    out = tmp_path / "study"
    out.mkdir()
    with exclusive_dir(out, "study"):  # the first driver, as far as the lock goes
        code, _, stderr = cli("study", spec, "--out", out, "--no-progress")
        assert code == 2
        assert stderr.strip().count("\n") == 0 and "in use by another study process" in stderr
        assert list(out.iterdir()) == []
    code, _, stderr = cli("study", spec, "--out", out, "--no-progress")
    assert code == 0, stderr
    assert (out / "study.json").is_file()
