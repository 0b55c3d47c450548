"""What ``InspectorConfig.leader_reach`` (HDV hypotheses behind their leader) changes in the
layer's decisions: always-FASTER through the whole layer on the same held-out episodes with the
option off and on, paired per episode (travel time, pooled speed, collisions, arrivals).

    python scripts/leader_check.py --seed 0 --episodes 100 --leader-reach 50

gives the figures the README quotes. Each mode runs in-process, off then on.
"""

from __future__ import annotations

import argparse
import sys

import gymnasium as gym
import pandas as pd

import kdqn_sumo
from kdqn_sumo.learning.learner import episode_seed
from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.world.records import Action


def run(mode: str, seed: int, episodes: int, reach: float) -> pd.DataFrame:
    env = gym.make(
        kdqn_sumo.ENV_ID, mode=mode, inspector_config=InspectorConfig(leader_reach=reach)
    )
    rows = []
    try:
        for i in range(episodes):
            env.reset(seed=episode_seed(seed, i, held_out=True))
            done, dist, info = False, 0.0, {}
            while not done:
                _, _, terminated, truncated, info = env.step(int(Action.FASTER))
                dist += info["distance_m"]
                done = terminated or truncated
            rows.append(
                {"episode": i, "time_s": info["sim_time_s"], "distance_m": dist,
                 "collision": info["collision"], "arrived": info["arrived"]}
            )  # fmt: skip
    finally:
        env.close()
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--leader-reach", type=float, default=50.0, help="[m] the option's value on")
    p.add_argument("--modes", nargs="+", default=["normal", "hard"])
    args = p.parse_args(argv)
    print("| mode | episodes | changed (> 0.05 s) | largest change [s] | pooled speed off / on "
          "[m/s] | collisions off / on | arrivals off / on |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for mode in args.modes:
        off = run(mode, args.seed, args.episodes, 0.0)
        on = run(mode, args.seed, args.episodes, args.leader_reach)
        dt = on.time_s - off.time_s
        speed = [f"{d.distance_m.sum() / d.time_s.sum():.3f}" for d in (off, on)]
        print(
            f"| {mode} | {len(on)} | {(dt.abs() > 0.05).sum()} | {dt.abs().max():.1f} | "
            f"{speed[0]} / {speed[1]} | {off.collision.sum()} / {on.collision.sum()} | "
            f"{off.arrived.sum()} / {on.arrived.sum()} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
