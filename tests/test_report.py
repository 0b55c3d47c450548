"""`kdqn-sumo report`: summary tables and training plots from per-episode CSVs."""

from __future__ import annotations

import pandas as pd
import pytest

from kdqn_sumo.world.metrics import CSV_COLUMNS, EpisodeCsv


def write_run(path, phase, collisions, speeds, algo="kdqn", mode="normal"):
    out = EpisodeCsv(path)
    for i, (c, v) in enumerate(zip(collisions, speeds, strict=True)):
        out.append(
            {
                "algo": algo,
                "mode": mode,
                "seed": 0,
                "episode": i,
                "phase": phase,
                "steps": 10,
                "reward": 1.0 - 100 * c,
                "collision": c,
                "arrived": 1 - c,
                "truncated": 0,
                "avg_speed_mps": v,
                "speed_std_mps": 1.0,
                "mpc_fallbacks": 1,
                "mpc_solves": 10,
                "inspector_overrides": 2,
            }
        )


def test_summary_and_plots(cli, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    write_run(run / "episodes.csv", "train", [1, 0, 0, 1], [10.0, 12.0, 14.0, 16.0])
    write_run(run / "eval.csv", "eval", [0, 0], [20.0, 22.0])
    (run / "config.csv").write_text("a,b\n1,2\n")  # not a per-episode CSV: ignored
    out = tmp_path / "report"
    code, stdout, _ = cli("report", run, "--out", out)
    assert code == 0 and "wrote" in stdout
    table = pd.read_csv(out / "summary.csv").set_index("run")
    assert set(table.index) == {"episodes", "eval"}
    assert table.loc["episodes", "collision_rate_pct"] == 50.0
    assert table.loc["eval", "avg_speed_mps"] == 21.0
    assert table.loc["eval", "mpc_fallback_rate_pct"] == 10.0
    assert (out / "summary.md").read_text().startswith("| run |")
    pngs = list(out.glob("*.png"))
    assert len(pngs) == 1 and pngs[0].read_bytes()[:4] == b"\x89PNG"
    assert list(pd.read_csv(run / "episodes.csv").columns) == list(CSV_COLUMNS)
    assert table.loc["episodes", "last100_collision_rate_pct"] == 50.0
    assert pd.isna(table.loc["eval", "last100_reward"])  # not a training run


def test_last_100_episodes_and_comparison_plot(cli, tmp_path):
    """The end of a training curve is its last 100 episodes; runs of one mode are overlaid."""
    n = 150
    for algo, first in (("kdqn", 0), ("ppo", 1)):
        d = tmp_path / algo
        d.mkdir()
        # collisions in the first 50 episodes only (kdqn) or everywhere (ppo)
        coll = [first or int(i < 50) for i in range(n)]
        write_run(d / "episodes.csv", "train", coll, [5.0 + (i >= 50) for i in range(n)], algo)
    hard = tmp_path / "hard_dqn"
    hard.mkdir()
    write_run(hard / "episodes.csv", "train", [0] * 10, [1.0] * 10, "dqn", "hard")
    out = tmp_path / "report"
    code, _, _ = cli(
        "report", tmp_path / "kdqn", tmp_path / "ppo", tmp_path / "hard_dqn", "--out", out
    )
    assert code == 0
    table = pd.read_csv(out / "summary.csv").set_index("algo")
    assert table.loc["kdqn", "last100_collision_rate_pct"] == 0.0
    assert table.loc["kdqn", "collision_rate_pct"] == pytest.approx(100 * 50 / n, abs=1e-3)
    assert table.loc["ppo", "last100_collision_rate_pct"] == 100.0
    assert table.loc["kdqn", "last100_avg_speed_mps"] == 6.0
    # one comparison plot, for the mode with two training runs
    assert sorted(p.name for p in out.glob("compare_*.png")) == ["compare_normal.png"]
    assert len(list(out.glob("*.png"))) == 4  # three runs + one comparison


def test_bad_input(cli, tmp_path):
    code, _, err = cli("report", tmp_path / "missing", "--out", tmp_path / "r")
    assert code == 2 and "no such run folder" in err and len(err.strip().splitlines()) == 1
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = cli("report", empty, "--out", tmp_path / "r")
    assert code == 2 and "no per-episode CSV" in err
    bad = empty / "bad.csv"
    bad.write_bytes(b"\xff\xfe\x00garbage")
    code, _, err = cli("report", empty, "--out", tmp_path / "r")
    assert code == 2


def test_eval_table_has_one_row_per_run_label(cli, tmp_path):
    """Table III: evaluation runs of a comparison folder, per label (algo and setting) and mode."""
    comp = tmp_path / "comparison"
    for label, algo, coll in (("kdqn", "kdqn", 0), ("ppo", "ppo", 1), ("ppo-plain", "ppo", 1)):
        for mode, speed in (("normal", 12.0), ("hard", 8.0)):
            d = comp / label / mode
            d.mkdir(parents=True)
            write_run(d / "episodes.csv", "train", [coll] * 5, [speed] * 5, algo, mode)
            write_run(d / "eval.csv", "eval", [coll, 0], [speed, speed + 2], algo, mode)
    out = tmp_path / "report"
    code, _, _ = cli("report", comp, "--out", out)
    assert code == 0
    table = pd.read_csv(out / "eval_table.csv").set_index("label")
    assert list(table.index) == ["kdqn", "ppo", "ppo-plain"]
    assert list(table.columns) == [
        f"{mode} {m}"
        for mode in ("hard", "normal")
        for m in ("collision_rate_pct", "arrival_rate_pct", "avg_speed_mps")
    ]
    assert table.loc["ppo", "normal collision_rate_pct"] == 50.0
    assert table.loc["kdqn", "hard avg_speed_mps"] == 9.0
    assert (out / "eval_table.md").read_text().startswith("| label |")
