"""The ego's low-level controllers besides the MPC (paper Sec. IV-C and V): the IDM-following
command of the inspector's following mode (Alg. 2), the PID fallback of Alg. 3 and the
``--no-mpc`` target-speed command. Pure, no SUMO.

:func:`idm_follow_command` runs every ``follow_period`` SUMO steps while the inspector has
switched to IDM following; it predicts with :mod:`kdqn_sumo.prediction` (the inspector's model)
and judges overlaps as the inspector does (:func:`kdqn_sumo.inspector.classify_pair`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from kdqn_sumo.geometry import RoundaboutGeometry
from kdqn_sumo.idm import idm_acceleration
from kdqn_sumo.inspector import Action, InspectorConfig, Status, classify_pair, ego_path
from kdqn_sumo.prediction import (
    Paths,
    Scene,
    centre,
    current_lane,
    ego_half,
    evaluate_paths,
    hypotheses,
    near,
    port_geometry,
    predict,
    sample_times,
)
from kdqn_sumo.records import Road, VehicleState

if TYPE_CHECKING:
    from kdqn_sumo.mpc import MpcConfig

_DEFAULT_CFG = InspectorConfig()


# ---------------------------------------------------------------------------------------------
# IDM following (Alg. 2)
# ---------------------------------------------------------------------------------------------


def _follow_profiles(cfg: InspectorConfig) -> list[float]:
    """Constant accelerations [m/s^2] the following mode falls back to, highest first: half
    the IDM's a_max, holding the speed, and braking from gentle to the emergency deceleration.
    """
    a_max, b, b_max = cfg.idm.a_max, cfg.idm.comfortable_decel, cfg.idm.emergency_decel
    cand = {round(x, 6) for x in (0.5 * a_max, 0.0, -1.5, -0.5 * b, -b, -0.5 * (b + b_max))}
    return sorted(cand | {-b_max}, reverse=True)


def stop_line_gap(
    ego: VehicleState, geometry: RoundaboutGeometry, cfg: InspectorConfig | None = None
) -> float | None:
    """Distance [m] from the ego's front bumper to its yield line on an approach: the end of its
    approach lane (SUMO's stop line, ``port_end_distance`` from the centre).

    Negative (down to ``-stop_line_tolerance``) when the front has crept a little over it.
    ``None`` when the ego is not on an approach, or is farther past the line (committed).
    """
    cfg = cfg or _DEFAULT_CFG
    if ego.road is not Road.APPROACH or ego.arm is None:
        return None
    g = port_geometry(geometry, cfg.port_end_distance, cfg.entry_join_deg, cfg.exit_split_deg)
    ex, ey = g.lane_end[ego.arm][current_lane(ego, geometry)]
    cx, cy = centre(ego, cfg)
    ux, uy = math.cos(ego.heading), math.sin(ego.heading)
    gap = (ex - cx) * ux + (ey - cy) * uy - 0.5 * ego.length
    return gap if gap >= -cfg.stop_line_tolerance else None


def line_stop_acceleration(
    ego: VehicleState,
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig | None = None,
    *,
    desired_speed: float | None = None,
) -> float | None:
    """IDM's (eq. 18) acceleration [m/s^2] towards the ego's yield line, the line as a standing
    leader; None off an approach, past the line, or when stopping there would take more than the
    emergency deceleration (too late: the ego has to go on)."""
    cfg = cfg or _DEFAULT_CFG
    gap = stop_line_gap(ego, geometry, cfg)
    if gap is None:
        return None
    v_des = cfg.follow_desired_speed if desired_speed is None else desired_speed
    v_des = max(min(v_des, geometry.speed_limit), 0.1)
    a_line = idm_acceleration(
        max(ego.speed, 0.0), v_des, max(gap + cfg.idm.min_gap, 0.1), 0.0, cfg.idm
    )
    return None if a_line <= -cfg.idm.emergency_decel else a_line


def can_stop_at_line(
    ego: VehicleState, geometry: RoundaboutGeometry, cfg: InspectorConfig | None = None
) -> bool:
    """Whether the ego, on an approach, can still stop at its yield line short of the emergency
    deceleration (:func:`line_stop_acceleration`): the condition under which
    :func:`idm_follow_command` waits there for a gap (and :func:`kdqn_sumo.inspector.inspect`
    yields rather than lower the target speed)."""
    return line_stop_acceleration(ego, geometry, cfg) is not None


def idm_follow_command(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig | None = None,
    *,
    desired_speed: float | None = None,
) -> float:
    """The ego's acceleration [m/s^2] in the inspector's IDM following mode; call every step.

    1. IDM (eq. 18) behind the nearest vehicle ahead on the ego's own path (its lane, through
       the entry, round the ring and out to its outlet); free-road IDM when there is none.
    2. If that command, held over the horizon, overlaps nobody else (with the same prediction
       as :func:`inspect`), it is the answer.
    3. Otherwise, on an approach where the ego can still stop at its yield line
       (:func:`stop_line_gap`): IDM towards that line, so that it waits outside the ring for a
       gap, as the HDVs' entry rule says (Sec. IV-A).
    4. Otherwise the highest of a few slower constant accelerations (down to the emergency
       deceleration) that overlaps nobody: the wait before exiting across the outer lane, room
       for an HDV merging in; when none is clear, the one that avoids contact of the bare cars
       and whose first overlap comes latest (e.g. not braking for a vehicle closing from behind).

    Args:
        ego, neighbours, geometry, cfg: as for :func:`inspect`.
        desired_speed: IDM desired speed v_e [m/s]; default ``cfg.follow_desired_speed``.
    """
    cfg = cfg or _DEFAULT_CFG
    v_des = cfg.follow_desired_speed if desired_speed is None else desired_speed
    v_des = max(min(v_des, geometry.speed_limit), 0.1)
    v = max(ego.speed, 0.0)
    acc = idm_acceleration(v, v_des, None, None, cfg.idm)
    nbs = near(ego, neighbours, cfg.d_safe)
    if not nbs:
        return acc
    row = ego_path(ego, int(Action.IDLE), geometry, cfg)

    # 1) the leader on the ego's path: project the neighbours onto a polyline of the path.
    s_poly = np.arange(0.0, cfg.d_safe + 1.0, 1.0)[None, :]
    zp, up, _ = evaluate_paths(Paths.of([row]), s_poly)
    zn = np.array([complex(*centre(n, cfg)) for n in nbs])
    dist = np.abs(zn[:, None] - zp)  # (N, M)
    idx = np.argmin(dist, axis=1)
    lat = dist[np.arange(len(nbs)), idx]
    hn = np.exp(1j * np.array([n.heading for n in nbs], dtype=float))
    aligned = (hn * np.conj(up[0, idx])).real > 0.5  # within 60 deg of the path's direction
    on_path = (idx > 0) & (lat < 0.5 * geometry.lane_width) & aligned
    leader_id, acc_leader = None, math.inf
    if on_path.any():
        j = int(np.flatnonzero(on_path)[np.argmin(s_poly[0, idx[on_path]])])
        leader = nbs[j]
        leader_id = leader.id
        gap = float(s_poly[0, idx[j]]) - 0.5 * (ego.length + leader.length)
        acc_leader = idm_acceleration(v, v_des, gap, leader.speed, cfg.idm)
    acc = min(acc, acc_leader)

    # 2) is that IDM command itself clear of everybody else over the horizon? (A vehicle that
    #    would end up ahead in the ego's lane but is not on its path yet, e.g. one passing the
    #    entry, counts: IDM from its present distance does not see it crossing.)
    hyps = hypotheses(nbs, geometry, cfg)
    t = sample_times(cfg)
    rows: dict[str, tuple[float, ...]] = {}

    def predicted(profiles: list[float]) -> Scene:
        """The prediction of constant-acceleration profiles (one ego row each)."""
        prof = np.array(profiles, dtype=float)
        targets = np.where(prof > 0.0, v_des, np.where(prof < 0.0, 0.0, v))
        rates = (np.where(prof > 0.0, prof, 1.0), np.where(prof < 0.0, -prof, 1.0))
        return predict(
            ego, [row] * len(prof), list(targets), hyps, geometry, cfg, t, ego_half(ego, cfg),
            rates, core_from=0, rows=rows,
        )  # fmt: skip

    def judge(scene: Scene, i: int, a: float, rank: bool) -> tuple[float, bool, tuple]:
        """(acceleration, free, ranking key) of the profile of ego row ``i``."""
        assert scene.core is not None
        first, contact = math.inf, math.inf
        for j in np.flatnonzero(scene.overlap[i].any(axis=1) | scene.tail[i]):
            nb = hyps[int(j)][0]
            if nb.id == leader_id:
                continue  # followed by IDM
            res = classify_pair(scene, i, int(j), nb, ego, True, cfg)
            if res.status is Status.SAFE:
                continue
            first = min(first, float(scene.t[res.first_k]))
            if not rank:
                break
            hit = scene.core[i, int(j)]
            if hit.any():
                contact = min(contact, float(scene.t[np.argmax(hit)]))
        # Ranking when nothing is clear: no contact of the bare cars (or the latest), then
        # the latest overlap of the expanded boundary, then the least braking.
        return (a, first == math.inf, (contact, first, a))

    gap_line = stop_line_gap(ego, geometry, cfg)
    a_line = line_stop_acceleration(ego, geometry, cfg, desired_speed=v_des)
    # The slower constant accelerations of 3) below, predicted with the IDM command at once
    # (one prediction instead of two; each row's numbers are the same either way).
    lower = [a for a in _follow_profiles(cfg) if a < acc - 0.05] if a_line is None else []
    scene = predicted([acc, *lower])
    first_try = judge(scene, 0, acc, rank=a_line is None)
    if first_try[1]:
        return acc
    if a_line is not None:
        # Wait at the yield line (behind any queue) for a gap, as the HDVs do (Sec. IV-A).
        return min(a_line, acc)

    # 3) otherwise the highest slower constant acceleration that is clear; if none is, the one
    #    that avoids contact of the bare cars and whose first overlap comes latest (the least
    #    braking among equals).
    tried = [first_try, *(judge(scene, i, a, rank=True) for i, a in enumerate(lower, 1))]
    for a, free, _ in tried:
        if free:
            return a
    if ego.road is Road.APPROACH and gap_line is None:
        # Past the yield line, entering: stopping here blocks the ring. Go on as fast as the
        # IDM allows unless only braking avoids contact.
        no_contact = [r for r in tried if r[2][0] == math.inf]
        return no_contact[0][0] if no_contact else max(tried, key=lambda r: r[2])[0]
    return max(tried, key=lambda r: r[2])[0]


# ---------------------------------------------------------------------------------------------
# PID fallback (Alg. 3) and the no-MPC command
# ---------------------------------------------------------------------------------------------


@dataclass
class PidSpeedController:
    """Speed PID of Alg. 3's fallback: u = kp e + ki int(e) + kd de/dt, e = v* - v [m/s].

    The output is clipped to [a_min, a_max]; the integral only grows while the output is not
    saturated (anti-windup). ``dt`` [s] is the period between calls.
    """

    kp: float  # [1/s]
    ki: float  # [1/s^2]
    kd: float  # [-]
    a_min: float  # [m/s^2]
    a_max: float  # [m/s^2]
    dt: float  # [s]
    _integral: float = field(default=0.0, repr=False)  # [m]
    _prev_error: float | None = field(default=None, repr=False)  # [m/s]

    @classmethod
    def from_config(cls, cfg: MpcConfig) -> PidSpeedController:
        return cls(cfg.pid_kp, cfg.pid_ki, cfg.pid_kd, cfg.a_min, cfg.a_max, cfg.dt)

    def reset(self) -> None:
        self._integral = 0.0
        self._prev_error = None

    def __call__(self, speed: float, v_target: float) -> float:
        """Acceleration command [m/s^2] for this period."""
        e = v_target - speed
        de = 0.0 if self._prev_error is None else (e - self._prev_error) / self.dt
        self._prev_error = e
        raw = self.kp * e + self.ki * (self._integral + e * self.dt) + self.kd * de
        u = min(self.a_max, max(self.a_min, raw))
        if u == raw:  # not saturated: integrate
            self._integral += e * self.dt
        return u


def target_speed_acceleration(speed: float, v_target: float, cfg: MpcConfig, step: float) -> float:
    """The ``--no-mpc`` command [m/s^2]: reach v* in one step of ``step`` [s], within the limits."""
    return min(cfg.a_max, max(cfg.a_min, (v_target - speed) / step))


__all__ = [
    "PidSpeedController",
    "idm_follow_command",
    "stop_line_gap",
    "target_speed_acceleration",
]
