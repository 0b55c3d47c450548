"""The README's table of the floors and the free-flow ceiling, made from the two studies.

    python scripts/floors_table.py       # from results/floors and results/ceiling

Per mode, fixed policy and variant (``layer``: the inspector at T_n = 8 and the MPC;
``no-inspector``: the MPC alone): collisions, arrivals, pooled speed and travel time over the
held-out episodes, mean over the seeds [Student-t 95 %]. Then the ceiling's paper-world rows
(always-FASTER alone on the roundabout, with the layer and ``plain``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

METRICS = (("eval_collision_rate", 1), ("eval_arrival_rate", 1), ("eval_speed_mps", 1),
           ("eval_travel_time_s", 1))  # fmt: skip
POLICIES = ("idm", "random", "faster", "idle")


def cell(rows: pd.DataFrame, metric: str, digits: int) -> str:
    rows = rows[rows["metric"] == metric]
    if rows.empty:
        return "-"
    r = rows.iloc[0]
    return f"{r['mean']:.{digits}f} [{r['ci95_low']:.{digits}f}, {r['ci95_high']:.{digits}f}]"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--floors", type=Path, default=Path("results/floors"))
    p.add_argument("--ceiling", type=Path, default=Path("results/ceiling"))
    args = p.parse_args()
    floors = pd.read_csv(args.floors / "summary.csv")
    ceiling = pd.read_csv(args.ceiling / "summary.csv")
    print("| mode | policy | variant | collisions [%] | arrivals [%] | speed, pooled [m/s] | "
          "travel time [s] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")

    def row(mode: str, name: str, variant: str, rows: pd.DataFrame) -> None:
        print(f"| {mode} | {name} | {variant} | "
              + " | ".join(cell(rows, m, d) for m, d in METRICS) + " |")  # fmt: skip

    for mode in ("normal", "hard"):
        for policy in POLICIES:
            for variant in ("layer", "no-inspector"):
                sel = floors[(floors["mode"] == mode) & (floors["policy"] == policy)
                             & (floors["variant"] == variant)]  # fmt: skip
                row(mode, policy, variant, sel)
    for variant in ("layer", "plain"):
        sel = ceiling[(ceiling["world"] == "paper") & (ceiling["variant"] == variant)]
        row("normal", "faster, empty ring (ceiling)", variant, sel)


if __name__ == "__main__":
    main()
