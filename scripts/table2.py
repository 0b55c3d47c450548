"""The paper's Table II and Fig. 6c beside ours: the README's ablation table, made from the study.

    python scripts/table2.py            # from results/ablation

Per variant of K-DQN in hard mode (the whole stack, without the MPC, without the inspector,
without the route planner, T_n = 0, 3, 6; T_n = 8 is the whole stack): the paper's collision
rate and speed where it gives them; ours on the held-out greedy evaluation (mean over seeds
[Student-t 95 %], speed pooled: distance over time); and the variant minus the whole stack on
the same episodes (each seed's two cells meet the same held-out traffic), per seed and then the
mean over seeds with its interval.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kdqn_sumo.cli.aggregate import mean_ci95  # noqa: E402
from kdqn_sumo.cli.paired import pair_cells  # noqa: E402
from kdqn_sumo.cli.tables import cell_episodes  # noqa: E402

# Table II (collision rate [%], average speed [m/s]) and Fig. 6c (collision rate by T_n, read
# off the figure: no speed given).
PAPER = {
    "full": (2, 22.37), "no-mpc": (9, 22.88), "no-inspector": (11, 16.23), "no-planner": None,
    "T0": (11, None), "T3": (7, None), "T6": (3, None),
}  # fmt: skip
VARIANTS = ("full", "no-mpc", "no-inspector", "no-planner", "T0", "T3", "T6")
LABEL = {
    "full": "whole stack (T_n = 8)", "no-mpc": "without MPC", "no-inspector": "without inspector",
    "no-planner": "without route planner", "T0": "T_n = 0", "T3": "T_n = 3", "T6": "T_n = 6",
}  # fmt: skip


def _fmt(mean: float, low: float, high: float, n: int, digits: int, sign: bool = False) -> str:
    f = f"{{:{'+' if sign else ''}.{digits}f}}"
    if n < 2:
        return f"{f.format(mean)} (1 seed)" if n == 1 else "-"
    return f"{f.format(mean)} [{f.format(low)}, {f.format(high)}]"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ablation", type=Path, default=Path("results/ablation"))
    args = p.parse_args()
    s = pd.read_csv(args.ablation / "summary.csv")
    cells = pd.DataFrame(
        [
            {"cell": d.name, **dict(kv.split("-", 1) for kv in d.name.split("__")[:3])}
            for d in sorted((args.ablation / "cells").iterdir())
            if (d / "eval.csv").is_file()
        ]
    )
    cells["variant"] = [c.split("__")[3] for c in cells["cell"]]

    def ours(variant: str, metric: str, digits: int) -> str:
        r = s[(s["variant"] == variant) & (s["metric"] == metric)]
        if r.empty:
            return "-"
        r = r.iloc[0]
        return _fmt(r["mean"], r["ci95_low"], r["ci95_high"], int(r["n_seeds"]), digits)

    head = (
        "| variant | paper: collisions [%] | paper: speed [m/s] | collisions [%] | arrivals [%] "
        "| speed [m/s] | minus whole stack: collisions [pp] | minus whole stack: speed [m/s] "
        "| seeds |"
    )
    print(head)
    print("|" + "---|" * head.count(" |"))
    for v in VARIANTS:
        paper = PAPER[v]
        pc = "-" if paper is None else str(paper[0])
        ps = "-" if paper is None or paper[1] is None else f"{paper[1]:.2f}"
        d_col, d_speed, seeds = "-", "-", 0
        mine = cells[cells["variant"] == v]
        seeds = len(mine)
        if v != "full" and seeds:
            diffs = []
            for _, row in mine.iterrows():
                full = cells[(cells["variant"] == "full") & (cells["seed"] == row["seed"])]
                if full.empty:
                    continue
                a = cell_episodes(args.ablation, row, "train")
                b = cell_episodes(args.ablation, full.iloc[0], "train")
                diffs.append(pair_cells(a, b))
            if diffs:
                d_col = _fmt(*mean_ci95(d["d_collision_pct"] for d in diffs), 1, sign=True)
                d_speed = _fmt(*mean_ci95(d["d_speed_mps"] for d in diffs), 2, sign=True)
        print(
            f"| {LABEL[v]} | {pc} | {ps} | {ours(v, 'eval_collision_rate', 1)} "
            f"| {ours(v, 'eval_arrival_rate', 1)} | {ours(v, 'eval_speed_mps', 2)} "
            f"| {d_col} | {d_speed} | {seeds} |"
        )


if __name__ == "__main__":
    main()
