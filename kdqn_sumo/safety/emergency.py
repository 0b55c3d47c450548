"""The action inspector's response to emergency vehicles (issue 32; the paper's Sec. III: "the
action inspector identifies approaching emergency vehicles and triggers appropriate responses,
such as yielding or changing lanes"): pure functions, no SUMO.

:func:`emergency_threat` finds the nearest emergency vehicle (SUMO's vClass "emergency",
``VehicleState.emergency``) that approaches the ego from behind along the road: within
``InspectorConfig.emergency_reach_m`` bumper to bumper, or closing in and reaching it within
``emergency_reach_s``. Behind means upstream on the ego's way: on the ring, behind it round the
ring, or on an approach whose entry joins the ring behind it; on an approach, behind it on the
same approach, or on the ring coming up to the ego's entry. A vehicle ahead of the ego is no
threat: the ego cannot hold it up. Its lane is the one its path takes: on the ring, the outer
lane once its outlet is near (``exit_change_reach_deg``), where it will move to leave.

:func:`emergency_plan` says what the inspector then does (:func:`kdqn_sumo.safety.inspector.inspect`
walks it):

* ``lane``: it is behind the ego in the ego's lane. The actions that keep the lane hold it up
  and are unsafe; the lane change that clears its path comes first (taken if it is safe by the
  usual checks). Failing that, on the ring the ego slows down (SLOWER, if safe; the emergency
  vehicle overtakes by the other lane, as SUMO's blue-light device lets it), on an approach it
  yields at its line (IDM following up to the line) while it can still stop there.
* ``other_lane``: it is behind the ego in the other lane. The lane change into that lane is
  unsafe; everything else as usual.
* ``entry``: the ego is on an approach and it comes round the ring to the ego's entry. The ego
  yields at its line while it can still stop there (SUMO's blue-light vehicles disregard the
  right of way, so no gap in front of it is one to take); committed, as usual.

Without an emergency vehicle in the scene (or with ``emergency_response`` off) there is no
threat and nothing changes: the decision is the inspector's as before.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.prediction import current_lane
from kdqn_sumo.world.geometry import RoundaboutGeometry, ccw_delta
from kdqn_sumo.world.records import Action, Road, VehicleState

LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = (int(a) for a in Action)
# [rad] how far round the ring (counter-clockwise) a vehicle may be behind the ego to count as
# behind it rather than ahead: half the ring. (Reach cuts it far shorter anyway.)
_BEHIND_MAX = math.pi


@dataclass(frozen=True, slots=True)
class EmergencyThreat:
    """An emergency vehicle approaching the ego from behind."""

    vehicle: VehicleState
    where: str  # "lane" (behind, in the ego's lane), "other_lane", or "entry" (see module)
    gap_m: float  # [m] along the road to the ego (bumper to bumper), or to its entry
    time_s: float  # [s] gap over the closing speed (inf when not closing in)


@dataclass(frozen=True, slots=True)
class EmergencyPlan:
    """What the inspector does about a threat: ``blocked`` actions are unsafe; ``prefer`` are
    tried first (after the policy's action, if that is not blocked); then ``fallback`` (an
    action taken if safe by the usual checks, or ``"yield"``: IDM following up to the yield
    line); ``""``: the usual walk of the actions not blocked."""

    threat: EmergencyThreat
    blocked: frozenset[int]
    prefer: tuple[int, ...] = ()
    fallback: int | str = ""


def _along_ring(v: VehicleState, ego: VehicleState, radius: float) -> float:
    """[m] counter-clockwise arc from ``v`` to ``ego`` at ``radius`` (inf beyond half a lap)."""
    d = ccw_delta(v.polar_angle, ego.polar_angle)
    return d * radius if 0.0 < d <= _BEHIND_MAX else math.inf


def _gap_behind(
    v: VehicleState, ego: VehicleState, geometry: RoundaboutGeometry, cfg: InspectorConfig
) -> tuple[float, int | None]:
    """(road distance [m] from ``v``'s front to the ego's front, the lane ``v`` reaches the ego
    in) for a vehicle upstream of the ego on its way; (inf, None) otherwise. Positions are
    front bumpers (``position_reference``); a centre reference is close enough for a reach."""
    if ego.road is Road.RING:
        r = geometry.lane_radius(current_lane(ego, geometry))
        if v.road is Road.RING:
            return _along_ring(v, ego, r), _path_lane(v, geometry, cfg)
        if v.road is Road.APPROACH and v.arm is not None:
            join = geometry.merge_angle(v.arm)  # it comes onto the ring there, then round
            d = ccw_delta(join, ego.polar_angle)
            if d > _BEHIND_MAX:
                return math.inf, None
            to_line = max(0.0, v.radius - cfg.port_end_distance)
            return to_line + d * r, min(max(v.lane_index, 0), 1)
        return math.inf, None
    if ego.road is Road.APPROACH and v.road is Road.APPROACH and v.arm == ego.arm:
        d = v.radius - ego.radius  # both drive towards the centre
        return (d, min(max(v.lane_index, 0), 1)) if d > 0.0 else (math.inf, None)
    return math.inf, None


def _path_lane(v: VehicleState, geometry: RoundaboutGeometry, cfg: InspectorConfig) -> int:
    """The ring lane a ring vehicle's path takes: its own, or the outer one when its outlet is
    within ``exit_change_reach_deg`` ahead (SUMO's vehicles leave from the outer lane and move
    to it before their exit, as the prediction's exit-change hypothesis has them): a lane change
    to the outer lane would then be in its way, not out of it."""
    if v.exit_arm is not None:
        d = ccw_delta(v.polar_angle, geometry.diverge_angle(v.exit_arm))
        if d <= math.radians(cfg.exit_change_reach_deg):
            return 0
    return current_lane(v, geometry)


def _within_reach(gap: float, closing: float, cfg: InspectorConfig) -> tuple[bool, float]:
    t = gap / closing if closing > 0.0 else math.inf
    return gap <= cfg.emergency_reach_m or t <= cfg.emergency_reach_s, t


def emergency_threat(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig,
) -> EmergencyThreat | None:
    """The nearest emergency vehicle approaching the ego from behind within reach (module
    docstring), or None (also with ``cfg.emergency_response`` off)."""
    if not cfg.emergency_response:
        return None
    best: EmergencyThreat | None = None
    lane_now = current_lane(ego, geometry)
    for v in neighbours:
        if not v.emergency:
            continue
        front, lane = _gap_behind(v, ego, geometry, cfg)
        if lane is not None and math.isfinite(front):
            gap = front - ego.length
            ok, t = _within_reach(max(gap, 0.0), v.speed - ego.speed, cfg)
            where = "lane" if lane == lane_now else "other_lane"
        elif (
            ego.road is Road.APPROACH
            and ego.arm is not None
            and v.road is Road.RING
            and v.exit_arm != ego.arm  # (one leaving by the ego's arm is out before its entry)
        ):
            # coming round to the ego's entry: its arc to the merge point, at its own pace
            gap = _along_ring(v, _at_merge(geometry, ego.arm), geometry.centre_radius)
            ok, t = _within_reach(gap, v.speed, cfg)
            where = "entry"
        else:
            continue
        if ok and (best is None or gap < best.gap_m):
            best = EmergencyThreat(v, where, gap, t)
    return best


def _at_merge(geometry: RoundaboutGeometry, arm: int) -> VehicleState:
    """A point at arm ``arm``'s merge on the ring's centre line (for the ring distance)."""
    a, r = geometry.merge_angle(arm), geometry.centre_radius
    return VehicleState("merge", r * math.cos(a), r * math.sin(a), 0.0, 0.0)


def emergency_plan(
    threat: EmergencyThreat | None,
    ego: VehicleState,
    geometry: RoundaboutGeometry,
    feasible: Iterable[int],
    *,
    can_yield: bool,
) -> EmergencyPlan | None:
    """The response to ``threat`` (module docstring) among the ``feasible`` actions;
    ``can_yield``: the ego can still stop at its yield line (on an approach). None: no threat,
    the usual walk."""
    if threat is None:
        return None
    feasible = tuple(feasible)
    lane = current_lane(ego, geometry)
    clear = LANE_LEFT if lane == 0 else LANE_RIGHT  # the change out of the ego's lane
    every = frozenset(int(a) for a in Action)
    if threat.where == "lane":  # every other action keeps the lane (an impossible change too)
        prefer = (clear,) if clear in feasible else ()
        if ego.road is Road.APPROACH:
            if can_yield:
                return EmergencyPlan(threat, every - {clear}, prefer, "yield")
            return EmergencyPlan(threat, frozenset(), prefer)  # committed: as usual, LC first
        return EmergencyPlan(threat, every - {clear, SLOWER}, prefer, SLOWER)
    if threat.where == "other_lane":
        return EmergencyPlan(threat, frozenset({clear}))  # (into its lane)
    if can_yield:  # "entry": whatever it does, the ego waits at its line
        return EmergencyPlan(threat, every, (), "yield")
    return None


__all__ = ["EmergencyPlan", "EmergencyThreat", "emergency_plan", "emergency_threat"]
