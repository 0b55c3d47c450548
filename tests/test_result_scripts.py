"""The scripts that make the README's tables from committed studies: run on those studies."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script(name: str, *args: str) -> str:
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / name), *args],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_table3_sets_the_papers_figures_beside_the_comparisons():
    # the README's table: the comparison's layer cells with the floors of their own layer
    floors_dir = ROOT / "results" / "floors" / "ece13bf"
    out = _script("table3.py", "--floors", str(floors_dir)).splitlines()
    rows = {tuple(c.strip() for c in line.split("|")[1:3]): line for line in out[2:]}
    assert "| 1 | 21.59 |" in rows[("normal", "kdqn")]  # the paper's K-DQN, normal mode
    assert "| 52 | 17.7 |" in rows[("hard", "dqn")]
    floors = pd.read_csv(floors_dir / "summary.csv")
    faster = floors[(floors.policy == "faster") & (floors["mode"] == "hard")
                    & (floors.variant == "layer") & (floors.metric == "eval_speed_mps")]  # fmt: skip
    assert f"{faster['mean'].iloc[0]:.2f} [" in rows[("hard", "faster (floor)")]
    # the floor's plain columns: neither inspector nor MPC, as the plain learners run
    plain = pd.read_csv(ROOT / "results" / "floors_plain" / "summary.csv")
    plain = plain[(plain.policy == "faster") & (plain["mode"] == "hard")
                  & (plain.metric == "eval_collision_rate")].iloc[0]  # fmt: skip
    cols = [c.strip() for c in rows[("hard", "faster (floor)")].split("|")[1:-1]]
    assert cols[8] == f"{plain['mean']:.1f} [{plain.ci95_low:.1f}, {plain.ci95_high:.1f}]"
    assert len(rows) == 2 * 6 + 2 * 2 + 1  # six learners and two floors a mode, the ceiling


def test_reward_gap_pairs_the_episodes_of_two_run_studies():
    out = _script("reward_gap.py", "results/keep_right", "keep-right", "results/floors", "faster",
                  "--time-costs", "0", "1")  # fmt: skip
    lines = [line for line in out.splitlines() if line.startswith("| normal") or
             line.startswith("| hard")]  # fmt: skip
    assert len(lines) == 6 and all("| 100 |" in line for line in lines)
    kr = pd.read_csv(
        ROOT / "results/keep_right/cells/policy-keep-right__mode-hard__seed-2__layer/run.csv"
    )
    fa = pd.read_csv(ROOT / "results/floors/cells/policy-faster__mode-hard__seed-2__layer/run.csv")
    m = kr.merge(fa, on="episode_seed", suffixes=("_k", "_f"))
    gap0 = (m.reward_k - m.reward_f).mean()
    gap1 = gap0 - (m.sim_time_s_k - m.sim_time_s_f).mean()
    assert lines[-1].split("|")[4:6] == [f" {gap0:+.2f} ", f" {gap1:+.2f} "]


def test_density_table_has_a_row_per_level():
    out = _script("density_table.py", "results/density").splitlines()
    assert [line.split("|")[1].strip() for line in out[2:]] == [f"L{k}" for k in range(9)]


def test_the_ring_table_has_a_row_per_policy_world_and_level_from_the_summary():
    out = _script("density_table.py", "--ring", "results/density").splitlines()
    rows = [[c.strip() for c in line.split("|")[1:-1]] for line in out[2:]]
    assert [r[:3] for r in rows] == [
        [world, policy, f"L{k}"]
        for policy in ("idm", "faster") for world in ("paper", "physical") for k in range(9)
    ]  # fmt: skip
    s = pd.read_csv(ROOT / "results" / "density" / "summary.csv")
    flow = s[(s.policy == "faster") & (s.world == "physical") & (s.variant == "L5")
             & (s.metric == "ring_flow_veh_per_h")].iloc[0]  # fmt: skip
    row = next(r for r in rows if r[:3] == ["physical", "faster", "L5"])
    assert row[4] == f"{flow['mean']:.1f} [{flow.ci95_low:.1f}, {flow.ci95_high:.1f}]"


def test_table2_pairs_every_ablation_variant_with_the_whole_stack_of_its_seed():
    out = _script("table2.py").splitlines()
    rows = {line.split("|")[1].strip(): line.split("|")[2:-1] for line in out[2:]}
    assert list(rows) == ["whole stack (T_n = 8)", "without MPC", "without inspector",
                          "without route planner", "T_n = 0", "T_n = 3", "T_n = 6"]  # fmt: skip
    assert [c.strip() for c in rows["without MPC"][:2]] == ["9", "22.88"]  # the paper's
    # seed 0's paired speed difference, from the two cells' held-out episodes
    cells = ROOT / "results" / "ablation" / "cells"
    runs = {
        v: pd.read_csv(cells / f"seed-0__algo-kdqn__mode-hard__{v}" / "eval.csv")
        for v in ("full", "no-inspector")
    }
    m = runs["no-inspector"].merge(runs["full"], on="episode_seed", suffixes=("_v", "_f"))
    d0 = m.distance_m_v.sum() / m.sim_time_s_v.sum() - m.distance_m_f.sum() / m.sim_time_s_f.sum()
    seeds = int(rows["without inspector"][-1])
    if seeds == 1:
        assert rows["without inspector"][-2].strip() == f"{d0:+.2f} (1 seed)"
    else:
        assert rows["without inspector"][-2].strip().startswith("+")  # it drives faster
        assert d0 > 0.0


def test_hdv_exit_lanes_counts_the_lanes_sumos_hdvs_leave_from():
    out = _script("hdv_exit_lanes.py", "--episodes", "1", "--seconds", "30").splitlines()
    outer, inner = (int(w.rstrip(",")) for w in out[1].split() if w.rstrip(",").isdigit())
    assert outer > inner >= 0  # most leave from the outer lane
    changes = {line.split(": ")[0]: int(line.split(": ")[1]) for line in out[2:]}
    assert changes.get("lane changes 1 -> 0 on the other ring edge", 0) == 0


def test_floors_table_has_every_floor_and_the_ceiling():
    out = _script("floors_table.py").splitlines()
    rows = [[c.strip() for c in line.split("|")[1:-1]] for line in out[2:]]
    assert len(rows) == 2 * 4 * 2 + 2  # modes x policies x variants, the ceiling's two
    floors = pd.read_csv(ROOT / "results" / "floors" / "summary.csv")
    faster = floors[(floors.policy == "faster") & (floors["mode"] == "hard")
                    & (floors.variant == "layer") & (floors.metric == "eval_speed_mps")]  # fmt: skip
    row = next(r for r in rows if r[:3] == ["hard", "faster", "layer"])
    assert row[5].startswith(f"{faster['mean'].iloc[0]:.1f} [")


@pytest.mark.slow
def test_policy_diff_tables_where_a_policy_leaves_the_reference_and_renders_both(cli, tmp_path):
    """keep-right against always-FASTER on two normal-mode episodes that start on the left
    entrance lane: its only other action, LANE_RIGHT, is on the approach, and the table counts
    every decision of the log."""
    for policy in ("keep-right", "faster"):
        argv = ["run", "--policy", policy, "--mode", "normal", "--seed", "0", "--episodes", "4"]
        argv += ["--csv", tmp_path / f"{policy}.csv", "--sumo-output", tmp_path / policy]
        assert cli(*argv, "--no-progress")[0] == 0
    out = _script("policy_diff.py", str(tmp_path / "keep-right"), str(tmp_path / "faster"),
                  "--out", str(tmp_path / "diff"), "--pictures", "1")  # fmt: skip
    rows = [line for line in out.splitlines() if line.startswith("| approach") or
            line.startswith("| ring") or line.startswith("| exit")]  # fmt: skip
    header = next(line for line in out.splitlines() if line.startswith("| where"))
    columns = [c.strip() for c in header.strip("|").split("|")][1:]
    counts = {r.split("|")[1].strip(): dict(zip(columns, map(int, r.strip("|").split("|")[1:]), strict=True)) for r in rows}  # fmt: skip
    logs = sum(len(pd.read_csv(p)) for p in (tmp_path / "keep-right").glob("*_decisions.csv"))
    assert sum(sum(c.values()) for c in counts.values()) == logs
    right = {w: c.get("LANE_RIGHT", 0) for w, c in counts.items()}
    assert all(n == 0 for w, n in right.items() if not w.startswith("approach"))
    assert set(columns) <= {"LANE_RIGHT", "FASTER"}
    assert (tmp_path / "diff" / "README.md").read_text() in out + "\n"
    for line in out.splitlines():
        if line.startswith(("| gain", "| loss")):  # each rendered, the policy's and the reference's
            ep = line.split("|")[2].strip()
            kind = line.split("|")[1].strip()
            for name in ("keep-right", "faster"):
                assert (tmp_path / "diff" / f"{kind}_{ep}_{name}.png").stat().st_size > 1000


def test_paired_runs_gives_the_conflicts_screen_row():
    """scripts/paired_runs.py on the committed test-bed cell and screen run A (hard): the row
    results/conflicts/README.md quotes."""
    base = ROOT / "results" / "conflicts" / "cells" / "policy-faster__mode-hard__seed-500000"
    out = _script("paired_runs.py", str(base / "run.csv"),
                  str(ROOT / "results" / "conflicts" / "issue30_screen" / "A_hard.csv"),
                  "--label", "A hard")  # fmt: skip
    assert out.strip() == (
        "| A hard | 100 | 5.83 -> 5.80 | -0.14 [-0.32, +0.04] | 0 -> 0 | 100 -> 100 | 0 -> 0 "
        "| +0.10 / +0.00 |"
    )
    readme = (ROOT / "results" / "conflicts" / "README.md").read_text()
    assert "| 5.83 -> 5.80 | -0.14 [-0.32, +0.04] | 0 -> 0 | 0 -> 0 | +0.10 / +0.00 |" in readme


@pytest.mark.slow
def test_replay_episode_replays_the_test_beds_collision():
    """scripts/replay_episode.py on the test bed's normal-mode always-FASTER collision (622):
    the collision at 6.2 s with the ego as SUMO's victim, as the cell's CSV has it."""
    cell = ROOT / "results" / "conflicts" / "cells" / "policy-faster__mode-normal__seed-500000"
    row = pd.read_csv(cell / "run.csv").iloc[622]
    assert row.collision == 1 and row.collision_role == "victim"
    out = _script("replay_episode.py", "--mode", "normal", "--policy", "faster", "--seed",
                  "500000", "--episode", "622", "--last", "1")  # fmt: skip
    assert out.splitlines()[-1].startswith(f"end: collision at {row.sim_time_s:.1f} s")
    assert "victim" in out.splitlines()[-1]
