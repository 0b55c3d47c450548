"""The paper's Table III beside ours: the README's comparison table, made from the studies.

    python scripts/table3.py    # results/comparison, results/floors, results/floors_plain,
                                # results/ceiling

Per mode and learner: the paper's collision rate and speed; ours with the safety layer and plain
(held-out greedy evaluation, mean over seeds [Student-t 95 %], speed pooled: distance over time);
the layered learner minus the layered always-FASTER floor on the same episodes (`paired.csv` of
``kdqn-sumo report results/comparison --against results/floors``), with the episodes it drove
faster / slower. Then the floors and the free-flow ceiling as rows of the same table: a floor's
layered columns from ``--floors`` (variant ``layer``), its plain ones from ``--floors-plain``
(variant ``plain``: neither inspector nor MPC, as the plain learners run).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

PAPER = {  # Table III of the paper: (collision rate [%], average speed [m/s])
    "normal": {"ppo": (23, 14.76), "a2c": (21, 18.83), "acktr": (28, 17.89), "dqn": (52, 18.31),
               "kdqn": (1, 21.59)},
    "hard": {"ppo": (12, 13.67), "a2c": (19, 18.04), "acktr": (31, 17.53), "dqn": (52, 17.70),
             "kdqn": (2, 22.52)},
}  # fmt: skip
ALGOS = ("kdqn", "dqn", "dqn-wide", "ppo", "a2c", "acktr")


def cell(summary: pd.DataFrame, metric: str, digits: int, **keys: str) -> str:
    rows = summary[summary["metric"] == metric]
    for k, v in keys.items():
        rows = rows[rows[k].astype(str) == v]
    if rows.empty:
        return "-"
    r = rows.iloc[0]
    n = int(r["n_seeds"])
    if n < 2:
        return f"{r['mean']:.{digits}f} (1 seed)"
    return f"{r['mean']:.{digits}f} [{r['ci95_low']:.{digits}f}, {r['ci95_high']:.{digits}f}]"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--comparison", type=Path, default=Path("results/comparison"))
    p.add_argument("--floors", type=Path, default=Path("results/floors"))
    p.add_argument("--floors-plain", type=Path, default=Path("results/floors_plain"))
    p.add_argument("--ceiling", type=Path, default=Path("results/ceiling"))
    args = p.parse_args()
    s = pd.read_csv(args.comparison / "summary.csv")
    paired = pd.read_csv(args.comparison / "paired.csv")
    floors = pd.read_csv(args.floors / "summary.csv")
    plain_floors = pd.read_csv(args.floors_plain / "summary.csv")
    ceiling = pd.read_csv(args.ceiling / "summary.csv")
    head = ("| mode | policy | paper: collisions [%] | paper: speed [m/s] | layer: collisions [%] "
            "| layer: speed [m/s] | layer minus always-FASTER: speed [m/s] | faster / slower "
            "episodes | plain: collisions [%] | plain: speed [m/s] | seeds |")  # fmt: skip
    print(head)
    print("|" + "---|" * head.count(" |"))
    for mode in ("normal", "hard"):
        for algo in ALGOS:
            pc, ps = PAPER[mode].get(algo, ("-", "-"))
            k = {"mode": mode, "algo": algo}
            pr = paired[(paired["algo"] == algo) & (paired["mode"] == mode)
                        & (paired["variant"] == "layer") & (paired["ref_policy"] == "faster")
                        & (paired["ref_variant"] == "layer")]  # fmt: skip
            d = fs = "-"
            if not pr.empty:
                r = pr.iloc[0]
                d = f"{r['d_speed_mps']:+.2f} [{r['d_speed_low']:+.2f}, {r['d_speed_high']:+.2f}]"
                fs = f"{int(r['faster_episodes'])} / {int(r['slower_episodes'])} of {int(r['episodes'])}"
            seeds = s[(s["mode"] == mode) & (s["algo"] == algo) & (s["metric"] == "eval_speed_mps")]
            n = "/".join(str(int(x)) for x in seeds["n_seeds"]) or "0"
            print(f"| {mode} | {algo} | {pc} | {ps} | "
                  f"{cell(s, 'eval_collision_rate', 1, **k, variant='layer')} | "
                  f"{cell(s, 'eval_speed_mps', 2, **k, variant='layer')} | {d} | {fs} | "
                  f"{cell(s, 'eval_collision_rate', 1, **k, variant='plain')} | "
                  f"{cell(s, 'eval_speed_mps', 2, **k, variant='plain')} | {n} |")  # fmt: skip
        for policy in ("faster", "idm"):
            k = {"mode": mode, "policy": policy}
            print(f"| {mode} | {policy} (floor) | - | - | "
                  f"{cell(floors, 'eval_collision_rate', 1, **k, variant='layer')} | "
                  f"{cell(floors, 'eval_speed_mps', 2, **k, variant='layer')} | - | - | "
                  f"{cell(plain_floors, 'eval_collision_rate', 1, **k, variant='plain')} | "
                  f"{cell(plain_floors, 'eval_speed_mps', 2, **k, variant='plain')} | 3 |")  # fmt: skip
        if mode == "normal":
            k = {"mode": mode, "policy": "faster"}
            print(f"| {mode} | faster, empty ring (ceiling) | - | - | "
                  f"{cell(ceiling, 'eval_collision_rate', 1, **k, variant='layer')} | "
                  f"{cell(ceiling, 'eval_speed_mps', 2, **k, variant='layer')} | - | - | "
                  f"{cell(ceiling, 'eval_collision_rate', 1, **k, variant='plain')} | "
                  f"{cell(ceiling, 'eval_speed_mps', 2, **k, variant='plain')} | 3 |")  # fmt: skip


if __name__ == "__main__":
    main()
