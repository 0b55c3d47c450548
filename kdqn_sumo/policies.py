"""Policies that need no training: the one-line rules, and the lookahead that measures the room.

* :func:`keep_right`: LANE_RIGHT while the ego is on an entrance lane left of the rightmost,
  then FASTER (the rule-based reference above the floors).
* :class:`Lookahead`: at each decision it tries every action on an exact copy of the running
  simulation, runs each copy ``horizon_s`` seconds ahead through the same safety layer with a
  fixed rollout policy, and keeps the action with the best outcome: no collision first, then an
  arrival (the sooner the better), then the distance driven. It is a one-step rollout policy
  (Bertsekas' rollout algorithm) over the floor it rolls out with.

How a copy is made: ``os.fork()``. libsumo runs SUMO inside this process, so a child process
holds a copy of everything at once: SUMO's vehicles, its random generators and its output
buffers, the safety layer's state (the MPC's warm start, the route plan), the environment's own
generators. The child continues exactly as the parent would: :func:`branch` with the actions the
parent then takes gives the parent's trajectory byte for byte (``tests/test_policies.py``). The
other two ways were checked and rejected: ``simulation.saveState``/``loadState`` does not
reproduce the run (``../shared/DESIGN.md``: vehicles inserted after the save differ by up to
25 m), and replaying the episode from its seed costs the whole episode so far for every action
and decision.

A copy must leave no trace in the parent. Open files are shared with the parent through their
file descriptions (one offset for both), so the child first points every descriptor of a
regular file elsewhere: files open for writing (SUMO's outputs and log, our CSVs) and the
standard streams to ``/dev/null``, files open for reading to a fresh description of the same
file at the same offset (SUMO reads its route file as the simulation advances). It ignores
SIGINT and SIGTERM (a stop ends the parent's episode first), sends its outcome back through a
pipe and ends with ``os._exit``, which flushes no buffer of the parent's. POSIX only.

The copies share the episode's random future: what SUMO's HDVs will do in the next
``horizon_s`` seconds, the copy sees. The lookahead is therefore an optimistic measure of the
room above the floor (perfect foresight over a short horizon), not a policy a car could run.
"""

from __future__ import annotations

import fcntl
import math
import os
import pickle
import signal
import stat
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from kdqn_sumo.world.records import Action, Road

ROLLOUT_POLICIES: tuple[str, ...] = ("faster", "idle", "keep-right")


def keep_right(obs: object, env: Any) -> int:
    """``keep-right``: LANE_RIGHT while the ego is on an entrance lane left of the rightmost,
    else FASTER. The right entrance lane joins the outer ring lane and yields only to it; the
    left one crosses the outer lane onto the inner and must wait for a gap in both."""
    ego = env.unwrapped.ego_state
    if ego is not None and ego.road is Road.APPROACH and ego.lane_index > 0:
        return int(Action.LANE_RIGHT)
    return int(Action.FASTER)


def rule(name: str) -> Callable[[object, Any], int]:
    """The fixed policy ``act(obs, env) -> action`` of a rule's name (:data:`ROLLOUT_POLICIES`)."""
    if name == "keep-right":
        return keep_right
    constant = {"faster": int(Action.FASTER), "idle": int(Action.IDLE)}
    if name not in constant:
        raise ValueError(f"unknown rule {name!r}: expected one of {', '.join(ROLLOUT_POLICIES)}")
    action = constant[name]
    return lambda obs, env: action


# ------------------------------------------------------------------------------------------------
# A copy of the running episode


@dataclass(frozen=True)
class Outcome:
    """What a copy saw after its first action, over its horizon."""

    action: int  # the first action it took
    collision: bool  # the ego collided (collider or victim)
    arrived: bool  # the ego reached its outlet
    time_s: float  # [s] simulated: to the collision, the arrival, the episode's end or the horizon
    distance_m: float  # [m] driven by the ego over the ground
    decisions: int  # decisions taken, the first included
    trace: bytes = b""  # with record=True: the observations, speeds and vehicle positions

    def key(self) -> tuple[bool, bool, float]:
        """Larger is better: no collision first, then an arrival (sooner), then the distance."""
        return (not self.collision, self.arrived, -self.time_s if self.arrived else self.distance_m)


def _private_files(keep: Sequence[int]) -> None:
    """In a forked child: give every regular file a description of its own (see the module
    docstring), so that nothing the child reads or writes moves or fills the parent's files."""
    devnull = os.open(os.devnull, os.O_RDWR)
    for name in os.listdir("/proc/self/fd"):
        fd = int(name)
        if fd == devnull or fd in keep:
            continue
        try:
            st = os.fstat(fd)
            flags = fcntl.fcntl(fd, fcntl.F_GETFL)
        except OSError:  # the listing's own descriptor, or one closed meanwhile
            continue
        if fd in (1, 2) or (
            stat.S_ISREG(st.st_mode) and flags & os.O_ACCMODE != os.O_RDONLY
        ):  # a standard stream, or a file written
            os.dup2(devnull, fd)
        elif stat.S_ISREG(st.st_mode):  # a file read: the same file at the same offset
            offset = os.lseek(fd, 0, os.SEEK_CUR)
            fresh = os.open(os.readlink(f"/proc/self/fd/{fd}"), os.O_RDONLY)
            os.lseek(fresh, offset, os.SEEK_SET)
            os.dup2(fresh, fd)
            os.close(fresh)


def _trace_of(env: Any, obs: np.ndarray, info: dict) -> list:
    """One decision's record: the observation's bytes, the ego's speed samples and every
    vehicle's pose and speed as SUMO holds them (float64, exactly)."""
    poses = sorted(env.unwrapped.adapter.vehicle_poses(), key=lambda p: p.id)
    return [obs.tobytes(), list(info.get("speed_samples", ())), poses]


def _drive(
    env: Any, obs: np.ndarray, actions: Sequence[int] | None, first: int,
    rollout: Callable[[object, Any], int], n_decisions: int, record: bool,
) -> Outcome:  # fmt: skip
    """Run the copy: ``first``, then ``actions`` (or the rollout policy) for ``n_decisions``."""
    collision = arrived = False
    distance = time_s = 0.0
    trace: list = []
    done = False
    k = 0
    while not done and k < n_decisions:
        if k == 0:
            action = first
        elif actions is not None:
            action = actions[k]
        else:
            action = rollout(obs, env)
        obs, _, terminated, truncated, info = env.step(action)
        k += 1
        done = terminated or truncated
        collision |= bool(info["collision"])
        arrived |= bool(info["arrived"])
        distance += float(info["distance_m"])
        time_s += len(info["speed_samples"]) * env.unwrapped.dt
        if record:
            trace.append(_trace_of(env, obs, info))
    return Outcome(
        first, collision, arrived, time_s, distance, k, pickle.dumps(trace) if record else b""
    )


def _fork(run: Callable[[], Outcome]) -> tuple[int, int]:
    """Start ``run`` in a forked copy of this process; (pid, read end of its result pipe)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the copy
        status = 0
        try:
            os.close(r)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            _private_files(keep=(w,))
            try:
                payload = pickle.dumps(("ok", run()))
            except BaseException:  # noqa: BLE001  (reported to the parent, which raises)
                payload = pickle.dumps(("error", traceback.format_exc()))
            view = memoryview(payload)
            while view:
                view = view[os.write(w, view) :]
        except BaseException:  # noqa: BLE001  (nothing may escape into the parent's code)
            status = 1
        finally:
            os._exit(status)
    os.close(w)
    return pid, r


def _collect(pid: int, r: int) -> Outcome:
    chunks = []
    with os.fdopen(r, "rb") as f:
        while chunk := f.read(1 << 16):
            chunks.append(chunk)
    _, status = os.waitpid(pid, 0)
    if not chunks:
        raise RuntimeError(f"lookahead copy {pid} ended without a result (status {status})")
    kind, value = pickle.loads(b"".join(chunks))
    if kind != "ok":
        raise RuntimeError(f"lookahead copy failed:\n{value}")
    return value


def branch(
    env: Any,
    obs: np.ndarray,
    firsts: Sequence[int],
    *,
    n_decisions: int,
    rollout: Callable[[object, Any], int] | None = None,
    actions: Sequence[int] | None = None,
    record: bool = False,
    parallel: int = 0,
) -> list[Outcome]:
    """Run one copy of the episode per first action, each for ``n_decisions`` decisions: the
    first action, then ``actions[1:]`` if given, else the ``rollout`` policy. ``parallel``
    copies run at once (0: as many as the machine has CPUs); the episode itself is untouched.
    """
    if rollout is None and actions is None and n_decisions > 1:
        raise ValueError("branch: give the rollout policy or the actions after the first")
    if actions is not None and len(actions) < n_decisions:
        raise ValueError(f"branch: {len(actions)} actions for {n_decisions} decisions")
    if env.unwrapped.cfg.gui:
        raise ValueError("branch: a sumo-gui simulation cannot be copied (it runs in sumo-gui)")
    at_once = max(1, parallel or os.cpu_count() or 1)
    outcomes: list[Outcome] = []
    running: list[tuple[int, int]] = []
    for first in firsts:
        running.append(
            _fork(lambda a=first: _drive(env, obs, actions, a, rollout, n_decisions, record))
        )
        if len(running) >= at_once:
            outcomes.append(_collect(*running.pop(0)))
    outcomes.extend(_collect(*job) for job in running)
    return outcomes


# ------------------------------------------------------------------------------------------------
# The lookahead policy


@dataclass(frozen=True)
class LookaheadConfig:
    horizon_s: float = 10.0  # [s] simulated by each copy, its first decision included
    rollout: str = "faster"  # the fixed policy of the copies after their first action
    parallel: int = 0  # copies run at once (0: as many as the machine has CPUs)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.horizon_s) and self.horizon_s > 0):
            raise ValueError(
                f"lookahead-horizon must be a number of seconds > 0, got {self.horizon_s}"
            )
        if self.rollout not in ROLLOUT_POLICIES:
            raise ValueError(
                f"unknown rollout policy {self.rollout!r}: expected one of "
                f"{', '.join(ROLLOUT_POLICIES)}"
            )
        if self.parallel < 0:
            raise ValueError(f"lookahead-parallel must be >= 0, got {self.parallel}")


class Lookahead:
    """The lookahead policy (see the module docstring): ``act(obs, env) -> action``.

    Candidates are tried in the order rollout-first-action, then the others by index, and
    equal outcomes go to the earlier one: where no action changes anything, the lookahead
    drives exactly as its rollout policy.
    """

    def __init__(self, cfg: LookaheadConfig | None = None) -> None:
        self.cfg = cfg or LookaheadConfig()
        self._rollout = rule(self.cfg.rollout)
        self.last: list[Outcome] = []  # the outcomes of the last decision's copies

    def act(self, obs: np.ndarray, env: Any) -> int:
        inner = env.unwrapped
        decision_s = inner.cfg.decision_period * inner.cfg.step_length
        n = max(1, int(np.ceil(self.cfg.horizon_s / decision_s - 1e-9)))
        default = self._rollout(obs, env)
        firsts = [default, *(a for a in range(int(env.action_space.n)) if a != default)]
        self.last = branch(
            env, obs, firsts, n_decisions=n, rollout=self._rollout, parallel=self.cfg.parallel
        )
        best = max(self.last, key=Outcome.key)  # max keeps the first of equal keys
        return best.action


__all__ = [
    "ROLLOUT_POLICIES",
    "Lookahead",
    "LookaheadConfig",
    "Outcome",
    "branch",
    "keep_right",
    "rule",
]
