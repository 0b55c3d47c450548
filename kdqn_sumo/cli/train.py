"""``kdqn-sumo train``: train K-DQN (``--algo kdqn``), the MLP DQN baseline (``--algo dqn``) or
the paper's other benchmarks PPO, A2C and ACKTR (``--algo ppo|a2c|acktr``,
:mod:`kdqn_sumo.learning.baselines`).

Writes into ``--out DIR``:

* ``config.json`` -- the resolved configs (``run``, ``learner``: the DQN learner with its nested
  ``kan``, or the PPO/A2C/ACKTR config);
* ``episodes.csv`` -- one row per training episode (:mod:`kdqn_sumo.world.metrics`, phase
  ``train``);
* ``checkpoint.pt`` -- networks, optimizer, replay memory (DQN) or the partly filled rollout
  buffer (PPO/A2C/ACKTR), step counters, RNG states and the CSV rows so far; written atomically
  every ``--checkpoint-every`` episodes and at the end.

With ``--eval-every K`` (off by default) the greedy policy is validated every K episodes on
validation seeds (:mod:`kdqn_sumo.learning.validation`; ``--validation-episodes``,
``--select-by``, ``--patience``, ``--min-steps``), in this process and without changing the training episodes,
and the run folder also gets ``validation.csv`` (one row per validation) and ``best.pt`` (the
checkpoint at the best validation score, in ``checkpoint.pt``'s format, written atomically;
``eval --checkpoint DIR/best.pt`` takes it). With ``--patience P`` training stops once P
validations in a row did not beat the best, but not before ``--min-steps`` training steps;
``--episodes`` is then the most it trains. The
validation state (its rows, the best score, the patience counter) is in every checkpoint, so
``--resume`` continues it as an uninterrupted run would, and a run stopped early stays stopped.

``--resume`` continues from ``checkpoint.pt`` with the checkpoint's learner config (``--episodes``
may raise the total): episode ``e`` is always seeded from (seed, e) and the learner state is
restored exactly, so an interrupted-and-resumed run writes the same CSV rows as an
uninterrupted one; this holds for every algorithm (PPO/A2C/ACKTR checkpoint their partly
filled rollout buffer). Ctrl-C (SIGINT) or SIGTERM (a scheduler's stop) lets the current
episode finish, saves a checkpoint and exits with status 130 or 143 (:mod:`kdqn_sumo.cli.signals`; a
second signal aborts at once; the last checkpoint stays valid). One run folder is trained by one
process at a time: a second ``train`` on it is refused (a ``flock`` on the folder).

Every argument is checked before anything is built or written: a bad one leaves no run folder
behind. An episode in which SUMO fails ends with ``end_reason`` ``sumo_error: ...`` (the CSV
keeps it, the summary counts it) and training goes on with the next episode.

Without ``--env`` the environment is ``kdqn_sumo/Roundabout-v0`` (``--mode``, ``--horizon``,
``--no-inspector``, ``--no-mpc``); with ``--env ID`` any registered gymnasium environment with a
Box observation and a Discrete action space (e.g. ``CartPole-v1``), for which the CSV's ``mode``
column holds the environment id.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from kdqn_sumo import ENV_ID
from kdqn_sumo.cli.options import (
    DEMAND_FLAGS,
    add_env_flags,
    check_env_config,
    demand_kwargs,
    non_negative_int,
    positive_int,
    read_overrides,
    reward_config,
)
from kdqn_sumo.cli.signals import GracefulStop
from kdqn_sumo.config import HORIZON_STEPS, config_from_dict, config_to_dict, write_config
from kdqn_sumo.env_factory import make_env, space_dims
from kdqn_sumo.errors import UserError
from kdqn_sumo.io import check_creatable_dir, ensure_writable_dir, exclusive_dir
from kdqn_sumo.learning.validation import SELECT_BY, ValidationConfig, Validator
from kdqn_sumo.world.metrics import EpisodeCsv
from kdqn_sumo.world.scenario import MODES

if TYPE_CHECKING:  # torch and Stable-Baselines3 are imported by the run, not by the parser
    import gymnasium as gym

    from kdqn_sumo.learning.baselines import OnPolicyAgent
    from kdqn_sumo.learning.learner import DQNAgent

# The --algo names (INTERFACE.md): learner.ALGOS, then baselines.ALGOS (a test holds them equal),
# written out so that building the command line imports neither torch nor Stable-Baselines3.
ALL_ALGOS: tuple[str, ...] = ("kdqn", "dqn", "dqn-wide", "ppo", "a2c", "acktr")
CONFIG_NAME = "config.json"
CSV_NAME = "episodes.csv"
CHECKPOINT_NAME = "checkpoint.pt"
BEST_NAME = "best.pt"  # --eval-every: the checkpoint at the best validation score
VALIDATION_NAME = "validation.csv"  # --eval-every: one row per validation
VALIDATION_EPISODES = 20  # --validation-episodes' default
CSV_INTERVAL_S = 5.0  # [s] the training CSV is rewritten at most this often (and at checkpoints)


@dataclass(frozen=True)
class RunConfig:
    """What a training run is: algorithm, environment, seed and bookkeeping."""

    algo: str  # kdqn | dqn | ppo | a2c | acktr
    env_id: str  # gymnasium id
    mode: str  # normal | hard for the roundabout; the env id for --env runs
    seed: int  # seeds the learner (numpy Generator, torch) and, with the episode index, the env
    episodes: int  # total number of training episodes
    preset: str  # learner hyper-parameter preset (learner.PRESETS)
    checkpoint_every: int  # [episodes] between checkpoints
    inspector: bool | None = None  # roundabout only: action inspector on
    mpc: bool | None = None  # roundabout only: MPC on (else the PID fallback)
    horizon: int | None = None  # roundabout only: inspector prediction horizon T_n [steps]
    planner: bool | None = None  # roundabout only: route planner on (BFS route, P_t's lane)
    world: str | None = None  # roundabout only: "paper" or "physical" (None: paper)
    hdv_driver: str | None = None  # roundabout only: HDV_DRIVERS' name (None: paper)
    hdvs: int | None = None  # roundabout only: circulating HDVs (None: the mode's preset)
    merge_rate_veh_h: float | None = None  # roundabout only: [veh/h] per entrance (None: preset)
    time_cost: float | None = None  # roundabout only: [1/s] reward per second (None: eq. 11's 0)
    observe_lane: bool | None = None  # roundabout only: the ego's lane in the observation
    torch_threads: int = 1  # torch intra-op threads (small networks: 1 is fastest)
    # roundabout only (issue 32), recorded only when set (OPTIONAL_RUN_KEYS): emergency
    # vehicles per entrance [veh/h], their marker in the observation, the inspector's response
    emergency_rate_veh_h: float | None = None
    observe_emergency: bool | None = None
    emergency_response: bool | None = None

    def env_kwargs(self) -> dict[str, Any]:
        if self.env_id != ENV_ID:
            return {}
        return {
            "mode": self.mode,
            "inspector": self.inspector,
            "planner": self.planner,
            "mpc": self.mpc,
            "horizon": self.horizon,
            **{k: v for k, v in (("world", self.world), ("hdv_driver", self.hdv_driver),
                                 ("hdvs", self.hdvs),
                                 ("merge_rate_veh_h", self.merge_rate_veh_h)) if v is not None},
            **({"reward": reward_config(self.time_cost)} if self.time_cost is not None else {}),
            **({"observe_lane": True} if self.observe_lane else {}),
            **({"emergency_rate_veh_h": self.emergency_rate_veh_h}
               if self.emergency_rate_veh_h else {}),
            **({"observe_emergency": True} if self.observe_emergency else {}),
            **({"emergency_response": False} if self.emergency_response is False else {}),
        }  # fmt: skip

    def as_dict(self) -> dict[str, Any]:
        """The run as checkpoints and ``config.json`` record it: the options added later
        (:data:`OPTIONAL_RUN_KEYS`) only when set, so that a run without them is recorded byte
        for byte as before."""
        d = config_to_dict(self)
        return {k: v for k, v in d.items() if k not in OPTIONAL_RUN_KEYS or v is not None}


# RunConfig fields recorded only when set (RunConfig.as_dict)
OPTIONAL_RUN_KEYS = ("emergency_rate_veh_h", "observe_emergency", "emergency_response")


# ------------------------------------------------------------------------------------------------
# Command line


# train's env flags (options.ENV_FLAGS), in the order of its --help
ENV_FLAG_NAMES: tuple[str, ...] = ("no-inspector", "no-mpc", *DEMAND_FLAGS, "no-planner", "horizon")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--algo",
        choices=ALL_ALGOS,
        required=True,
        help="kdqn (KAN), dqn (MLP), or the on-policy benchmarks ppo, a2c, acktr",
    )
    parser.add_argument("--mode", choices=MODES, help="roundabout traffic mode (default normal)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="run seed (default 0)")
    parser.add_argument(
        "--episodes", type=non_negative_int, default=1000, help="total training episodes"
    )
    # --horizon defaults to None: a resumed run must match its checkpoint's horizon, and
    # resolve_run then takes HORIZON_STEPS, the default its help names
    add_env_flags(parser, ENV_FLAG_NAMES, horizon_default=None, horizon_type=non_negative_int)
    parser.add_argument(
        "--env", metavar="ID", help="another gymnasium id (Box obs, Discrete actions)"
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="run folder")
    parser.add_argument("--resume", action="store_true", help="continue from DIR/checkpoint.pt")
    parser.add_argument(
        "--checkpoint-every",
        type=positive_int,
        default=50,
        metavar="N",
        help="episodes (default 50)",
    )
    parser.add_argument(
        "--preset",
        default="auto",
        help="learner hyper-parameters: a preset of learner.PRESETS (kdqn, dqn, dqn-wide) or "
        "baselines.PRESETS (ppo, a2c, acktr), e.g. paper or cartpole (default auto: cartpole "
        "for CartPole-*, else paper)",
    )
    parser.add_argument(
        "--config",
        metavar="JSON",
        help='overrides of the learner config: a JSON object such as {"lr": 1e-3, "kan": '
        '{"grid_size": 8}}, or the path of a file holding one (ppo/a2c/acktr: the fields of '
        'their config, e.g. {"n_steps": 64})',
    )
    parser.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1)")
    parser.add_argument(
        "--eval-every",
        type=non_negative_int,
        default=0,
        metavar="K",
        help="every K training episodes, run the greedy policy on validation seeds (disjoint "
        "from the training and held-out ones) and write DIR/validation.csv and, at each new "
        "best score, DIR/best.pt (default 0: no validation)",
    )
    parser.add_argument(
        "--validation-episodes",
        type=positive_int,
        metavar="V",
        help=f"episodes per validation: validation episodes 0..V-1 of the run seed, the same "
        f"each time (default {VALIDATION_EPISODES})",
    )
    parser.add_argument(
        "--select-by",
        choices=SELECT_BY,
        help="the validation score: reward (mean episode reward, the default) or speed (mean "
        "avg_speed_mps, a collided episode counting as 0 m/s)",
    )
    parser.add_argument(
        "--patience",
        type=non_negative_int,
        metavar="P",
        help="stop when P validations in a row did not improve the best score; --episodes is "
        "then the maximum (default 0: never stop early)",
    )
    parser.add_argument(
        "--min-steps",
        type=non_negative_int,
        metavar="N",
        help="--patience stops no run before N training environment steps, e.g. the epsilon "
        "decay's 20000, so that a run is not judged before it has explored (default 0)",
    )


def resolve_validation(args: argparse.Namespace) -> ValidationConfig | None:
    """The validation of ``--eval-every`` (None when it is 0, the default).

    Raises:
        UserError: ``--validation-episodes``, ``--select-by``, ``--patience`` or
            ``--min-steps`` without ``--eval-every``.
    """
    if not args.eval_every:
        given = [
            flag
            for flag, value in (
                ("--validation-episodes", args.validation_episodes),
                ("--select-by", args.select_by),
                ("--patience", args.patience),
                ("--min-steps", args.min_steps),
            )
            if value is not None
        ]
        if given:
            raise UserError(f"{', '.join(given)}: needs --eval-every K (K >= 1)")
        return None
    return ValidationConfig(
        eval_every=args.eval_every,
        episodes=args.validation_episodes or VALIDATION_EPISODES,
        select_by=args.select_by or "reward",
        patience=args.patience or 0,
        min_steps=args.min_steps or 0,
    )


def resolve_run(args: argparse.Namespace) -> tuple[RunConfig, Any]:
    """The run and learner configs of a new run, from the command line."""
    if args.env:
        given = [
            flag
            for flag, on in (
                ("--mode", args.mode is not None),
                ("--no-inspector", args.no_inspector),
                ("--no-planner", args.no_planner),
                ("--no-mpc", args.no_mpc),
                ("--horizon", args.horizon is not None),
                ("--hdvs", args.hdvs is not None),
                ("--world", args.world is not None),
                ("--hdv-driver", args.hdv_driver is not None),
                ("--merge-rate", args.merge_rate is not None),
                ("--time-cost", args.time_cost is not None),
                ("--observe-lane", bool(args.observe_lane)),
                ("--emergency-rate", args.emergency_rate is not None),
                ("--observe-emergency", bool(args.observe_emergency)),
                ("--no-emergency-response", bool(args.no_emergency_response)),
            )
            if on
        ]
        if given:
            raise UserError(
                f"{', '.join(given)}: only for the roundabout, not for --env {args.env}"
            )
        env_id, mode, extra = args.env, args.env, {}
    else:
        env_id, mode = ENV_ID, args.mode or "normal"
        horizon = HORIZON_STEPS if args.horizon is None else args.horizon
        extra = {
            "inspector": not args.no_inspector,
            "mpc": not args.no_mpc,
            "planner": not args.no_planner,
            "horizon": horizon,
            "world": args.world,
            "hdv_driver": args.hdv_driver,
            "hdvs": args.hdvs,
            "merge_rate_veh_h": args.merge_rate,
            "time_cost": args.time_cost,
            "observe_lane": args.observe_lane,
            "emergency_rate_veh_h": args.emergency_rate or None,
            "observe_emergency": args.observe_emergency,
            "emergency_response": False if args.no_emergency_response else None,
        }
        check_env_config({"mode": mode, **demand_kwargs(args)})
    preset = args.preset
    if preset == "auto":
        preset = "cartpole" if env_id.startswith("CartPole") else "paper"
    learner = algo_preset(preset, args.algo)
    if args.config is not None:
        learner = _apply_overrides(learner, args.config)
    run = RunConfig(
        algo=args.algo,
        env_id=env_id,
        mode=mode,
        seed=args.seed,
        episodes=args.episodes,
        preset=preset,
        checkpoint_every=args.checkpoint_every,
        torch_threads=args.threads,
        **extra,
    )
    return run, learner


def algo_preset(name: str, algo: str) -> Any:
    """The hyper-parameters of preset ``name`` for ``algo``: a :class:`LearnerConfig` for
    kdqn/dqn, a :mod:`kdqn_sumo.learning.baselines` config for ppo/a2c/acktr.

    Raises:
        UserError: no preset ``name`` for ``algo`` (the message lists the ones there are).
    """
    from kdqn_sumo.learning import baselines, learner

    presets = baselines.PRESETS if algo in baselines.ALGOS else learner.PRESETS
    if algo not in presets.get(name, {}):
        known = ", ".join(sorted(p for p, by_algo in presets.items() if algo in by_algo))
        raise UserError(f"--preset {name}: no such preset for {algo} (expected one of: {known})")
    return presets[name][algo]


def _apply_overrides(base: Any, text: str) -> Any:
    overrides = read_overrides(text)
    merged = config_to_dict(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):  # e.g. "kan"
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    try:
        return config_from_dict(type(base), merged)
    except UserError as exc:
        raise UserError(f"--config: {exc}") from None


def _check_resumable(ckpt: dict[str, Any], run: RunConfig, path: Path) -> None:
    old = ckpt["run"]
    for key in (
        "algo", "env_id", "mode", "seed", "inspector", "mpc", "horizon", "planner", "hdvs",
        "merge_rate_veh_h", "world", "hdv_driver", "time_cost", "observe_lane",
        *OPTIONAL_RUN_KEYS,
    ):  # fmt: skip
        was = old.get(key, True if key == "planner" and old.get("env_id") == ENV_ID else None)
        if was != getattr(run, key):
            raise UserError(
                f"{path} was trained with {key}={was!r}, the command asks for "
                f"{key}={getattr(run, key)!r}"
            )


def _rolling(rows: list[dict[str, Any]], key: str, n: int = 100) -> float:
    tail = rows[-n:]
    return float(np.mean([float(r[key]) for r in tail])) if tail else math.nan


def main(args: argparse.Namespace) -> int:
    # Everything that can be checked without writing is checked first: a bad argument leaves
    # no run folder behind.
    run, learner_cfg = resolve_run(args)
    validation = resolve_validation(args)
    if args.resume and (args.config is not None or args.preset != "auto"):
        raise UserError(
            "--resume continues with the checkpoint's learner config; drop --config/--preset"
        )
    out = check_creatable_dir(args.out)
    ckpt_path, csv_path = out / CHECKPOINT_NAME, out / CSV_NAME
    if args.resume and not ckpt_path.is_file():
        raise UserError(f"--resume: no checkpoint at {ckpt_path}")
    env = make_env(run.env_id, run.seed, **run.env_kwargs())
    try:
        ensure_writable_dir(out)
        with exclusive_dir(out, "train"):
            return _start(args, run, learner_cfg, validation, env, out, ckpt_path, csv_path)
    finally:
        env.close()


def _start(
    args: argparse.Namespace,
    run: RunConfig,
    learner_cfg: Any,
    validation: ValidationConfig | None,
    env: gym.Env,
    out: Path,
    ckpt_path: Path,
    csv_path: Path,
) -> int:
    """A new or resumed run in ``out``, which this process holds (checked again under the lock:
    another process may have written it meanwhile)."""
    names = (CHECKPOINT_NAME, CSV_NAME, CONFIG_NAME, BEST_NAME, VALIDATION_NAME)
    for name in names:  # left by a process killed mid-write
        for tmp in out.glob(f".{name}.*.tmp"):
            tmp.unlink(missing_ok=True)
    import torch

    from kdqn_sumo.learning import baselines
    from kdqn_sumo.learning.learner import DQNAgent, load_checkpoint
    from kdqn_sumo.learning.validation import check_resumable

    rows: list[dict[str, Any]] = []
    agent_state: dict[str, Any] | None = None
    validator = None if validation is None else Validator(validation, run.seed, run.algo, run.mode)
    if args.resume:
        ckpt = load_checkpoint(ckpt_path)
        _check_resumable(ckpt, run, ckpt_path)
        check_resumable(ckpt.get("validation"), validation, ckpt_path)
        try:
            learner_cfg = config_from_dict(type(learner_cfg), ckpt["learner"])
            run = dataclasses.replace(run, preset=ckpt["run"]["preset"])
            rows = [dict(r) for r in ckpt["rows"]]
            agent_state = ckpt["agent"]
            if validator is not None:
                validator.load_state_dict(ckpt["validation"])
        except (KeyError, TypeError) as exc:
            raise UserError(f"{ckpt_path} is not a complete kdqn_sumo checkpoint ({exc})") from None
    elif ckpt_path.exists() or csv_path.exists():
        raise UserError(f"{out} already holds a run; use --resume to continue it or another --out")
    else:  # a run killed before its first checkpoint may have left these
        for name in (BEST_NAME, VALIDATION_NAME):
            (out / name).unlink(missing_ok=True)

    torch.set_num_threads(run.torch_threads)
    torch.manual_seed(run.seed)
    obs_dim, n_actions = space_dims(env)
    agent: DQNAgent | OnPolicyAgent
    if run.algo in baselines.ALGOS:
        agent = baselines.OnPolicyAgent(obs_dim, n_actions, run.algo, learner_cfg, run.seed)
    else:
        agent = DQNAgent(obs_dim, n_actions, run.algo, learner_cfg, seed=run.seed)
    if agent_state is not None:
        try:
            agent.load_state_dict(agent_state)
        except (KeyError, ValueError, RuntimeError) as exc:
            raise UserError(f"{ckpt_path} does not match this run: {exc}") from None
    if validation is None:
        write_config(out / CONFIG_NAME, run=run.as_dict(), learner=learner_cfg)
    else:
        write_config(
            out / CONFIG_NAME, run=run.as_dict(), learner=learner_cfg, validation=validation
        )
    csv = EpisodeCsv(csv_path, rows, min_interval_s=CSV_INTERVAL_S)
    csv.flush()
    if validator is not None:
        validator.write_csv(out / VALIDATION_NAME)
    return _train(env, agent, run, learner_cfg, csv, ckpt_path, obs_dim, n_actions, validator)


def _train(
    env: gym.Env,
    agent: DQNAgent | OnPolicyAgent,
    run: RunConfig,
    learner_cfg: Any,
    csv: EpisodeCsv,
    ckpt_path: Path,
    obs_dim: int,
    n_actions: int,
    validator: Validator | None = None,
) -> int:
    from tqdm import tqdm

    from kdqn_sumo.learning import baselines
    from kdqn_sumo.learning.learner import DQNAgent, save_checkpoint, train_episodes

    def payload() -> dict[str, Any]:
        return {
            "run": run.as_dict(),
            "learner": config_to_dict(learner_cfg),
            "obs_dim": obs_dim,
            "n_actions": n_actions,
            "agent": agent.state_dict(),
            "rows": csv.rows,
            **({} if validator is None else {"validation": validator.state_dict()}),
        }

    def checkpoint() -> None:
        csv.flush()  # the CSV on disk has the rows the checkpoint has
        save_checkpoint(ckpt_path, payload())

    def validate(done: int) -> bool:
        """Validate after ``done`` episodes (best.pt at a new best); False if a signal cut it
        short (a resumed run validates again)."""
        assert validator is not None
        row = validator.run(env, agent, done, stop=lambda: bool(stop))
        if row is None:
            return False
        if row["best"]:
            save_checkpoint(ckpt_path.parent / BEST_NAME, payload())  # atomic, as checkpoint.pt
        validator.write_csv(ckpt_path.parent / VALIDATION_NAME)
        return True

    start = len(csv.rows)
    collisions: deque[int] = deque((int(r["collision"]) for r in csv.rows[-100:]), maxlen=100)
    t0, steps0 = time.perf_counter(), agent.env_steps
    bar = tqdm(
        total=run.episodes, initial=start, desc=f"{run.algo} {run.mode}", unit="ep", disable=None
    )
    episodes = train_episodes if isinstance(agent, DQNAgent) else baselines.train_episodes
    stop = GracefulStop("train", "saving a checkpoint")
    with bar, stop.installed():
        if validator is not None and validator.due(start):  # resumed before a due validation
            validate(start)
        training = episodes(
            env, agent, episodes=run.episodes, run_seed=run.seed, mode=run.mode, start_episode=start
        )
        over = bool(stop) or (validator is not None and validator.stopped)
        for row in () if over else training:
            csv.append(row)
            collisions.append(int(row["collision"]))
            bar.update(1)
            explore = (
                {"eps": f"{agent.epsilon:.2f}"}
                if isinstance(agent, DQNAgent)
                else {"updates": str(agent.updates)}
            )
            bar.set_postfix(
                R=f"{float(row['reward']):.1f}",
                coll=f"{100.0 * sum(collisions) / len(collisions):.0f}%",
                v=f"{float(row['avg_speed_mps']):.1f}",
                **explore,
                refresh=False,
            )
            done = row["episode"] + 1
            if stop:
                break
            if validator is not None and validator.due(done):
                if not validate(done) or validator.stopped or stop:
                    break  # a signal during the validation, or the patience ran out
            if done % run.checkpoint_every == 0 and done < run.episodes:
                checkpoint()
    checkpoint()
    wall = time.perf_counter() - t0
    n = len(csv.rows)
    summary = (
        f"{run.algo} on {run.mode}: {n}/{run.episodes} episodes, {agent.env_steps} steps "
        f"({agent.env_steps - steps0} in {wall:.1f} s); last 100 episodes: "
        f"reward {_rolling(csv.rows, 'reward'):.2f}, "
        f"collision rate {100 * _rolling(csv.rows, 'collision'):.1f} %, "
        f"avg speed {_rolling(csv.rows, 'avg_speed_mps'):.2f} m/s"
    )
    sumo_errors = sum(str(r.get("end_reason", "")).startswith("sumo_error") for r in csv.rows)
    if sumo_errors:
        summary += f"; {sumo_errors} episode(s) ended by a SUMO error (end_reason in the CSV)"
    if validator is not None:
        summary += f"; {validator.summary()}"
    print(summary)
    print(f"wrote {csv.path}, {ckpt_path}, {ckpt_path.parent / CONFIG_NAME}")
    if validator is not None:
        best = ckpt_path.parent / BEST_NAME
        print(
            f"wrote {ckpt_path.parent / VALIDATION_NAME}" + (f", {best}" if best.is_file() else "")
        )
    if stop:
        print(
            f"interrupted by {stop.name}: resume with --resume --out {ckpt_path.parent}",
            file=sys.stderr,
        )
        return stop.status
    return 0
