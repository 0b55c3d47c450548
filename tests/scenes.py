"""Hand-built vehicle states for the decision-logic tests (no SUMO), on the default roundabout."""

from __future__ import annotations

import math

from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.records import Road, VehicleState

G = RoundaboutGeometry()


def on_ring(vid: str, angle_deg: float, lane: int, speed: float, **kw) -> VehicleState:
    """On ring lane ``lane`` at polar angle ``angle_deg``, driving counter-clockwise."""
    r = G.lane_radius(lane)
    a = math.radians(angle_deg)
    return VehicleState(
        vid, r * math.cos(a), r * math.sin(a), speed, a + math.pi / 2, Road.RING, lane, lane, **kw
    )


def on_approach(vid: str, arm: int, lane: int, dist: float, speed: float, **kw) -> VehicleState:
    """On an entrance, ``dist`` metres from the centre; lane 0 is 6 m, lane 1 2 m off the axis."""
    ax = G.arm_angle(arm)
    off = 6.0 if lane == 0 else 2.0
    x = dist * math.cos(ax) - off * math.sin(ax)
    y = dist * math.sin(ax) + off * math.cos(ax)
    return VehicleState(vid, x, y, speed, ax + math.pi, Road.APPROACH, None, lane, arm, **kw)
