"""``kdqn-sumo eval``: greedy evaluation of a training checkpoint on held-out seeds.

The policy is ``argmax_a Q(s, a)`` of the checkpoint's Q-network (kdqn, dqn) or the deterministic
action ``argmax_a pi(a|s)`` of its actor-critic (ppo, a2c, acktr); no exploration, no learning.
Evaluation episode ``i`` of ``--seed S`` is seeded with ``episode_seed(S, i, held_out=True)``,
which lies in [2^30, 2^31) while every training episode seed lies in [0, 2^30): evaluation never
replays a traffic scene used for training, whatever the seeds of the two runs. Rows have
``phase=eval``. The CSV is rewritten (atomically) after every episode; SIGINT or SIGTERM ends
the command after the current episode with status 130 or 143, and ``--resume`` continues the
CSV with the next episode (the rows are those of an uninterrupted run: every episode has its
own seed and the policy is greedy).

:func:`load_policy` is the reusable part (``kdqn-sumo run --policy CHECKPOINT``).
"""

from __future__ import annotations

import argparse
import sys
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
    reward_config,
)
from kdqn_sumo.cli.signals import GracefulStop
from kdqn_sumo.config import config_from_dict
from kdqn_sumo.env_factory import make_env, space_dims
from kdqn_sumo.errors import UserError
from kdqn_sumo.io import check_writable_file
from kdqn_sumo.world.metrics import EpisodeCsv, EpisodeRecorder, resumable_rows
from kdqn_sumo.world.scenario import MODES

if TYPE_CHECKING:  # torch and Stable-Baselines3 are imported where used, not for the parser
    from kdqn_sumo.learning.baselines import GreedyActorCritic
    from kdqn_sumo.learning.learner import GreedyPolicy


def load_policy(path: Path) -> GreedyPolicy | GreedyActorCritic:
    """The greedy policy of a checkpoint written by ``kdqn-sumo train``.

    The returned object has ``act(obs) -> int``, ``q_values(obs) -> np.ndarray`` (shape
    ``(n_actions,)``: the Q-values, or for ppo/a2c/acktr the action probabilities) and
    ``select_action(q) -> int``; ``policy.info`` holds ``algo``, ``env_id``, ``mode``,
    ``env_kwargs``, ``obs_dim`` and ``n_actions`` of the training run.

    Raises:
        UserError: missing, truncated or corrupt checkpoint, or one of another kind.
    """
    from kdqn_sumo.learning import baselines
    from kdqn_sumo.learning.learner import (
        ALGOS,
        GreedyPolicy,
        LearnerConfig,
        load_checkpoint,
        make_q_network,
    )

    ckpt = load_checkpoint(path)
    try:
        run = ckpt["run"]
        algo = run["algo"]
        obs_dim, n_actions = int(ckpt["obs_dim"]), int(ckpt["n_actions"])
        if algo in baselines.ALGOS:
            cfg = config_from_dict(baselines.config_class(algo), ckpt["learner"])
            net = baselines.make_policy_network(obs_dim, n_actions, cfg)
            net.load_state_dict(ckpt["agent"]["policy"])
        elif algo in ALGOS:
            cfg = config_from_dict(LearnerConfig, ckpt["learner"])
            net = make_q_network(algo, obs_dim, n_actions, cfg)
            net.load_state_dict(ckpt["agent"]["q_net"])
        else:
            raise ValueError(f"unknown algo {algo!r}")
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise UserError(f"{path} is not a usable kdqn_sumo checkpoint ({exc})") from None
    env_kwargs = {
        k: run.get(k, True)  # a checkpoint from before --no-planner had the planner on
        for k in ("mode", "inspector", "mpc", "horizon", "planner")
        if run["env_id"] == ENV_ID
    }
    env_kwargs |= {
        k: run[k]
        for k in ("world", "hdv_driver", "hdvs", "merge_rate_veh_h", "emergency_rate_veh_h")
        if run.get(k) is not None
    }  # a demand the policy was trained on, unless eval overrides it
    if run["env_id"] == ENV_ID and run.get("time_cost") is not None:
        env_kwargs["reward"] = reward_config(run["time_cost"])  # the reward it was trained on
    if run["env_id"] == ENV_ID and run.get("observe_lane"):
        env_kwargs["observe_lane"] = True  # the observation it was trained on
    if run["env_id"] == ENV_ID and run.get("observe_emergency"):
        env_kwargs["observe_emergency"] = True
    if run["env_id"] == ENV_ID and run.get("emergency_response") is False:
        env_kwargs["emergency_response"] = False  # the layer it was trained with
    info = {
        "algo": algo,
        "env_id": run["env_id"],
        "mode": run["mode"],
        "env_kwargs": env_kwargs,
        "obs_dim": obs_dim,
        "n_actions": n_actions,
    }
    info["path"] = str(path)
    if algo in baselines.ALGOS:
        return baselines.GreedyActorCritic(net, n_actions, info)
    return GreedyPolicy(net, n_actions, info)


def check_fits(policy: GreedyPolicy | GreedyActorCritic, env_id: str, env: Any) -> None:
    """Refuse a checkpoint whose network does not fit ``env`` (trained on another environment,
    or on the roundabout with another observation), before it is asked for an action.

    Raises:
        UserError: one line naming the checkpoint, what it was trained on and what ``env`` is.
    """
    info = policy.info
    dims = space_dims(env)
    if info["env_id"] == env_id and dims == (info["obs_dim"], info["n_actions"]):
        return
    raise UserError(
        f"checkpoint {info.get('path', '')} does not fit {env_id} (observation {dims[0]}, "
        f"{dims[1]} actions): it was trained on {info['env_id']} (observation "
        f"{info['obs_dim']}, {info['n_actions']} actions)"
        + (" with --observe-lane" if info["env_kwargs"].get("observe_lane") else "")
        + (" with --observe-emergency" if info["env_kwargs"].get("observe_emergency") else "")
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", type=Path, required=True, metavar="PATH")
    parser.add_argument(
        "--mode", choices=MODES, help="roundabout traffic mode (default: the training mode)"
    )
    parser.add_argument("--episodes", type=non_negative_int, default=100, help="default 100")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="evaluation seed")
    parser.add_argument("--csv", type=Path, required=True, metavar="PATH", help="per-episode CSV")
    add_env_flags(parser, DEMAND_FLAGS)
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the episodes already in --csv (after an interruption)",
    )


def evaluate(
    policy: GreedyPolicy | GreedyActorCritic,
    *,
    mode: str | None,
    episodes: int,
    seed: int,
    demand: dict[str, Any] | None = None,
    csv: EpisodeCsv | None = None,
    stop: GracefulStop | None = None,
) -> list[dict[str, Any]]:
    """Greedy episodes of ``policy`` on held-out seeds; one CSV row each.

    With ``csv`` the episodes continue after its rows (a resumed evaluation) and each row is
    written as soon as its episode ends; ``stop`` (a signal) ends the loop after an episode.
    """
    from kdqn_sumo.learning.learner import episode_seed, run_episode

    info = policy.info
    kwargs = dict(info["env_kwargs"])
    label = info["mode"]
    if mode is not None:
        if info["env_id"] != ENV_ID:
            raise UserError(
                f"--mode {mode}: checkpoint {info.get('path', '')} was trained on "
                f"{info['env_id']}, it does not fit the roundabout"
            )
        kwargs["mode"] = label = mode
    if demand:  # --hdvs / --merge-rate: another demand than the training run's
        if info["env_id"] != ENV_ID:
            raise UserError(
                f"--hdvs/--merge-rate/--time-cost apply to the roundabout, not to {info['env_id']}"
            )
        kwargs.update(demand)
        check_env_config(kwargs)
    env = make_env(info["env_id"], seed, **kwargs)
    try:
        check_fits(policy, info["env_id"], env)
        rows: list[dict[str, Any]] = []
        for i in range(len(csv.rows) if csv is not None else 0, episodes):
            rec = EpisodeRecorder(algo=info["algo"], mode=label, seed=seed, episode=i, phase="eval")
            row = run_episode(env, policy, seed=episode_seed(seed, i, held_out=True), recorder=rec)
            rows.append(row)
            if csv is not None:
                csv.append(row)
            if stop:
                break
        return rows
    finally:
        env.close()


def main(args: argparse.Namespace) -> int:
    csv = EpisodeCsv(check_writable_file(args.csv))
    policy = load_policy(args.checkpoint)
    label = args.mode or policy.info["mode"]
    if args.resume:
        csv.rows = resumable_rows(
            args.csv, algo=policy.info["algo"], mode=label, seed=args.seed, phase="eval"
        )
        if len(csv.rows) > args.episodes:
            raise UserError(
                f"--resume: {args.csv} already has {len(csv.rows)} episodes, more than "
                f"--episodes {args.episodes}"
            )
    stop = GracefulStop("eval", "writing the CSV")
    with stop.installed():
        evaluate(
            policy, mode=args.mode, episodes=args.episodes, seed=args.seed,
            demand=demand_kwargs(args), csv=csv, stop=stop,
        )  # fmt: skip
    csv.flush()
    rows = csv.rows
    if rows:
        mean = {
            k: float(np.mean([float(r[k]) for r in rows]))
            for k in ("reward", "collision", "arrived", "avg_speed_mps")
        }
        print(
            f"eval {policy.info['algo']} on {rows[0]['mode']}: {len(rows)} episodes, reward "
            f"{mean['reward']:.2f}, collision rate {100 * mean['collision']:.1f} %, arrived "
            f"{100 * mean['arrived']:.1f} %, avg speed {mean['avg_speed_mps']:.2f} m/s"
        )
    print(f"wrote {csv.path}")
    if stop:
        print(f"interrupted by {stop.name}: continue with --resume", file=sys.stderr)
        return stop.status
    return 0
