"""The ego across densities: the README's table of the density studies, made from them.

    python scripts/density_table.py     # results/density and results/density_kdqn

Per demand level (paper world): the ring's density and flow under the `idm` ego (SUMO's
measures), then for each policy (SUMO's driver, the layered always-FASTER floor and the two
K-DQN policies, trained with the layer in normal and in hard mode) its collisions and arrivals
[% of episodes] and pooled speed [m/s], mean over seeds 0-2 [Student-t 95 %].
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

POLICIES = (
    ("idm", "idm"),
    ("faster", "FASTER + layer"),
    ("mode-normal__algo-kdqn__layer", "K-DQN (normal)"),
    ("mode-hard__algo-kdqn__layer", "K-DQN (hard)"),
)


def value(s: pd.DataFrame, policy: str, level: str, metric: str, digits: int, ci: bool) -> str:
    r = s[(s.policy == policy) & (s.variant == level) & (s.metric == metric) & (s.world == "paper")]
    if r.empty:
        return "-"
    r = r.iloc[0]
    if not ci or int(r.n_seeds) < 2:
        return f"{r['mean']:.{digits}f}"
    return f"{r['mean']:.{digits}f} [{r.ci95_low:.{digits}f}, {r.ci95_high:.{digits}f}]"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("studies", type=Path, nargs="*",
                   default=[Path("results/density"), Path("results/density_kdqn")])  # fmt: skip
    args = p.parse_args()
    s = pd.concat([pd.read_csv(d / "summary.csv") for d in args.studies], ignore_index=True)
    levels = sorted(set(s.variant), key=lambda v: int(v.lstrip("L")))
    head = ["level", "ring density [veh/km]", "ring flow [veh/h]"]
    for _, name in POLICIES:
        head += [f"{name}: collisions / arrivals [%]", f"{name}: speed [m/s]"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for lv in levels:
        row = [lv, value(s, "idm", lv, "ring_density_veh_per_km", 0, False),
               value(s, "idm", lv, "ring_flow_veh_per_h", 0, False)]  # fmt: skip
        for policy, _ in POLICIES:
            c = value(s, policy, lv, "eval_collision_rate", 1, False)
            a = value(s, policy, lv, "eval_arrival_rate", 0, False)
            row += [f"{c} / {a}", value(s, policy, lv, "eval_speed_mps", 1, True)]
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
