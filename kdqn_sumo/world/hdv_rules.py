"""Driving rules of the HDVs (paper Sec. IV-A): pure functions, no SUMO.

* Entry rule (eq. 25): an entering HDV yields to circulating traffic. SUMO enforces it through
  the network's ``<roundabout>`` priorities; nothing to compute here.
* IDM car following (eqs. 26-27): SUMO's IDM with :class:`~kdqn_sumo.world.idm.IdmConfig`.
* Inner-lane following rule: an HDV on the inner lane matches the speed of the nearest vehicle
  ahead *even if that vehicle is on the outer lane*. SUMO's IDM only sees leaders on its own
  lane, so :func:`inner_lane_speed_caps` computes the speed each inner-lane HDV must not exceed,
  and :class:`InnerLaneRule` has the environment apply it (within SUMO's safety checks).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from kdqn_sumo.world.geometry import RoundaboutGeometry, ccw_delta
from kdqn_sumo.world.records import Road, VehicleState


def inner_lane_speed_caps(
    vehicles: Sequence[VehicleState],
    geo: RoundaboutGeometry,
    lookahead: float,
    is_hdv: Callable[[VehicleState], bool] = lambda v: v.id != "ego" and not v.emergency,
) -> dict[str, float]:
    """Speed caps [m/s] for inner-lane HDVs whose nearest vehicle ahead is on the outer lane.

    Args:
        vehicles: every vehicle of interest (HDVs and the ego).
        lookahead: [m] arc length, measured on the inner lane, within which a vehicle ahead counts.

    Returns:
        ``{hdv id: speed of the nearest vehicle ahead}`` for each inner-lane HDV whose nearest
        vehicle ahead (on either ring lane, within ``lookahead``) is on the outer lane. An HDV
        whose nearest leader shares its lane is left to IDM and gets no cap; so is an emergency
        vehicle (the paper's rule is the HDVs', and SUMO's blue-light device drives it).
    """
    ring = [v for v in vehicles if v.road is Road.RING and v.ring_lane is not None]
    r_inner = geo.lane_radius(1)
    caps: dict[str, float] = {}
    for v in ring:
        if v.ring_lane != 1 or not is_hdv(v):
            continue
        a0 = v.polar_angle
        best, best_arc = None, lookahead
        for w in ring:
            if w is v:
                continue
            arc = ccw_delta(a0, w.polar_angle) * r_inner
            if 0.0 < arc <= best_arc:
                best, best_arc = w, arc
        if best is not None and best.ring_lane == 0:
            caps[v.id] = best.speed
    return caps


class InnerLaneRule:
    """The inner-lane following rule applied once per decision: the caps of
    :func:`inner_lane_speed_caps` that bind are set, and those no longer needed lifted (-1:
    SUMO's own speed again), through the setter the caller passes (the adapter's)."""

    def __init__(self, geo: RoundaboutGeometry, lookahead: float) -> None:
        self.geo = geo
        self.lookahead = lookahead  # [m]
        self._hdv_caps: dict[str, float] = {}  # [m/s] the caps set, by vehicle id

    def reset(self) -> None:
        """A new episode: no cap set."""
        self._hdv_caps = {}

    def apply(
        self, vehicles: Sequence[VehicleState], set_speed: Callable[[str, float], None]
    ) -> None:
        """Set and lift the caps for ``vehicles`` (every vehicle of interest, the ego too)."""
        caps = inner_lane_speed_caps(vehicles, self.geo, self.lookahead)
        speeds = {v.id: v.speed for v in vehicles}
        present = set(speeds)
        new: dict[str, float] = {}
        for vid, cap in caps.items():
            if cap < speeds[vid]:
                new[vid] = cap
                set_speed(vid, cap)
        for vid in (self._hdv_caps.keys() - new.keys()) & present:
            set_speed(vid, -1.0)
        self._hdv_caps = new
