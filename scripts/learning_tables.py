"""The two tables of ``results/learning/README.md``: each learner's pooled speed over always-FASTER,
keep-right and the lookahead (from the study's ``paired.csv``, ``kdqn-sumo report ... --against
results/lookahead``), and the KAN's share, K-DQN minus DQN-wide per seed on the same held-out
episodes (each cell's ``eval.csv``, pooled speed), with a Student-t 95 % interval over seeds.

    python scripts/learning_tables.py [results/learning]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

ALGOS = ("kdqn", "dqn", "dqn-wide")


def pooled(d: pd.DataFrame) -> float:
    return float(d.distance_m.sum() / d.sim_time_s.sum())


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    root = Path(args[0] if args else "results/learning")
    p = pd.read_csv(root / "paired.csv")
    print("| mode | algo | seeds | - always-FASTER | - keep-right | - lookahead |")
    print("|---|---|---|---|---|---|")
    for mode in ("normal", "hard"):
        for algo in ALGOS:
            q = p[(p["mode"] == mode) & (p.algo == algo)]
            if not len(q):
                continue

            def cell(ref: str, q: pd.DataFrame = q) -> str:
                r = q[q.ref_policy == ref].iloc[0]
                if r.n_seeds > 1 and np.isfinite(r.d_speed_low):
                    return f"{r.d_speed_mps:+.2f} [{r.d_speed_low:+.2f}, {r.d_speed_high:+.2f}]"
                return f"{r.d_speed_mps:+.2f}"

            print(f"| {mode} | {algo} | {int(q.n_seeds.iloc[0])} | {cell('faster')} | "
                  f"{cell('keep-right')} | {cell('lookahead')} |")  # fmt: skip
    print()
    print("| mode | seeds | per seed [m/s] | mean [95 %] |\n|---|---|---|---|")
    for mode in ("normal", "hard"):
        diffs = []
        for seed in (0, 1, 2):
            a = sorted(root.glob(f"cells/seed-{seed}__mode-{mode}__algo-kdqn__*/eval.csv"))
            b = sorted(root.glob(f"cells/seed-{seed}__mode-{mode}__algo-dqn-wide__*/eval.csv"))
            if a and b:
                diffs.append(pooled(pd.read_csv(a[0])) - pooled(pd.read_csv(b[0])))
        if len(diffs) > 1:
            m = float(np.mean(diffs))
            lo, hi = stats.t.interval(0.95, len(diffs) - 1, loc=m, scale=stats.sem(diffs))
            per = ", ".join(f"{d:+.2f}" for d in diffs)
            print(f"| {mode} | {len(diffs)} | {per} | {m:+.2f} [{lo:+.2f}, {hi:+.2f}] |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
