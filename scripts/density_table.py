"""The ego across densities: the READMEs' tables of the density studies, made from them.

    python scripts/density_table.py                          # results/density and _kdqn
    python scripts/density_table.py --ring results/density   # results/density/README.md

Per demand level (paper world): the ring's density and flow under the `idm` ego (SUMO's
measures), then for each policy (SUMO's driver, the layered always-FASTER floor and the two
K-DQN policies, trained with the layer in normal and in hard mode) its collisions and arrivals
[% of episodes] and pooled speed [m/s], mean over seeds 0-2 [Student-t 95 %].

``--ring``: a row per policy, world and level: SUMO's measures of the ring (density, flow,
space-mean speed, entry wait) and the ego's collisions, arrivals and pooled speed, each the mean
over seeds [Student-t 95 %].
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


def value(
    s: pd.DataFrame, policy: str, level: str, metric: str, digits: int, ci: bool,
    world: str = "paper",
) -> str:  # fmt: skip
    r = s[(s.policy == policy) & (s.variant == level) & (s.metric == metric) & (s.world == world)]
    if r.empty:
        return "-"
    r = r.iloc[0]
    if not ci or int(r.n_seeds) < 2:
        return f"{r['mean']:.{digits}f}"
    return f"{r['mean']:.{digits}f} [{r.ci95_low:.{digits}f}, {r.ci95_high:.{digits}f}]"


RING = (
    ("ring_density_veh_per_km", "ring density [veh/km]"),
    ("ring_flow_veh_per_h", "ring flow [veh/h]"),
    ("ring_speed_mps", "ring speed [m/s]"),
    ("entry_wait_s", "entry wait [s]"),
    ("eval_collision_rate", "ego collisions [%]"),
    ("eval_arrival_rate", "ego arrivals [%]"),
    ("eval_speed_mps", "ego speed, pooled [m/s]"),
)


def ring_table(s: pd.DataFrame, levels: list[str]) -> None:
    head = ["world", "policy", "variant", *(name for _, name in RING)]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for policy in dict.fromkeys(s.policy):
        for world in ("paper", "physical"):
            for lv in levels:
                r = s[(s.policy == policy) & (s.world == world) & (s.variant == lv)]
                if r.empty:
                    continue
                cells = [value(s, policy, lv, m, 1, True, world) for m, _ in RING]
                print("| " + " | ".join([world, policy, lv, *cells]) + " |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("studies", type=Path, nargs="*",
                   default=[Path("results/density"), Path("results/density_kdqn")])  # fmt: skip
    p.add_argument("--ring", action="store_true", help="the ring's measures, a row per level")
    args = p.parse_args()
    s = pd.concat([pd.read_csv(d / "summary.csv") for d in args.studies], ignore_index=True)
    levels = sorted(set(s.variant), key=lambda v: int(v.lstrip("L")))
    if args.ring:
        ring_table(s, levels)
        return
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
