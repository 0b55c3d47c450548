"""``kdqn-sumo bench [env|kan|mpc|train|study|soak|all] [--json PATH]``: the performance figures
of INTERFACE.md.

Every number is measured in the run that prints it; nothing is cached or typed in.

* ``env``: simulated seconds per wall-clock second of the roundabout environment with a random
  policy and the full controller stack (planner, inspector, MPC), and of the environment alone
  (``core_*``: no inspector, no MPC), against bare libsumo stepping the same scenario (the same
  reset, then plain ``simulationStep`` calls with SUMO driving the ego) and, where highway-env is
  installed, its ``roundabout-v0`` with a random policy. Resets are timed in all of ours.
* ``kan``: training step and one-state inference of the K-DQN Q-network and the same-width MLP
  (default learner config), and ``kan_paper.*``: the KAN with the ``paper`` preset that
  ``train --algo kdqn`` uses (the regularization of eq. 8 and the sharing of eq. 9 on).
* ``mpc``: solve times and success rate of the MPC on recorded scenes.
* ``train``: decisions per second of the training loop of ``train --algo kdqn`` and
  ``--algo dqn`` (normal mode, the full stack, the ``paper`` preset) on the same episodes, the two
  timed alternately, and their ratio (:func:`bench_train`).
* ``study``: cells per minute of one 8-cell run-only study (:data:`STUDY_BENCH_SPEC`) with one
  local worker, with two, and on a local Ray instance with two CPUs (Ray's start-up, about 3 s,
  and its two worker processes are not counted; the aggregation at the end, a constant, is not
  run).
  Each study starts from an empty folder.
* ``soak``: ``--soak-resets`` resets and ``--soak-steps`` steps (default 10,000 and 100,000) of
  one environment (full stack, random policy) in this process, and the growth of its resident
  memory from after a warm-up of 500 resets to the end (``soak.rss_growth_mb``; from the first
  reset, ``soak.rss_growth_from_first_mb``; a sample every 1,000 resets,
  ``soak.rss_trace_mb``): a leak per reset or per step (SUMO, the controllers, our caches) shows
  there long before a study runs out of memory.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import statistics
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_write_text, check_writable_file

if TYPE_CHECKING:
    from kdqn_sumo.learning.learner import LearnerConfig

PARTS = ("env", "kan", "mpc", "train", "study", "soak")
TRAIN_ALGOS = ("kdqn", "dqn")  # the two learners of `bench train`: the KAN and the same-width MLP
TRAIN_WARMUP_STEPS = 64  # [decisions] past learning_starts before `bench train`'s clock starts
# resets before the baseline RSS: lazy imports, SUMO's first loads, the allocator's arenas and
# the controllers' caches filling
SOAK_WARMUP_RESETS = 500
SOAK_TRACE_EVERY = 1000  # [resets] between the RSS samples of ``soak.rss_trace_mb``
# The study of `bench study`: 8 cells of 20 random-policy episodes with the full stack (a real
# cell has 50-200; a process start, about 2 s of imports, is part of every cell's cost).
STUDY_BENCH_SPEC = """kind = "run"
episodes = 20
[grid]
policy = ["random"]
mode = ["normal"]
seed = [0, 1, 2, 3, 4, 5, 6, 7]
"""
MPC_SCENES = Path(__file__).resolve().parents[1] / "data" / "mpc_scenes.json"  # kdqn_sumo/data


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "part",
        nargs="*",
        default=["all"],
        choices=[*PARTS, "all"],
        help="what to measure, one part or several (default all)",
    )
    p.add_argument("--json", type=Path, default=None, help="write the figures as a JSON object")
    p.add_argument(
        "--sim-seconds", type=float, default=600.0, help="[s] simulated time per env measurement"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--record-scenes",
        type=int,
        default=0,
        metavar="N",
        help=f"first record N MPC scenes from random-policy SUMO episodes into {MPC_SCENES}",
    )
    p.add_argument(
        "--train-episodes",
        type=int,
        default=4,
        metavar="N",
        help="train: timed episodes per learner and round (default 4)",
    )
    p.add_argument(
        "--train-rounds", type=int, default=3, metavar="N", help="train: rounds (default 3)"
    )
    p.add_argument(
        "--train-config",
        metavar="JSON",
        default=None,
        help="train: overrides of the learner config, as `train --config` (e.g. "
        "'{\"learning_starts\": 200}' for a shorter warm-up)",
    )
    p.add_argument("--soak-resets", type=int, default=10_000, help="soak: resets (default 10000)")
    p.add_argument("--soak-steps", type=int, default=100_000, help="soak: steps (default 100000)")


def bench_env_mode(
    mode: str, sim_seconds: float, seed: int, repeats: int = 3, **env_kw: Any
) -> dict[str, float]:
    """Environment vs bare libsumo on the same episodes (seeds ``seed``, ``seed + 1``, ...).

    The two are timed alternately ``repeats`` times and each keeps its fastest round (as
    ``timeit`` does: the least disturbed by the rest of the machine); the episodes are the same
    in every round (same seeds, same random actions).
    """
    import libsumo

    from kdqn_sumo.env import RoundaboutEnv

    env = RoundaboutEnv(mode=mode, **env_kw)
    bare = None
    steps_per_episode: list[int] = []
    wall_env = wall_bare = math.inf
    try:
        for _ in range(repeats):
            env.reset(seed=seed)  # (re)start SUMO here: a start is not part of the figure
            rng = np.random.default_rng(seed)
            steps_per_episode = []
            sim_total = 0.0
            t0 = time.perf_counter()
            while sim_total < sim_seconds:
                env.reset(seed=seed + len(steps_per_episode))
                done = False
                while not done:
                    _, _, term, trunc, info = env.step(int(rng.integers(5)))
                    done = term or trunc
                steps = round(info["sim_time_s"] / env.dt)
                steps_per_episode.append(steps)
                sim_total += steps * env.dt
            wall_env = min(wall_env, time.perf_counter() - t0)

            # The same scenario with no controller: SUMO drives the ego (libsumo holds one
            # simulation per process, so the two take turns).
            bare = bare or RoundaboutEnv(mode=mode, ego_driver="sumo")
            bare.reset(seed=seed)  # as above
            t0 = time.perf_counter()
            for i, steps in enumerate(steps_per_episode):
                bare.reset(seed=seed + i)
                for _ in range(steps):
                    libsumo.simulationStep()
            wall_bare = min(wall_bare, time.perf_counter() - t0)
    finally:
        env.close()
        if bare is not None:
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
        # The environment alone (no inspector, no MPC: the target speed tracked directly), to
        # separate what the env adds to SUMO from what the safety layer and the MPC cost.
        core = bench_env_mode(mode, sim_seconds, seed, inspector=False, mpc=False)
        out[f"env.{mode}.core_sim_seconds_per_second"] = core[f"env.{mode}.sim_seconds_per_second"]
        out[f"env.{mode}.core_ratio_to_bare"] = core[f"env.{mode}.ratio_to_bare"]
    hw = bench_highway_env(min(sim_seconds, 200.0), seed)
    out.update(hw)
    if hw:
        ref = hw["env.highway_env_roundabout.sim_seconds_per_second"]
        for mode in ("normal", "hard"):
            for kind in ("", "core_"):
                out[f"env.{mode}.{kind}speedup_vs_highway_env"] = (
                    out[f"env.{mode}.{kind}sim_seconds_per_second"] / ref
                )
    return out


def _median_us(fn: Any, repeats: int, warmup: int, flush: np.ndarray | None = None) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for i in range(repeats):
        if flush is not None:
            flush.fill(i)  # evict the caches, as the environment step between updates does
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def bench_networks(
    obs_dim: int = 35,
    n_actions: int = 5,
    hidden: tuple[int, ...] = (64,),
    batch: int = 64,
    repeats: int = 1000,
    *,
    threads: int | None = 1,
    cfg: LearnerConfig | None = None,
) -> dict[str, float]:
    """Time the K-DQN Q-network against the MLP of the same layer widths.

    A *train step* is exactly :meth:`DQNAgent.gradient_step` on a fixed batch of ``batch``
    transitions: target-network forward, TD target, forward, loss (+ R(theta) if configured),
    backward, gradient clipping, Adam step. *Inference* is one state through the Q-network
    under ``torch.no_grad``. Medians over ``repeats`` calls after a warm-up, the two networks
    alternating in 5 rounds (ratios: median of the per-round ratios), with
    ``torch.set_num_threads(threads)`` (restored afterwards). ``*_cold`` figures evict the
    CPU caches (an 8 MB write) before each call, as the simulator does in a real run.
    """
    import torch
    from torch import nn

    from kdqn_sumo.learning.learner import DQNAgent, LearnerConfig, ReplayBatch, preset

    cfg = dataclasses.replace(cfg or LearnerConfig(), hidden=tuple(hidden), batch_size=batch)
    old_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        gen = torch.Generator().manual_seed(0)
        fixed = ReplayBatch(
            obs=torch.randn(batch, obs_dim, generator=gen),
            actions=torch.randint(0, n_actions, (batch,), generator=gen),
            rewards=torch.randn(batch, generator=gen),
            next_obs=torch.randn(batch, obs_dim, generator=gen),
            dones=(torch.rand(batch, generator=gen) < 0.1).float(),
        )
        state = torch.randn(1, obs_dim, generator=gen)
        flush = np.zeros(2 * 1024 * 1024, dtype=np.float32)  # 8 MB
        out: dict[str, float] = {"torch_threads": float(torch.get_num_threads())}
        agents = {
            key: DQNAgent(obs_dim, n_actions, algo, cfg, seed=0)
            for algo, key in (("kdqn", "kan"), ("dqn", "mlp"))
        }
        # ... and the KAN as `train --algo kdqn` trains it: the paper preset's regularization
        # (eq. 8) and sharing (eq. 9) on, the same widths and batch
        paper = dataclasses.replace(preset("paper", "kdqn"), hidden=cfg.hidden, batch_size=batch)
        agents["kan_paper"] = DQNAgent(obs_dim, n_actions, "kdqn", paper, seed=0)
        figures = ("train_step_ms", "train_step_ms_cold", "inference_us")
        # The two networks are timed alternately, in rounds, so that a change of machine load
        # (other processes) hits both: a figure is the median over the rounds, a ratio the
        # median of the per-round ratios.
        rounds = 5
        per_round = max(1, repeats // rounds)
        samples: dict[str, list[float]] = {f"{key}.{fig}": [] for key in agents for fig in figures}
        for r in range(rounds):
            for key, agent in agents.items():

                def infer(net: nn.Module = agent.q_net) -> None:
                    with torch.no_grad():
                        net(state)

                def step(agent: DQNAgent = agent) -> None:
                    agent.gradient_step(fixed)

                warm = max(20, repeats // 10) if r == 0 else max(20, per_round // 10)
                samples[f"{key}.train_step_ms"].append(_median_us(step, per_round, warm) / 1e3)
                samples[f"{key}.train_step_ms_cold"].append(
                    _median_us(step, max(10, per_round // 5), warm, flush) / 1e3
                )
                samples[f"{key}.inference_us"].append(_median_us(infer, 5 * per_round, warm))
        for key, agent in agents.items():
            for fig in figures:
                out[f"{key}.{fig}"] = statistics.median(samples[f"{key}.{fig}"])
            out[f"{key}.params"] = float(sum(p.numel() for p in agent.q_net.parameters()))
        for fig, name in (
            ("train_step_ms", "train_step"),
            ("train_step_ms_cold", "train_step_cold"),
            ("inference_us", "inference"),
        ):
            ratios = zip(samples[f"kan.{fig}"], samples[f"mlp.{fig}"], strict=True)
            out[f"kan_over_mlp.{name}"] = statistics.median(a / b for a, b in ratios)
        return out
    finally:
        torch.set_num_threads(old_threads)


class _SceneRecorder:
    """Wraps an env's MPC controller and keeps the inputs of every solve."""

    def __init__(self, controller, scenes: list, quota: int) -> None:
        self.controller, self.scenes, self.quota = controller, scenes, quota
        self.real_control = controller.control
        self.episode = 0

    def __call__(self, ego, v_target, neighbours, path_spec, forecast=None):
        from kdqn_sumo.safety.mpc_scenes import MpcScene

        if self.controller.will_solve(v_target) and len(self.scenes) < self.quota:
            self.scenes.append(MpcScene(ego, v_target, tuple(neighbours), path_spec, self.episode))
        return self.real_control(ego, v_target, neighbours, path_spec, forecast)


def record_mpc_scenes(
    path: Path, n: int, seed: int, modes: tuple[str, ...] = ("normal", "hard")
) -> int:
    """Record the MPC's inputs at every solve of random-policy episodes in SUMO, ``n`` scenes in
    all (half per mode), into ``path`` (:func:`kdqn_sumo.safety.mpc_scenes.save_scenes`)."""
    from kdqn_sumo.env import RoundaboutEnv
    from kdqn_sumo.safety import mpc_scenes as mpc

    scenes: list = []
    episode = 0
    for m_i, mode in enumerate(modes):
        env = RoundaboutEnv(mode=mode, inspector=False)
        rng = np.random.default_rng(seed + m_i)
        recorder = _SceneRecorder(env._mpc, scenes, (n * (m_i + 1)) // len(modes))
        env._mpc.control = recorder
        try:
            ep = 0
            while len(scenes) < recorder.quota:
                recorder.episode = episode
                env.reset(seed=seed + ep)
                done = False
                while not done and len(scenes) < recorder.quota:
                    _, _, term, trunc, _ = env.step(int(rng.integers(5)))
                    done = term or trunc
                ep += 1
                episode += 1
        finally:
            env.close()
    mpc.save_scenes(path, scenes)
    return len(scenes)


def bench_mpc(seed: int) -> dict[str, float]:
    from kdqn_sumo.safety import mpc_scenes as mpc

    if MPC_SCENES.is_file():
        scenes, recorded = mpc.load_scenes(MPC_SCENES), 1.0
    else:
        scenes, recorded = mpc.synthetic_scenes(300, seed), 0.0
    out = mpc.bench_mpc(scenes)
    out["mpc.scenes_recorded"] = recorded  # 1: recorded in SUMO (kdqn_sumo/data), 0: synthetic
    return out


def bench_train(
    seed: int, episodes: int = 4, rounds: int = 3, config: str | None = None
) -> dict[str, float]:
    """Decisions per second of the training loop of ``kdqn-sumo train --algo kdqn`` and
    ``--algo dqn`` with ``--seed seed`` (and ``--config config``): normal mode, the full stack
    (planner, inspector with T_n = 8, MPC), the ``paper`` preset, torch with 1 thread.

    Both learners train on one environment, on the same episodes (episode ``e`` seeded from
    (seed, e), as in ``train``). Each first trains untimed until it is
    :data:`TRAIN_WARMUP_STEPS` decisions past its ``learning_starts`` (SUMO and the MPC started,
    the replay memory filled, the first gradient steps taken), so that every timed decision
    carries its gradient step, as in the bulk of a real run. Then ``rounds`` rounds, each timing
    the next ``episodes`` episodes of each learner, in alternating order (kdqn, dqn; dqn, kdqn;
    ...) so that a change of machine load hits both. A rate is timed decisions over timed wall
    time; ``train.kdqn_over_dqn_wall`` the wall time per decision of K-DQN over DQN's. The
    per-episode CSV and the progress bar of ``train`` are left out (buffered, a small cost).
    """
    import torch

    from kdqn_sumo.env_factory import make_env, space_dims
    from kdqn_sumo.learning.learner import DQNAgent, train_episodes

    setups = _train_setups(seed, config)
    run = setups[TRAIN_ALGOS[0]][0]
    old_threads = torch.get_num_threads()
    torch.set_num_threads(run.torch_threads)
    torch.manual_seed(run.seed)
    env = make_env(run.env_id, run.seed, **run.env_kwargs())
    try:
        obs_dim, n_actions = space_dims(env)
        agents = {
            algo: DQNAgent(obs_dim, n_actions, algo, cfg, seed=r.seed)
            for algo, (r, cfg) in setups.items()
        }

        def play(agent: DQNAgent, first: int, n: int) -> None:
            for _ in train_episodes(
                env, agent, episodes=first + n, run_seed=run.seed, mode=run.mode,
                start_episode=first,
            ):  # fmt: skip
                pass

        start = 0  # the first timed episode: after every learner's warm-up
        for agent in agents.values():
            e = 0
            while agent.env_steps < agent.cfg.learning_starts + TRAIN_WARMUP_STEPS:
                play(agent, e, 1)
                e += 1
            start = max(start, e)
        wall = dict.fromkeys(agents, 0.0)
        decisions = dict.fromkeys(agents, 0)
        grad_steps = dict.fromkeys(agents, 0)
        for r in range(rounds):
            first = start + r * episodes
            for algo in TRAIN_ALGOS if r % 2 == 0 else TRAIN_ALGOS[::-1]:
                agent = agents[algo]
                steps0, grads0 = agent.env_steps, agent.grad_steps
                t0 = time.perf_counter()
                play(agent, first, episodes)
                wall[algo] += time.perf_counter() - t0
                decisions[algo] += agent.env_steps - steps0
                grad_steps[algo] += agent.grad_steps - grads0
    finally:
        env.close()
        torch.set_num_threads(old_threads)
    out: dict[str, float] = {"train.episodes": float(rounds * episodes)}
    for algo in TRAIN_ALGOS:
        out[f"train.{algo}.decisions_per_second"] = decisions[algo] / wall[algo]
        out[f"train.{algo}.decisions"] = float(decisions[algo])
        out[f"train.{algo}.gradient_steps"] = float(grad_steps[algo])
    out["train.kdqn_over_dqn_wall"] = (
        out["train.dqn.decisions_per_second"] / out["train.kdqn.decisions_per_second"]
    )
    return out


def _train_setups(seed: int, config: str | None) -> dict[str, tuple[Any, Any]]:
    """{algo: (run config, learner config)} of ``kdqn-sumo train --algo <algo> --mode normal
    --seed <seed> [--config <config>]``, resolved by ``train`` itself.

    Raises:
        UserError: a bad ``config`` (named ``--train-config``).
    """
    from kdqn_sumo.cli import train

    parser = argparse.ArgumentParser()
    train.add_arguments(parser)
    setups = {}
    for algo in TRAIN_ALGOS:
        argv = ["--algo", algo, "--mode", "normal", "--seed", str(seed), "--out", "unused"]
        if config is not None:
            argv += ["--config", config]
        try:
            setups[algo] = train.resolve_run(parser.parse_args(argv))
        except UserError as exc:
            raise UserError(str(exc).replace("--config", "--train-config", 1)) from None
    return setups


def bench_study() -> dict[str, float]:
    """Cells per minute of :data:`STUDY_BENCH_SPEC` on 1 and 2 local workers and on Ray with 2."""
    import contextlib
    import io
    import tempfile

    from kdqn_sumo.cli.study import run_study

    def timed(tmp: Path, name: str, **kw: Any) -> float:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            t0 = time.perf_counter()
            code = run_study(tmp / "spec.toml", tmp / name, progress=False, aggregate=False, **kw)
            wall = time.perf_counter() - t0
        if code != 0:
            raise RuntimeError(f"bench study {name}: exit status {code}")
        return 8 * 60.0 / wall

    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="kdqn_bench_study_") as d:
        tmp = Path(d)
        (tmp / "spec.toml").write_text(STUDY_BENCH_SPEC, encoding="utf-8")
        out["study.local1.cells_per_minute"] = timed(tmp, "local1", workers=1)
        out["study.local2.cells_per_minute"] = timed(tmp, "local2", workers=2)
        out["study.local2_over_local1"] = (
            out["study.local2.cells_per_minute"] / out["study.local1.cells_per_minute"]
        )
        try:
            import ray
        except ImportError:
            return out
        ray.init(num_cpus=2, log_to_driver=False, include_dashboard=False)
        try:
            # Ray's start-up includes its worker processes: start both (and import the cell
            # runner in them) before the clock starts, as a running cluster would have them.
            warm = ray.remote(num_cpus=1)(_warm_worker)
            ray.get([warm.remote() for _ in range(2)])
            out["study.ray2.cells_per_minute"] = timed(tmp, "ray2", workers=2, backend="ray")
        finally:
            ray.shutdown()
        out["study.ray2_over_local2"] = (
            out["study.ray2.cells_per_minute"] / out["study.local2.cells_per_minute"]
        )
    return out


def _rss_mb() -> float:
    """This process's resident memory now [MB] (not the peak: growth is what a leak shows)."""
    import os

    with open("/proc/self/statm", encoding="ascii") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def bench_soak(resets: int, steps: int, seed: int) -> dict[str, Any]:
    """``resets`` resets and ``steps`` steps of one full-stack environment, random actions; the
    episodes are cut so that both counts are reached together (an episode that ends early is
    simply followed by the next reset). RSS is read after the first reset (``rss_first_mb``),
    after :data:`SOAK_WARMUP_RESETS` resets or half of them (``rss_start_mb``, the baseline of
    the growth), every :data:`SOAK_TRACE_EVERY` resets (``rss_trace_mb``: [resets, MB] pairs)
    and at the end."""
    from kdqn_sumo.env import RoundaboutEnv

    rng = np.random.default_rng(seed)
    env = RoundaboutEnv(mode="normal")
    warmup = min(SOAK_WARMUP_RESETS, resets // 2)  # a short soak still has a baseline
    done_resets = done_steps = 0
    rss_first = rss0 = math.nan
    trace: list[list[float]] = []
    t0 = time.perf_counter()
    try:
        while done_resets < resets or done_steps < steps:
            if done_resets == warmup and math.isnan(rss0):
                rss0 = _rss_mb()
            if done_resets and done_resets % SOAK_TRACE_EVERY == 0:
                trace.append([float(done_resets), round(_rss_mb(), 2)])
            env.reset(seed=seed * 1_000_003 + done_resets)
            done_resets += 1
            if done_resets == 1:
                rss_first = _rss_mb()
            left = max(1, resets - done_resets + 1)
            quota = math.ceil(max(0, steps - done_steps) / left)
            for _ in range(quota):
                _, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
                done_steps += 1
                if terminated or truncated:
                    break
    finally:
        env.close()
    rss1 = _rss_mb()
    return {
        "soak.resets": float(done_resets),
        "soak.steps": float(done_steps),
        "soak.seconds": time.perf_counter() - t0,
        "soak.warmup_resets": float(warmup),
        "soak.rss_first_mb": rss_first,
        "soak.rss_start_mb": rss0,
        "soak.rss_end_mb": rss1,
        "soak.rss_growth_mb": rss1 - rss0,
        "soak.rss_growth_from_first_mb": rss1 - rss_first,
        "soak.rss_trace_mb": trace,
    }


def _warm_worker() -> int:
    import kdqn_sumo.cli.study  # noqa: F401

    time.sleep(0.5)  # hold the CPU so that the two calls land on two workers
    return os.getpid()


def main(args: argparse.Namespace) -> int:
    if args.sim_seconds <= 0:
        raise UserError(f"--sim-seconds must be positive, got {args.sim_seconds}")
    if args.json is not None:
        check_writable_file(args.json)
    if args.soak_resets < 1 or args.soak_steps < 0:
        raise UserError(
            f"--soak-resets must be >= 1 and --soak-steps >= 0, got {args.soak_resets} and "
            f"{args.soak_steps}"
        )
    if args.train_episodes < 1 or args.train_rounds < 1:
        raise UserError(
            f"--train-episodes and --train-rounds must be >= 1, got {args.train_episodes} and "
            f"{args.train_rounds}"
        )
    if args.record_scenes < 0:
        raise UserError(f"--record-scenes must be >= 0, got {args.record_scenes}")
    parts = PARTS if "all" in args.part else tuple(dict.fromkeys(args.part))
    if "train" in parts:
        _train_setups(args.seed, args.train_config)  # a bad --train-config: before any work
    if args.record_scenes:
        MPC_SCENES.parent.mkdir(parents=True, exist_ok=True)
        n = record_mpc_scenes(MPC_SCENES, args.record_scenes, args.seed)
        print(f"recorded {n} MPC scenes into {MPC_SCENES}")
    results: dict[str, Any] = {}
    for part in parts:
        if part == "env":
            results.update(bench_env(args.sim_seconds, args.seed))
        elif part == "kan":
            results.update(bench_networks())
        elif part == "mpc":
            results.update(bench_mpc(args.seed))
        elif part == "train":
            results.update(
                bench_train(args.seed, args.train_episodes, args.train_rounds, args.train_config)
            )
        elif part == "study":
            results.update(bench_study())
        elif part == "soak":
            results.update(bench_soak(args.soak_resets, args.soak_steps, args.seed))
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
