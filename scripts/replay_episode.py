"""Replay one held-out episode of a constant policy through the whole layer and print what each
decision saw and did: the ego (road, lane, position, speed), the action asked and applied, the
inspector's reason, and the nearest vehicles (id, road, lane, gap, speed, acceleration); after
a collision, the vehicle SUMO recorded it with. The collisions of ``results/conflicts`` are
explained from this output.

    python scripts/replay_episode.py --mode hard --policy faster --seed 500000 --episode 583

Episode ``E`` of run seed ``S`` is reset with ``episode_seed(S, E, held_out=True)``, as
``kdqn-sumo run --seed S`` resets its episode ``E``, so the same policy replays the same
episode (``--policy random`` with ``--csv RUN.csv``: its generator advanced past the actions
of the run's earlier episodes, as ``run`` draws them). ``--inspector-config`` takes the same JSON as ``run``; ``--last N`` prints only the
last N decisions; ``--steps N`` also prints the ego and its nearest vehicle at every SUMO step
of the last N decisions (a collision happens between two decisions).
"""

from __future__ import annotations

import argparse
import math
import sys

import gymnasium as gym

import kdqn_sumo
from kdqn_sumo.cli.run import inspector_config
from kdqn_sumo.learning.learner import episode_seed
from kdqn_sumo.policies import keep_right
from kdqn_sumo.world.records import Action

NAMES = tuple(a.name for a in Action)


def _where(v) -> str:
    road = v.road.name.lower()
    arm = "" if v.arm is None else f" arm {v.arm}"
    return f"{road}{arm} lane {v.lane_index}"


def _neighbours(ego, nbs, k: int) -> str:
    near = sorted(nbs, key=ego.distance_to)[:k]
    return "; ".join(
        f"{n.id} {_where(n)} {ego.distance_to(n):.1f} m {n.speed:.1f} m/s {n.accel:+.1f}"
        f"{'' if n.exit_arm is None else f' to {n.exit_arm}'}"
        for n in near
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mode", default="normal")
    p.add_argument("--policy", choices=("faster", "idle", "keep-right", "random"), default="faster")
    p.add_argument(
        "--csv",
        default=None,
        help="--policy random: the run's CSV, whose earlier episodes' steps advance the generator",
    )
    p.add_argument("--seed", type=int, required=True, help="the run seed")
    p.add_argument("--episode", type=int, required=True)
    p.add_argument("--inspector-config", metavar="JSON", default=None)
    p.add_argument("--emergency-rate", type=float, default=0.0, help="as run's [veh/h]")
    p.add_argument("--last", type=int, default=0, help="print only the last N decisions")
    p.add_argument("--steps", type=int, default=0, help="SUMO steps of the last N decisions")
    p.add_argument("--near", type=int, default=3, help="nearest vehicles to print")
    args = p.parse_args(argv)
    rng = None
    if args.policy == "random":  # as kdqn-sumo run: one generator over the run's episodes
        if args.csv is None:
            p.error("--policy random needs --csv (the run's CSV)")
        import numpy as np
        import pandas as pd

        done = pd.read_csv(args.csv)
        rng = np.random.default_rng(args.seed)
        for _ in range(int(done.steps[done.episode < args.episode].sum())):
            rng.integers(len(Action))
    kw = {"mode": args.mode}
    if args.emergency_rate:
        kw["emergency_rate_veh_h"] = args.emergency_rate
    ic = inspector_config(args.inspector_config)
    if ic is not None:
        kw["inspector_config"] = ic
    env = gym.make(kdqn_sumo.ENV_ID, **kw)
    base = env.unwrapped
    layer = base.layer
    seen: dict = {}
    inspect = layer._inspect

    def spy(*a, **k):
        seen["decision"] = inspect(*a, **k)
        return seen["decision"]

    layer._inspect = spy
    lines: list[str] = []
    steps: list[list[str]] = []
    try:
        obs, info = env.reset(seed=episode_seed(args.seed, args.episode, held_out=True))
        done, n = False, 0
        command = layer.command

        def stepped(*a, **k):
            out = command(*a, **k)
            ego, nbs = k["ego"], k["neighbours"]  # the scene as the layer last read it
            steps[-1].append(
                f"      step {k['step']:4d}  {_where(ego)}  v {ego.speed:5.2f}  "
                f"a_cmd {out[0]:+.2f}  | {_neighbours(ego, nbs, 1)}"
            )
            return out

        layer.command = stepped
        while not done:
            ego = base.ego_state
            nbs = list(base.neighbour_states)
            if rng is not None:
                action = int(rng.integers(len(Action)))
            elif args.policy == "keep-right":
                action = keep_right(obs, env)
            else:
                action = int(Action.FASTER if args.policy == "faster" else Action.IDLE)
            steps.append([])
            obs, _, terminated, truncated, info = env.step(action)
            d = seen.get("decision")
            reason = d.reason if d is not None else "(no inspector)"
            lines.append(
                f"{n:3d} t {info['sim_time_s']:6.1f}  {_where(ego)} ({ego.x:6.1f},{ego.y:6.1f}) "
                f"v {ego.speed:5.2f} -> target {info['target_speed']:4.1f}  "
                f"{NAMES[info['action_chosen']]}->{NAMES[info['action_applied']]}"
                f"{' follow' if info['follow_idm'] else ''}  [{reason}]  "
                f"ttc {info['min_ttc_s'] if info['min_ttc_s'] is not None else math.inf:.1f}\n"
                f"      near: {_neighbours(ego, nbs, args.near)}"
            )
            n += 1
            done = terminated or truncated
        first = max(0, len(lines) - args.last) if args.last else 0
        for i in range(first, len(lines)):
            print(lines[i])
            if args.steps and i >= len(lines) - args.steps:
                print("\n".join(steps[i]))
        print(
            f"end: {info['end_reason'] or 'ok'} at {info['sim_time_s']:.1f} s; collision "
            f"{info['collision']} {info['collision_role']} {info['collision_type']} "
            f"{info['collision_lane']}"
        )
    finally:
        env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
