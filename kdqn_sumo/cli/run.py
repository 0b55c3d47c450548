"""``kdqn-sumo run``: headless episodes with a fixed policy, one CSV row per episode.

Policies: ``idm`` (SUMO drives the ego with its IDM and right-of-way rules: a sane reference),
``random`` (uniform actions from a seeded generator), the constant floors ``faster`` (always
FASTER) and ``idle`` (always IDLE: the ego keeps its initial target speed), the rule
``keep-right`` (LANE_RIGHT while the ego is on an entrance's left lane, then always FASTER: the
right entrance lane joins the outer ring lane and yields to it alone), or the path of a
checkpoint written by ``kdqn-sumo train`` (its greedy policy). Every policy but ``idm`` goes
through the safety layer and the controller like a learned one.

Episode ``i`` of ``--seed S`` is reset with ``episode_seed(S, i, held_out=True)``, the seeds that
``kdqn-sumo eval`` uses: a run is reproducible, runs with different seeds see disjoint sets of
episodes (not S + i, which made seeds 0, 1 and 2 share almost all their episodes), and a fixed
policy run with seed S meets exactly the traffic that ``eval --seed S`` shows a trained policy.

The CSV is rewritten (atomically) after every episode. SIGINT or SIGTERM ends the run after the
current episode with status 130 or 143 (:mod:`kdqn_sumo.cli.signals`), and ``--resume`` continues
the CSV: the resumed rows are those of an uninterrupted run (each episode has its own seed; the
``random`` policy's generator is advanced past the actions of the episodes already done).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from kdqn_sumo.cli.decision_log import DecisionLog
from kdqn_sumo.cli.options import DEMAND_FLAGS, add_env_flags, env_kwargs, read_overrides
from kdqn_sumo.cli.signals import GracefulStop
from kdqn_sumo.errors import UserError
from kdqn_sumo.io import check_writable_file, ensure_writable_dir
from kdqn_sumo.policies import ROLLOUT_POLICIES, LookaheadConfig, keep_right
from kdqn_sumo.world.metrics import EpisodeCsv, EpisodeRecorder, resumable_rows

if TYPE_CHECKING:
    from kdqn_sumo.safety.config import InspectorConfig

# run's env flags (options.ENV_FLAGS), in the order of its --help
ENV_FLAG_NAMES: tuple[str, ...] = (
    "no-inspector", "no-mpc", "traffic-measures", "no-planner", "horizon", *DEMAND_FLAGS, "net",
    "route-file",
)  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", default="normal", help="traffic mode: normal or hard (default normal)")
    add_env_flags(p, ENV_FLAG_NAMES)
    p.add_argument(
        "--policy",
        default="idm",
        help="idm, random, faster, idle, keep-right, lookahead (tries every action on a copy of "
        "the simulation), or a checkpoint path (default idm)",
    )
    p.add_argument(
        "--inspector-config",
        metavar="JSON",
        help="overrides of the action inspector's parameters (InspectorConfig, "
        'kdqn_sumo/safety/config.py): a JSON object such as {"leader_reach": 50}, or the path '
        "of a file holding one; --horizon sets T_n",
    )
    p.add_argument(
        "--lookahead-horizon",
        type=float,
        default=None,
        metavar="S",
        help="--policy lookahead: seconds each copy runs ahead, its first decision included "
        f"(default {LookaheadConfig.horizon_s:g})",
    )
    p.add_argument(
        "--lookahead-rollout",
        default=None,
        choices=ROLLOUT_POLICIES,
        help=f"--policy lookahead: the copies' policy after their first action "
        f"(default {LookaheadConfig.rollout})",
    )
    p.add_argument("--episodes", type=int, default=10, help="number of episodes (default 10)")
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="run seed: episode i is reset with episode_seed(seed, i) (default 0)",
    )
    p.add_argument("--csv", type=Path, required=True, help="per-episode CSV to write")
    p.add_argument(
        "--sumo-output",
        type=Path,
        default=None,
        help="keep SUMO's tripinfo, fcd and collision files here, and a decision log per episode",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the episodes already in --csv (after an interruption)",
    )
    p.add_argument(
        "--gui", action="store_true", help="watch the episodes in sumo-gui (the same episodes)"
    )
    p.add_argument(
        "--gui-delay",
        type=float,
        default=100.0,
        help="sumo-gui's delay per 0.1 s step in ms (default 100: real time; 0: as fast as it goes)",
    )


@dataclass
class Summary:
    episodes: int = 0
    collisions: int = 0
    arrivals: int = 0
    reward: float = 0.0
    speed: float = 0.0

    def add(self, row: dict) -> None:
        """Add a row (as recorded, or as read back from the CSV by ``--resume``)."""
        self.episodes += 1
        self.collisions += int(row["collision"])
        self.arrivals += int(row["arrived"])
        self.reward += float(row["reward"])
        self.speed += float(row["avg_speed_mps"])

    def rate(self, k: int) -> float:
        return 100.0 * k / self.episodes if self.episodes else math.nan

    def line(self) -> str:
        n = max(self.episodes, 1)
        return (
            f"episodes {self.episodes}  collision rate {self.rate(self.collisions):.1f} %  "
            f"arrival rate {self.rate(self.arrivals):.1f} %  avg speed {self.speed / n:.2f} m/s  "
            f"mean reward {self.reward / n:.2f}"
        )


# The fixed policies by name (a checkpoint path is the other kind of policy); "faster" and
# "idle" always take that action, "keep-right" is a rule on the ego's lane (resolved in
# make_policy: the env module is not imported to build the command line).
CONSTANT_POLICIES: tuple[str, ...] = ("faster", "idle")
RULE_POLICIES: tuple[str, ...] = ("keep-right",)
NAMED_POLICIES: tuple[str, ...] = (
    "idm", "random", *CONSTANT_POLICIES, *RULE_POLICIES, "lookahead",
)  # fmt: skip


def _needs_roundabout(env: object) -> None:
    if not hasattr(type(env.unwrapped), "ego_state"):  # a property: read it only after reset
        raise UserError("--policy keep-right: only for the roundabout environment")


def check_policy(name: str) -> None:
    """Raise a one-line UserError unless ``name`` is a named policy or an existing path."""
    if name not in NAMED_POLICIES and not Path(name).exists():
        raise UserError(
            f"unknown policy {name!r}: expected {', '.join(NAMED_POLICIES)} or a checkpoint path"
        )


def make_policy(
    name: str,
    seed: int,
    n_actions: int = 5,
    steps_done: int = 0,
    lookahead: LookaheadConfig | None = None,
) -> tuple[str, Callable | None, dict, Callable[[object], None]]:
    """(label, act(obs, env) -> action or None, extra env kwargs, check(env)) for a policy name
    or checkpoint; ``check(env)`` refuses a checkpoint that does not fit the environment.

    ``steps_done``: actions already taken by the episodes a resumed run keeps; the ``random``
    policy draws them from its generator first, so that it continues the same sequence.
    ``lookahead``: the lookahead policy's settings (default :class:`LookaheadConfig`).
    """
    check_policy(name)

    def fits_any(env: object) -> None:
        return None

    if name == "idm":
        return "idm", None, {"ego_driver": "sumo"}, fits_any
    if name == "random":
        rng = np.random.default_rng(seed)
        for _ in range(steps_done):  # one draw per action, exactly as act() below
            rng.integers(n_actions)
        return "random", lambda obs, env: int(rng.integers(n_actions)), {}, fits_any
    if name in CONSTANT_POLICIES:
        from kdqn_sumo.env import FASTER, IDLE

        action = {"faster": FASTER, "idle": IDLE}[name]
        return name, lambda obs, env: action, {}, fits_any
    if name == "keep-right":
        return name, keep_right, {}, _needs_roundabout
    if name == "lookahead":
        from kdqn_sumo.policies import Lookahead

        return name, Lookahead(lookahead).act, {}, _needs_roundabout
    path = Path(name)
    if path.is_dir():
        raise UserError(f"--policy {name}: is a directory, expected a checkpoint file")
    from kdqn_sumo import ENV_ID
    from kdqn_sumo.cli.evaluate import check_fits, load_policy

    policy = load_policy(path)

    def act(obs, env):
        q = getattr(policy, "q_values", None)
        if q is not None and hasattr(env.unwrapped, "set_action_preferences"):
            values = q(obs)
            env.unwrapped.set_action_preferences(values)
            return int(np.argmax(values))
        return int(policy.act(obs))

    return (
        getattr(policy, "algo", "checkpoint"),
        act,
        {},
        lambda env: check_fits(policy, ENV_ID, env),
    )


def run_episodes(
    env_kw: dict,
    policy: str,
    episodes: int,
    seed: int,
    csv_path: Path,
    progress: bool = True,
    phase: str = "eval",
    resume: bool = False,
    lookahead: LookaheadConfig | None = None,
) -> tuple[Summary, GracefulStop]:
    """Run ``episodes`` episodes and write the CSV (atomically after each episode).

    With ``resume`` the episodes already in the CSV are kept and the run continues after them.
    ``lookahead``: the settings of ``policy="lookahead"``.
    Returns the summary of all rows and the stop flag (set if a signal ended the run early).
    """
    import gymnasium as gym

    import kdqn_sumo  # noqa: F401  (registers the environment)
    from kdqn_sumo import ENV_ID
    from kdqn_sumo.learning.learner import episode_seed

    if episodes < 0:
        raise UserError(f"--episodes must be >= 0, got {episodes}")
    check_writable_file(csv_path)
    rows = []
    if resume:
        if env_kw.get("sumo_output_dir"):
            raise UserError("--resume cannot continue --sumo-output (its files are per process)")
        label = policy if policy in NAMED_POLICIES else None
        expect = {"mode": env_kw["mode"], "seed": seed, "phase": phase}
        rows = resumable_rows(csv_path, **expect, **({"algo": label} if label else {}))
        if len(rows) > episodes:
            raise UserError(
                f"--resume: {csv_path} already has {len(rows)} episodes, more than "
                f"--episodes {episodes}"
            )
    steps_done = sum(int(r["steps"]) for r in rows)
    if policy == "lookahead" and env_kw.get("gui"):
        raise UserError("--policy lookahead cannot run in sumo-gui: its copies fork libsumo")
    label, act, extra, check = make_policy(policy, seed, steps_done=steps_done, lookahead=lookahead)
    env = gym.make(ENV_ID, **{**env_kw, **extra})
    summary = Summary()
    stop = GracefulStop("run", "writing the CSV")
    bar = None
    try:
        check(env)
        if rows and rows[0]["algo"] != label:
            raise UserError(
                f"--resume: {csv_path} holds algo={rows[0]['algo']}, the policy is {label}"
            )
        csv = EpisodeCsv(csv_path, rows)
        for row in rows:
            summary.add(row)
        if progress:
            from tqdm import tqdm

            bar = tqdm(
                total=episodes,
                initial=len(rows),
                desc=f"{label} {env_kw['mode']}",
                unit="ep",
                dynamic_ncols=True,
            )
        with stop.installed():
            for i in range(len(rows), episodes):
                obs, info = env.reset(seed=episode_seed(seed, i, held_out=True))
                rec = EpisodeRecorder(label, env_kw["mode"], seed, i, phase)
                rec.start(info)
                decisions = DecisionLog.for_episode(info)  # beside SUMO's outputs, when kept
                done = False
                while not done:
                    action = 1 if act is None else act(obs, env)
                    obs, reward, terminated, truncated, info = env.step(action)
                    rec.step(reward, terminated, truncated, info)
                    if decisions is not None:
                        decisions.step(reward, info)
                    done = terminated or truncated
                if decisions is not None:
                    decisions.write()
                row = rec.row()
                csv.append(row)
                summary.add(row)
                if bar is not None:
                    bar.set_postfix(
                        coll=f"{summary.rate(summary.collisions):.0f}%",
                        arr=f"{summary.rate(summary.arrivals):.0f}%",
                        v=f"{summary.speed / summary.episodes:.1f}",
                    )
                    bar.update()
                if stop:
                    break
        if not csv.rows:
            csv.flush()
    finally:
        if bar is not None:
            bar.close()
        env.close()
    return summary, stop


def lookahead_config(args: argparse.Namespace) -> LookaheadConfig | None:
    """The lookahead's settings from ``--lookahead-*`` (None for another policy; a
    ``--lookahead-*`` flag given with another policy is an error)."""
    given = {
        k: v
        for k, v in (("horizon_s", args.lookahead_horizon), ("rollout", args.lookahead_rollout))
        if v is not None
    }
    if args.policy != "lookahead":
        if given:
            raise UserError("--lookahead-horizon and --lookahead-rollout need --policy lookahead")
        return None
    try:
        return LookaheadConfig(**given)
    except ValueError as exc:
        raise UserError(f"--{exc}") from None


# InspectorConfig fields the env sets from its own config (SafetyLayer.for_ego): an override
# of them would be silently replaced, so --inspector-config refuses them.
ENV_SET_INSPECTOR_FIELDS = ("horizon_steps", "target_speeds", "idm", "ego_brake_max")


def inspector_config(text: str | None) -> InspectorConfig | None:
    """``--inspector-config``: the inspector's defaults with these overrides (None: not given).

    Raises:
        UserError: one line: not a JSON object, an unknown field, a field the env sets, or a
            bad value.
    """
    if text is None:
        return None
    from kdqn_sumo.config import config_from_dict
    from kdqn_sumo.safety.config import InspectorConfig

    overrides = read_overrides(text, "--inspector-config")
    fixed = sorted(set(overrides) & set(ENV_SET_INSPECTOR_FIELDS))
    if fixed:
        raise UserError(
            f"--inspector-config: {', '.join(fixed)} is set by the env (--horizon for "
            "horizon_steps; the others by its own config)"
        )
    try:
        return config_from_dict(InspectorConfig, overrides)
    except UserError as exc:
        raise UserError(f"--inspector-config: {exc}") from None


def main(args: argparse.Namespace) -> int:
    kw = env_kwargs(args)
    inspector = inspector_config(args.inspector_config)
    if inspector is not None:
        kw["inspector_config"] = inspector
    lookahead = lookahead_config(args)
    if args.sumo_output is not None:
        kw["sumo_output_dir"] = str(ensure_writable_dir(args.sumo_output))
    if args.gui:
        if args.gui_delay < 0:
            raise UserError(f"--gui-delay must be >= 0 ms, got {args.gui_delay}")
        kw.update(gui=True, gui_delay_ms=args.gui_delay)
    summary, stop = run_episodes(
        kw,
        args.policy,
        args.episodes,
        args.seed,
        args.csv,
        not args.no_progress,
        resume=args.resume,
        lookahead=lookahead,
    )
    run = {"policy": args.policy, "episodes": args.episodes, "seed": args.seed}
    if lookahead is not None:
        from kdqn_sumo.config import config_to_dict

        run["lookahead"] = config_to_dict(lookahead)
    meta = record_run(args.csv, kw, run)
    print(f"{args.policy} {args.mode}: {summary.line()}")
    print(f"wrote {args.csv} and {meta}")
    if stop:
        print(f"interrupted by {stop.name}: continue with --resume", file=sys.stderr)
        return stop.status
    return 0


def record_run(csv_path: Path, env_kw: dict, run: dict) -> Path:
    """Write ``<csv>.config.json`` beside a CSV: the command line, the run's options and the
    resolved environment config, so that every result says how it was produced."""
    import shlex
    import sys

    from kdqn_sumo.config import write_config
    from kdqn_sumo.env import EnvConfig

    path = Path(csv_path).with_suffix(".config.json")
    extra = {"ego_driver": "sumo"} if run.get("policy") == "idm" else {}
    env_cfg = EnvConfig(**{**env_kw, **extra})
    command = {"argv": shlex.join(["kdqn-sumo", *sys.argv[1:]]), **run}
    write_config(path, command=command, env=env_cfg)
    return path
