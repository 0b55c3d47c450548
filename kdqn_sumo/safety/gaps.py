"""Gap acceptance at the yield line (issue 30, item 1), as traffic engineering describes drivers.

A driver at a roundabout's yield line enters only into a gap in the conflicting stream of at
least the **critical headway** t_c, and a driver entering right behind another from the same
lane does so no sooner than the **follow-up headway** t_f after it (HCM 2010, ch. 21: the entry
capacity c = A exp(-B v_c) with A = 3600 / t_f and B = (t_c - t_f / 2) / 3600). The
project's capacity comparison uses HCM 2010's two-lane entry against two conflicting lanes,
A = 1130 veh/h, B = 0.00084 (right lane) and 0.00075 h/veh (left lane)
(:mod:`kdqn_sumo.world.capacity`), which give t_f = 3.19 s and t_c = 4.62 s (right entry lane,
which merges into the outer ring lane) and 4.29 s (left, which crosses the outer lane onto the
inner): the defaults of :class:`~kdqn_sumo.safety.config.InspectorConfig`.

Here, for the ego short of a yield line it can still stop at (on an approach, or on the inner
ring lane before its exit, which crosses the outer lane: :func:`~kdqn_sumo.safety.control.
stop_line_gap`), a speed profile that commits it to the crossing (after ``gap_commit_s``, the
next look at the scene, it could no longer stop short of the line at ``ego_decel``; until then
the choice waits, as a driver's does) is **accepted** when, for every neighbour hypothesis on a
ring lane the ego's path meets past the line (the prediction's own path: where it reaches that
lane's centre line), the HDV either

* has cleared that conflict point (its rear, plus the ego's half width and the inspector's
  longitudinal margin) at least ``gap_pass_s`` before the ego reaches its line: the ego goes
  behind it; or
* reaches it (its front, less the same margin) no sooner than t_c after the ego reaches its
  line: the lag is a gap a driver accepts;

and, when a vehicle ahead on the ego's path crosses the same line (short of it, or past it
but not yet through the ego's last conflict point), the ego reaches it at least t_f after that
vehicle does. The earliest arrival and the latest clearing over a vehicle's
hypotheses count (each is a future it may have); beyond the prediction's horizon a hypothesis
keeps its last speed. Only neighbours within ``d_safe`` are seen, as by the rest of the
inspector.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.prediction import Forecast, Hypothesis, Paths, current_lane, evaluate_paths
from kdqn_sumo.world.geometry import TWO_PI, ccw_delta
from kdqn_sumo.world.records import Road, VehicleState

_STEP = 0.5  # [m] resolution of the search along the ego's path for its conflict points
_REACH = 40.0  # [m] past the line searched for them (an entry or an exit is ~20-30 m long)
_MOVING = 0.05  # [m/s] slower than this a profile that has stopped never arrives


@dataclass(frozen=True, slots=True)
class GapVerdict:
    """:func:`gap_check`'s answer for one speed profile of the ego."""

    accepted: bool
    t_line: float  # [s] the ego's arrival at its yield line (inf: it does not reach it)
    blocker: str = ""  # the vehicle that rejects the gap
    why: str = ""  # "lag" (arrives too soon after the ego), "clear" (not gone before it) or
    #                 "follow-up" (the ego too soon behind a vehicle entering ahead of it)


def arrival_time(v0: float, accel: float, v_end: float, d: float) -> float:
    """[s] until a profile from ``v0`` [m/s] with ``accel`` [m/s^2] held until ``v_end``, then
    constant, has covered ``d`` [m] (0 for d <= 0; inf if it stops short)."""
    if d <= 0.0:
        return 0.0
    v0 = max(v0, 0.0)
    if accel == 0.0 or (accel > 0.0 and v0 >= v_end) or (accel < 0.0 and v0 <= v_end):
        return d / v0 if v0 > _MOVING else math.inf
    t_r = (v_end - v0) / accel  # reaches v_end
    s_r = v0 * t_r + 0.5 * accel * t_r * t_r
    if d <= s_r:  # within the ramp: v0 t + a t^2 / 2 = d
        disc = v0 * v0 + 2.0 * accel * d
        if disc < 0.0:
            return math.inf  # braking, it stops first
        return (-v0 + math.sqrt(disc)) / accel
    return t_r + (d - s_r) / v_end if v_end > _MOVING else math.inf


def _sampled_time(s: Sequence[float], v: Sequence[float], t: np.ndarray, d: float) -> float:
    """[s] until a sampled profile (s, v at the instants ``t``) covers ``d`` [m]; beyond the
    last instant at its last speed."""
    if d <= 0.0:
        return 0.0
    for k in range(1, len(t)):
        if s[k] >= d:
            frac = (d - s[k - 1]) / max(s[k] - s[k - 1], 1e-9)
            return float(t[k - 1] + frac * (t[k] - t[k - 1]))
    return float(t[-1] + (d - s[-1]) / v[-1]) if v[-1] > _MOVING else math.inf


def _time_to(h: Hypothesis, d: float, t: np.ndarray) -> float:
    if h.profile is not None:
        return _sampled_time(h.profile[0], h.profile[1], t, d)
    return arrival_time(h.vehicle.speed, h.accel, h.v_end, d)


def conflict_points(
    fc: Forecast, row: tuple[float, ...], line_gap: float
) -> list[tuple[int, float, float]]:
    """(ring lane, polar angle [rad], distance along the path past the line [m]) of each ring
    lane the ego's path ``row`` (one of ``fc``'s) meets past its yield line ``line_gap`` [m]
    ahead of its front, other than the lane it is on: where the path's centre first comes
    within ``_STEP`` of that lane's centre radius, in path order (the left entry lane crosses
    the outer ring lane, then joins the inner one)."""
    ego, geo = fc.ego, fc.geometry
    own = current_lane(ego, geo) if ego.road is Road.RING else None
    s = np.arange(max(line_gap, 0.0), max(line_gap, 0.0) + _REACH, _STEP)[None, :]
    z = evaluate_paths(Paths.of([row]), s)[0][0]
    r = np.abs(z)
    out = []
    for lane in (0, 1):
        if lane == own:
            continue
        hit = np.flatnonzero(np.abs(r - geo.lane_radius(lane)) <= _STEP)
        if hit.size:
            k = int(hit[0])
            out.append((k, lane, math.atan2(z[k].imag, z[k].real)))
    return [(lane, th, k * _STEP) for k, lane, th in sorted(out)]


def times_at(
    hyps: Sequence[Hypothesis], lane: int, theta: float, fc: Forecast, buffer: float
) -> dict[str, tuple[float, float]]:
    """{vehicle id: (earliest arrival, latest clearing) [s]} at polar angle ``theta`` on ring
    lane ``lane`` over the hypotheses of the vehicles on that lane that pass it (those leaving
    by an exit before it do not), their fronts ``buffer`` [m] before it to their rears as far
    past it."""
    geo, cfg = fc.geometry, fc.cfg
    r = geo.lane_radius(lane)
    split = fc.ports.split
    out: dict[str, tuple[float, float]] = {}
    for h in hyps:
        n = h.vehicle
        if n.road is not Road.RING or min(max(current_lane(n, geo) + h.lane_shift, 0), 1) != lane:
            continue
        th_n = math.atan2(n.y, n.x)  # (x, y) is the front with position_reference "front")
        if cfg.position_reference != "front":
            th_n += 0.5 * n.length / r
        ahead = ccw_delta(th_n, theta)
        d_front = r * ahead
        if d_front > r * TWO_PI - (n.length + buffer):  # its front just past: still in it
            d_front -= r * TWO_PI
        if n.exit_arm is not None and ccw_delta(th_n, split[n.exit_arm][lane]) < ahead:
            continue  # it leaves before it
        t_arr = _time_to(h, d_front - buffer, fc.t)
        t_clear = _time_to(h, d_front + n.length + buffer, fc.t)
        was = out.get(n.id)
        out[n.id] = (t_arr, t_clear) if was is None else (min(was[0], t_arr), max(was[1], t_clear))
    return out


def gap_check(
    fc: Forecast,
    row: tuple[float, ...],
    line_gap: float,
    profile: tuple[float, float, float],
    *,
    critical_headway: float,
    leader: tuple[VehicleState, float] | None = None,
) -> GapVerdict:
    """Whether the ego's speed profile ``profile`` (v0 [m/s], acceleration [m/s^2] held until
    the end speed [m/s]) along its path ``row`` takes a gap a driver accepts at its yield line
    ``line_gap`` [m] ahead (see the module's docstring), with ``critical_headway`` [s] t_c for
    this crossing. ``leader``: the vehicle ahead on the path and the gap to it [m]
    (:func:`~kdqn_sumo.safety.control.path_leader`), for the follow-up headway."""
    cfg, ego = fc.cfg, fc.ego
    v0, accel, v_end = profile
    t_line = arrival_time(v0, accel, v_end, max(line_gap, 0.0))
    if not math.isfinite(t_line):
        return GapVerdict(True, t_line)  # it stops short of the line
    if can_still_stop(profile, line_gap, cfg.gap_commit_s, cfg.ego_decel):
        return GapVerdict(True, t_line)  # the choice is not made yet: decided next time
    points = conflict_points(fc, row, line_gap)
    if leader is not None and points:
        lead, gap = leader
        front = gap + lead.length  # [m] of its front ahead of the ego's
        # entering ahead of the ego: short of the line, or past it but not yet through the
        # last conflict point (a ring vehicle further on is not in the same queue)
        if front - line_gap <= points[-1][2] + lead.length:
            t_lead = (
                (line_gap - front) / lead.speed
                if lead.speed > _MOVING
                else (math.inf if front < line_gap else -math.inf)
            )
            if t_line < t_lead + cfg.follow_up_headway_s:
                return GapVerdict(False, t_line, lead.id, "follow-up")
    buffer = 0.5 * ego.width + cfg.margin_longitudinal
    for lane, theta, _ in points:
        for vid, (t_arr, t_clear) in times_at(fc.hyps, lane, theta, fc, buffer).items():
            if t_clear + cfg.gap_pass_s <= t_line:
                continue  # gone before the ego reaches its line
            if t_arr >= t_line + critical_headway:
                continue  # a lag the ego accepts
            return GapVerdict(False, t_line, vid, "lag" if t_arr >= t_line else "clear")
    return GapVerdict(True, t_line)


def can_still_stop(
    profile: tuple[float, float, float], line_gap: float, after_s: float, decel: float
) -> bool:
    """Whether the ego, driving ``profile`` (v0, acceleration, end speed) for ``after_s`` [s],
    can then still stop short of its line ``line_gap`` [m] ahead braking at ``decel``
    [m/s^2]: if so, the gap is not yet chosen (the next look decides it)."""
    v0, accel, v_end = profile
    v0 = max(v0, 0.0)
    t_r = (v_end - v0) / accel if accel != 0.0 else 0.0
    t_r = min(max(t_r, 0.0), after_s)
    v1 = max(v0 + accel * t_r, 0.0)
    s1 = v0 * t_r + 0.5 * accel * t_r * t_r + v1 * (after_s - t_r)
    return v1 * v1 <= 2.0 * decel * (line_gap - s1) and s1 < line_gap


def critical_headway(ego: VehicleState, lane_after: int, cfg: InspectorConfig) -> float:
    """[s] t_c for the ego's crossing: by its entry lane on an approach (0 right, 1 left), the
    exit's on the inner ring lane."""
    if ego.road is Road.APPROACH:
        return cfg.critical_headway_s[min(max(lane_after, 0), 1)]
    return cfg.exit_critical_headway_s


__all__ = [
    "GapVerdict", "arrival_time", "can_still_stop", "conflict_points", "critical_headway",
    "gap_check", "times_at",
]  # fmt: skip
