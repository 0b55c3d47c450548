"""The command-line flags that configure the roundabout environment, shared by ``run``, ``train``
and ``eval``, and what they resolve to (the env's keyword arguments).

Each shared flag is defined once here (:data:`ENV_FLAGS`: one default, one help text); a command
adds the ones it takes with :func:`add_env_flags`, in the order of its ``--help``. A leaf
module: it imports no command module, so every command may import it.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from kdqn_sumo.config import HORIZON_STEPS
from kdqn_sumo.errors import UserError
from kdqn_sumo.world.scenario import HDV_DRIVERS, MODES


def non_negative_int(text: str) -> int:
    """An argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    value = non_negative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


# flag (without "--") -> its add_argument keywords: the one definition of each env flag.
ENV_FLAGS: dict[str, dict[str, Any]] = {
    "no-inspector": dict(action="store_true", help="switch the action inspector off (ablation)"),
    "no-mpc": dict(
        action="store_true",
        help="switch the MPC off: track the target speed directly, within the ego's "
        "acceleration limits",
    ),
    "traffic-measures": dict(
        action="store_true",
        help="SUMO's edge data per episode: ring density, flow, speed and the wait at the entries",
    ),
    "no-planner": dict(
        action="store_true",
        help="switch the route planner off: shortest route, no planner lane in P_t (ablation)",
    ),
    "horizon": dict(
        type=int,
        default=HORIZON_STEPS,
        help=f"inspector prediction steps T_n (default {HORIZON_STEPS})",
    ),
    # the world, the HDVs' driver and the demand (overriding the mode's preset)
    "world": dict(
        choices=("paper", "physical"),
        default=None,
        help="paper: the paper's ring, no curve-speed cap (default); physical: every lane capped "
        "at 5.5 m/s^2 of lateral acceleration",
    ),
    "hdv-driver": dict(
        choices=tuple(HDV_DRIVERS),
        default=None,
        help="the HDVs' driver: paper (SUMO's defaults, the default) or calibrated (junction "
        "and lane-change parameters fitted to HCM 2010's entry capacity; README)",
    ),
    "hdvs": dict(
        type=int,
        default=None,
        metavar="N",
        help="circulating HDVs at the ego's start (default: the mode's, normal 6, hard 10)",
    ),
    "merge-rate": dict(
        type=float,
        default=None,
        metavar="R",
        help="merging HDVs per entrance [veh/h] (default: the mode's, normal 144, hard 216)",
    ),
    "time-cost": dict(
        type=float,
        default=None,
        metavar="C",
        help="reward -C per second on the road, beside eq. 11 (not the paper's; default 0)",
    ),
    "observe-lane": dict(
        action="store_true",
        default=None,
        help="the ego's lane (0 right/outer, 1 left/inner) as a ninth ego feature of the "
        "observation (not the paper's state)",
    ),
    "emergency-rate": dict(
        type=float,
        default=None,
        metavar="R",
        help="SUMO's emergency vehicles (vClass emergency, blue-light device) per entrance "
        "[veh/h], routed like the merging HDVs (default 0: none)",
    ),
    "observe-emergency": dict(
        action="store_true",
        default=None,
        help="one more feature per neighbour slot of the observation: 1 for an emergency "
        "vehicle (not the paper's state)",
    ),
    "no-emergency-response": dict(
        action="store_true",
        default=None,
        help="switch the inspector's response to emergency vehicles off (they are then "
        "predicted and checked as HDVs)",
    ),
    "net": dict(type=Path, default=None, help="network file (default: the committed one)"),
    "route-file": dict(
        type=Path, default=None, help="route file (default: scenarios/<mode>.rou.xml)"
    ),
}
# The demand flags: every command that builds the roundabout takes them (eval: to evaluate a
# policy on another demand than its training run's).
DEMAND_FLAGS: tuple[str, ...] = (
    "world", "hdv-driver", "hdvs", "merge-rate", "time-cost", "observe-lane", "emergency-rate",
    "observe-emergency", "no-emergency-response",
)  # fmt: skip


def add_env_flags(
    p: argparse.ArgumentParser,
    names: Sequence[str],
    *,
    horizon_default: int | None = HORIZON_STEPS,
    horizon_type: Callable[[str], int] = int,
) -> None:
    """Add the flags ``names`` (keys of :data:`ENV_FLAGS`) to ``p``, in that order.

    ``horizon_default=None`` lets a command tell a ``--horizon`` given from one not given
    (``train``: a resumed run must match its checkpoint's); the help names
    :data:`~kdqn_sumo.config.HORIZON_STEPS` all the same, the horizon such a command then uses.
    ``horizon_type``: ``train`` refuses a negative horizon while parsing, ``run`` when it
    resolves the options (:func:`env_kwargs`).
    """
    for name in names:
        kw = ENV_FLAGS[name]
        if name == "horizon":
            kw = {**kw, "default": horizon_default, "type": horizon_type}
        p.add_argument(f"--{name}", **kw)


def read_overrides(text: str, flag: str = "--config") -> dict[str, Any]:
    """``flag`` (``train --config``, ``run --inspector-config``): a JSON object given inline (it
    starts with ``{``) or a file holding one.

    Raises:
        UserError: one line: the file cannot be read, or it is not a JSON object.
    """
    if text.lstrip().startswith("{"):
        source, raw = flag, text
    else:
        source = f"{flag} {text}"
        path = Path(text)
        if path.is_dir():
            raise UserError(f"{source}: is a directory, expected a JSON file or object")
        try:
            raw = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise UserError(f"{source}: cannot read it ({exc.strerror or exc})") from None
        except UnicodeDecodeError:
            raise UserError(f"{source}: not a text file (expected JSON)") from None
    try:
        overrides = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise UserError(f"{source}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(overrides, dict):
        raise UserError(f"{source}: expected a JSON object, got {type(overrides).__name__}")
    return overrides


def reward_config(time_cost: float):
    """Eq. 11's weights with a time cost of ``time_cost`` [1/s] (``--time-cost``)."""
    from kdqn_sumo.env import RewardConfig

    if not (math.isfinite(time_cost) and time_cost >= 0.0):
        raise UserError(f"--time-cost must be a finite number >= 0, got {time_cost}")
    return RewardConfig(time_cost=time_cost)


def demand_kwargs(args: argparse.Namespace) -> dict:
    """The env's demand overrides from the :data:`DEMAND_FLAGS` (and the reward's time cost,
    which ``train`` records and ``eval`` reuses the same way)."""
    kw = {}
    if getattr(args, "time_cost", None) is not None:
        kw["reward"] = reward_config(args.time_cost)
    if getattr(args, "observe_lane", False):
        kw["observe_lane"] = True
    if getattr(args, "world", None) is not None:
        kw["world"] = args.world
    if getattr(args, "hdv_driver", None) is not None:
        kw["hdv_driver"] = args.hdv_driver
    if getattr(args, "hdvs", None) is not None:
        kw["hdvs"] = args.hdvs
    if getattr(args, "merge_rate", None) is not None:
        kw["merge_rate_veh_h"] = args.merge_rate
    if getattr(args, "emergency_rate", None) is not None:
        kw["emergency_rate_veh_h"] = args.emergency_rate
    if getattr(args, "observe_emergency", False):
        kw["observe_emergency"] = True
    if getattr(args, "no_emergency_response", False):
        kw["emergency_response"] = False
    return kw


def env_kwargs(args: argparse.Namespace) -> dict:
    """Environment keyword arguments from ``run``'s env flags (``--mode`` and every flag of
    :data:`ENV_FLAGS`), validated."""
    if args.mode not in MODES:
        raise UserError(f"unknown mode {args.mode!r} (expected one of: {', '.join(MODES)})")
    if args.horizon < 0:
        raise UserError(f"--horizon must be >= 0, got {args.horizon}")
    kw = {
        "mode": args.mode,
        "inspector": not args.no_inspector,
        "mpc": not args.no_mpc,
        "planner": not args.no_planner,
        "horizon": args.horizon,
        **demand_kwargs(args),
        **({"traffic_measures": True} if getattr(args, "traffic_measures", False) else {}),
    }
    for opt, key in (("net", "net_file"), ("route_file", "route_file")):
        path = getattr(args, opt, None)
        if path is not None:
            if not Path(path).is_file():
                raise UserError(f"{opt.replace('_', '-')} not found: {path}")
            kw[key] = str(path)
    check_env_config(kw)  # with the files: --route-file excludes --merge-rate, --hdv-driver
    return kw


def check_env_config(kw: dict) -> None:
    """Build the env's config now, so that a bad value is one line before any work."""
    from kdqn_sumo.env import EnvConfig

    try:
        EnvConfig(**kw)
    except ValueError as exc:
        raise UserError(str(exc)) from None
