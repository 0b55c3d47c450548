"""What a rule is worth under the reward: per seed and mode, the mean per-episode reward of one
layered run policy minus another's on the same held-out episodes, with a time cost C [1/s]
added afterwards (the episode's reward minus C times its time on the road, which is what
``--time-cost C`` adds), and the mean time it saves.

    python scripts/reward_gap.py results/keep_right keep-right results/floors faster

reproduces the figures quoted in ``studies/time_cost5.toml``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd


def cell(study: Path, policy: str, mode: str, seed: int) -> pd.DataFrame:
    return pd.read_csv(
        study / "cells" / f"policy-{policy}__mode-{mode}__seed-{seed}__layer" / "run.csv"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("study_a", type=Path)
    p.add_argument("policy_a")
    p.add_argument("study_b", type=Path)
    p.add_argument("policy_b")
    p.add_argument("--time-costs", type=float, nargs="+", default=[0.0, 1.0, 3.0, 5.0])
    args = p.parse_args()
    print("| mode | seed | episodes | " + " | ".join(f"C = {c:g}/s" for c in args.time_costs)
          + " | time saved [s] |")  # fmt: skip
    print("|---|---|---|" + "---|" * (len(args.time_costs) + 1))
    for mode in ("normal", "hard"):
        for seed in (0, 1, 2):
            a = cell(args.study_a, args.policy_a, mode, seed)
            b = cell(args.study_b, args.policy_b, mode, seed)
            m = a.merge(b, on="episode_seed", suffixes=("_a", "_b"))
            gaps = [((m.reward_a - c * m.sim_time_s_a) - (m.reward_b - c * m.sim_time_s_b)).mean()
                    for c in args.time_costs]  # fmt: skip
            saved = (m.sim_time_s_b - m.sim_time_s_a).mean()
            print(f"| {mode} | {seed} | {len(m)} | " + " | ".join(f"{g:+.2f}" for g in gaps)
                  + f" | {saved:+.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()
