"""Which ring lane SUMO's HDVs leave the roundabout from, and where they change lanes for it: the
measurement behind the prediction's "HDV lane change before its exit" (docs/safety_layer.md).

Plain SUMO (every vehicle, the ego included, driven by SUMO), episodes reset with seeds
``--seed``, ``--seed + 1``, ...; each SUMO step, every vehicle's lane is read with libsumo.

    python scripts/hdv_exit_lanes.py --mode normal --episodes 10 --seed 1000

prints, over all vehicles that left the ring, how many left from the outer (0) and from the inner
(1) ring lane, and the lane changes on ring edges by direction and by whether the edge is the
last ring edge of the vehicle's route (the one whose end its exit leaves from).
"""

from __future__ import annotations

import argparse
import collections

import libsumo

from kdqn_sumo.env import RoundaboutEnv


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mode", default="normal")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--seconds", type=float, default=60.0, help="[s] simulated per episode")
    args = p.parse_args()
    env = RoundaboutEnv(mode=args.mode, ego_driver="sumo")
    left_from: collections.Counter = collections.Counter()
    changes: collections.Counter = collections.Counter()
    try:
        for ep in range(args.episodes):
            env.reset(seed=args.seed + ep)
            last: dict[str, tuple[str, int]] = {}  # vehicle -> (edge, lane index) on a ring edge
            for _ in range(round(args.seconds / env.dt)):
                libsumo.simulationStep()
                for v in libsumo.vehicle.getIDList():
                    edge, index = libsumo.vehicle.getRoadID(v), libsumo.vehicle.getLaneIndex(v)
                    if edge.startswith("ring_"):
                        prev = last.get(v)
                        if prev is not None and prev[0] == edge and prev[1] != index:
                            route = libsumo.vehicle.getRoute(v)
                            i = libsumo.vehicle.getRouteIndex(v)
                            before_exit = i + 1 < len(route) and route[i + 1].startswith("out")
                            where = "last ring edge" if before_exit else "other ring edge"
                            changes[(f"{prev[1]} -> {index}", where)] += 1
                        last[v] = (edge, index)
                    elif edge.startswith(("out", ":d")) and v in last:
                        if edge.startswith("out") or libsumo.vehicle.getRoute(v)[
                            libsumo.vehicle.getRouteIndex(v) + 1
                        ].startswith("out"):
                            left_from[last.pop(v)[1]] += 1
    finally:
        env.close()
    print(f"{args.mode}, {args.episodes} episodes of {args.seconds:g} s from seed {args.seed}")
    print(f"left the ring from the outer lane: {left_from[0]}, from the inner lane: {left_from[1]}")
    for (direction, where), n in sorted(changes.items()):
        print(f"lane changes {direction} on the {where}: {n}")


if __name__ == "__main__":
    main()
