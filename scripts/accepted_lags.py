"""The lags the layer accepts at its entry line, against HCM's critical headway (issue 30,
item 1): always-FASTER through the whole layer (gap acceptance off, the default), and at the
last SUMO step before the ego's front crosses its entry line, for each ring lane its path
meets past the line, the time until the next conflicting HDV's front reaches that point (by the
inspector's own hypotheses, the earliest of them: ``kdqn_sumo.safety.gaps``, no margin) and
the time since the last one's rear cleared it. HCM 2010's t_c is 4.62 s (right entry lane) and
4.29 s (left), for a driver starting from the line.

    python scripts/accepted_lags.py --mode hard --seed 500000 --episodes 100

prints the quantiles and the share of entries below t_c (Markdown).
"""

from __future__ import annotations

import argparse
import math
import sys

import gymnasium as gym
import numpy as np

import kdqn_sumo
from kdqn_sumo.learning.learner import episode_seed
from kdqn_sumo.safety.control import stop_line_gap
from kdqn_sumo.safety.gaps import conflict_points, times_at
from kdqn_sumo.safety.prediction import Forecast
from kdqn_sumo.world.records import Action, Road


def entries(mode: str, seed: int, episodes: int) -> list[dict]:
    env = gym.make(kdqn_sumo.ENV_ID, mode=mode)
    base = env.unwrapped
    layer = base.layer
    out: list[dict] = []
    state: dict = {"road": None, "lane": None, "episode": 0, "last": None}
    command = layer.command

    def lag(ego, nbs) -> tuple[float, float]:
        """(the next conflicting front's arrival, the time since the last rear cleared) [s]."""
        fc = Forecast(ego, nbs, layer.geo, layer.inspector_config)
        line = max(stop_line_gap(ego, layer.geo, layer.inspector_config) or 0.0, 0.0)
        best_lag, since = math.inf, math.inf
        for ring_lane, theta, _ in conflict_points(fc, fc.ego_path(0), line):
            for t_arr, t_clear in times_at(fc.hyps, ring_lane, theta, fc, 0.0).values():
                if t_clear <= 0.0:
                    since = min(since, -t_clear)
                else:
                    best_lag = min(best_lag, max(t_arr, 0.0))
        return best_lag, since

    def stepped(*a, **k):
        ego, nbs = k["read_scene"]()
        was = state["road"]
        state["road"] = ego.road
        if was is Road.APPROACH and ego.road is Road.RING and state["last"] is not None:
            best_lag, _ = state["last"]
            out.append({"episode": state["episode"], "lane": state["lane"], "lag_s": best_lag})
        if ego.road is Road.APPROACH:
            state["lane"] = ego.lane_index
            gap = stop_line_gap(ego, layer.geo, layer.inspector_config)
            state["last"] = lag(ego, nbs) if gap is not None and gap < 3.0 else None
        return command(*a, **k)

    layer.command = stepped
    try:
        for i in range(episodes):
            state.update(road=None, lane=None, episode=i, last=None)
            env.reset(seed=episode_seed(seed, i, held_out=True))
            done = False
            while not done:
                _, _, terminated, truncated, _ = env.step(int(Action.FASTER))
                done = terminated or truncated
    finally:
        env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mode", default="normal")
    p.add_argument("--seed", type=int, default=500000)
    p.add_argument("--episodes", type=int, default=100)
    args = p.parse_args(argv)
    rows = entries(args.mode, args.seed, args.episodes)
    print(f"always-FASTER, {args.mode}, run seed {args.seed}, {args.episodes} episodes: "
          f"{len(rows)} entries\n")  # fmt: skip
    print("| entry lane | entries | lag to the next conflicting HDV [s]: p10 / p25 / median | "
          "below t_c | no conflicting HDV in view |\n|---|---|---|---|---|")  # fmt: skip
    for lane, t_c in ((0, 4.62), (1, 4.29)):
        lags = np.array([r["lag_s"] for r in rows if r["lane"] == lane])
        seen = lags[np.isfinite(lags)]
        if not len(lags):
            continue
        q = np.percentile(seen, [10, 25, 50]) if len(seen) else [math.nan] * 3
        below = float(np.mean(lags < t_c))
        print(f"| {'right' if lane == 0 else 'left'} (t_c {t_c} s) | {len(lags)} | "
              f"{q[0]:.2f} / {q[1]:.2f} / {q[2]:.2f} | {100 * below:.0f} % | "
              f"{int(np.sum(~np.isfinite(lags)))} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
