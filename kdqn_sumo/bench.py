"""``kdqn-sumo bench [env|kan|mpc|all] [--json PATH]``: the performance figures of INTERFACE.md.

Every number is measured in the run that prints it; nothing is cached or typed in.

* ``env``: simulated seconds per wall-clock second of the roundabout environment with a random
  policy and the full controller stack, against bare libsumo stepping the same scenario (the same
  reset, then plain ``simulationStep`` calls with SUMO driving the ego) and, where highway-env is
  installed, its ``roundabout-v0`` with a random policy. Resets are timed in both of ours.
* ``kan``: training step and one-state inference of the K-DQN Q-network and the same-width MLP.
* ``mpc``: solve times and success rate of the MPC on recorded scenes.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_write_text, check_writable_file

PARTS = ("env", "kan", "mpc")
MPC_SCENES = Path(__file__).resolve().parent / "data" / "mpc_scenes.json"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "part",
        nargs="?",
        default="all",
        choices=[*PARTS, "all"],
        help="what to measure (default all)",
    )
    p.add_argument("--json", type=Path, default=None, help="write the figures as a JSON object")
    p.add_argument(
        "--sim-seconds", type=float, default=600.0, help="[s] simulated time per env measurement"
    )
    p.add_argument("--seed", type=int, default=0)


def bench_env_mode(mode: str, sim_seconds: float, seed: int, **env_kw: Any) -> dict[str, float]:
    """Environment vs bare libsumo on the same episodes (seeds ``seed``, ``seed + 1``, ...)."""
    import libsumo

    from kdqn_sumo.env import RoundaboutEnv

    rng = np.random.default_rng(seed)
    env = RoundaboutEnv(mode=mode, **env_kw)
    try:
        env.reset(seed=seed)  # warm-up: the first start of SUMO is not part of the figure
        steps_per_episode: list[int] = []
        sim_total = 0.0
        ep = 0
        t0 = time.perf_counter()
        while sim_total < sim_seconds:
            env.reset(seed=seed + ep)
            done = False
            while not done:
                _, _, term, trunc, info = env.step(int(rng.integers(5)))
                done = term or trunc
            steps = round(info["sim_time_s"] / env.dt)
            steps_per_episode.append(steps)
            sim_total += steps * env.dt
            ep += 1
        wall_env = time.perf_counter() - t0
    finally:
        env.close()

    bare = RoundaboutEnv(mode=mode, ego_driver="sumo")
    try:
        bare.reset(seed=seed)
        t0 = time.perf_counter()
        for i, steps in enumerate(steps_per_episode):
            bare.reset(seed=seed + i)
            for _ in range(steps):
                libsumo.simulationStep()
        wall_bare = time.perf_counter() - t0
    finally:
        bare.close()
    env_rate = sim_total / wall_env
    bare_rate = sim_total / wall_bare
    return {
        f"env.{mode}.sim_seconds_per_second": env_rate,
        f"env.{mode}.bare_libsumo_sim_seconds_per_second": bare_rate,
        f"env.{mode}.ratio_to_bare": env_rate / bare_rate,
        f"env.{mode}.episodes": float(len(steps_per_episode)),
        f"env.{mode}.sim_seconds": sim_total,
    }


def bench_highway_env(sim_seconds: float, seed: int) -> dict[str, float]:
    """highway-env's roundabout-v0 with a random policy, if it is installed."""
    try:
        import gymnasium as gym
        import highway_env  # noqa: F401
    except ImportError:
        return {}
    env = gym.make("roundabout-v0")
    freq = env.unwrapped.config.get("policy_frequency", 1)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    sim, ep = 0.0, 0
    t0 = time.perf_counter()
    while sim < sim_seconds:
        env.reset(seed=seed + ep)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(int(rng.integers(5)))
            sim += 1.0 / freq
            done = term or trunc
        ep += 1
    wall = time.perf_counter() - t0
    env.close()
    return {"env.highway_env_roundabout.sim_seconds_per_second": sim / wall}


def bench_env(sim_seconds: float, seed: int) -> dict[str, float]:
    out: dict[str, float] = {}
    for mode in ("normal", "hard"):
        out.update(bench_env_mode(mode, sim_seconds, seed))
    hw = bench_highway_env(min(sim_seconds, 200.0), seed)
    out.update(hw)
    if hw:
        ref = hw["env.highway_env_roundabout.sim_seconds_per_second"]
        for mode in ("normal", "hard"):
            out[f"env.{mode}.speedup_vs_highway_env"] = (
                out[f"env.{mode}.sim_seconds_per_second"] / ref
            )
    return out


def bench_kan() -> dict[str, float]:
    from kdqn_sumo.learner import bench_networks

    return bench_networks()


def bench_mpc(seed: int) -> dict[str, float]:
    from kdqn_sumo import mpc

    if MPC_SCENES.is_file():
        scenes, source = mpc.load_scenes(MPC_SCENES), "recorded"
    else:
        scenes, source = mpc.synthetic_scenes(300, seed), "synthetic"
    out = mpc.bench_mpc(scenes)
    out["mpc.scenes_recorded"] = float(source == "recorded")
    return out


def main(args: argparse.Namespace) -> int:
    if args.sim_seconds <= 0:
        raise UserError(f"--sim-seconds must be positive, got {args.sim_seconds}")
    if args.json is not None:
        check_writable_file(args.json)
    parts = PARTS if args.part == "all" else (args.part,)
    results: dict[str, Any] = {}
    for part in parts:
        if part == "env":
            results.update(bench_env(args.sim_seconds, args.seed))
        elif part == "kan":
            results.update(bench_kan())
        elif part == "mpc":
            results.update(bench_mpc(args.seed))
    width = max(len(k) for k in results) if results else 0
    for key, value in results.items():
        print(
            f"{key:<{width}}  {value:.4g}"
            if isinstance(value, float)
            else f"{key:<{width}}  {value}"
        )
    if args.json is not None:
        payload = {
            **results,
            "machine": {
                "python": platform.python_version(),
                "processor": platform.machine(),
                "cpus": _cpus(),
            },
        }
        atomic_write_text(args.json, json.dumps(payload, indent=2, sort_keys=True) + "\n")
        print(f"wrote {args.json}")
    return 0


def _cpus() -> int:
    import os

    return (
        len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    )
