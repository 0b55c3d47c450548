"""Two ``kdqn-sumo run`` CSVs of the same policy, seed and episodes, paired episode by episode:
pooled speed, collisions (with SUMO's role), arrivals, time-limit episodes, the change in travel
time over the episodes both arrive in, and the per-episode speed difference with a Student-t
95 % interval. The first ``min(len)`` episodes of each are compared (a run still going can be
read early).

    python scripts/paired_runs.py BEFORE.csv AFTER.csv [--label NAME]

prints one Markdown table row (``--header`` first prints the header).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import pandas as pd
from scipy import stats

HEADER = (
    "| run | episodes | pooled speed before -> after [m/s] | episode speed, after - before "
    "[m/s] (95 %) | collisions before -> after (role) | arrivals | time limit | travel time "
    "change, mean / median [s] |\n|---|---|---|---|---|---|---|---|"
)


def pooled(d: pd.DataFrame) -> float:
    return float(d.distance_m.sum() / d.sim_time_s.sum())


def row(before: pd.DataFrame, after: pd.DataFrame, label: str) -> str:
    n = min(len(before), len(after))
    b, a = before.iloc[:n].reset_index(drop=True), after.iloc[:n].reset_index(drop=True)
    if not (b.episode == a.episode).all():
        raise SystemExit("the two CSVs do not hold the same episodes in the same order")
    ds = (a.avg_speed_mps - b.avg_speed_mps).to_numpy()
    lo, hi = stats.t.interval(0.95, n - 1, loc=ds.mean(), scale=stats.sem(ds))
    both = (a.arrived == 1) & (b.arrived == 1)
    dt = (a.sim_time_s - b.sim_time_s)[both]
    hit = a.collision == 1
    roles = ", ".join(
        f"{r} {e}" for r, e in zip(a.collision_role[hit], a.episode[hit], strict=True)
    )
    return (
        f"| {label} | {n} | {pooled(b):.2f} -> {pooled(a):.2f} | {ds.mean():+.2f} "
        f"[{lo:+.2f}, {hi:+.2f}] | {int(b.collision.sum())} -> {int(a.collision.sum())}"
        f"{f' ({roles})' if roles else ''} | {int(b.arrived.sum())} -> {int(a.arrived.sum())} "
        f"| {int(b.truncated.sum())} -> {int(a.truncated.sum())} | {dt.mean():+.2f} / "
        f"{np.median(dt):+.2f} |"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("before")
    p.add_argument("after")
    p.add_argument("--label", default="")
    p.add_argument("--header", action="store_true")
    args = p.parse_args(argv)
    if args.header:
        print(HEADER)
    print(row(pd.read_csv(args.before), pd.read_csv(args.after), args.label or args.after))
    return 0


if __name__ == "__main__":
    sys.exit(main())
