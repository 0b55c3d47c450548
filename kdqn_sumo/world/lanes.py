"""The lanes of the generated network, read from its ``.net.xml``: pure parsing, no libsumo.

:func:`lane_table` classifies every lane (approach, ring, outlet; internal junction lanes by the
part they lead into) with its speed limit and the ratio of its ground length to SUMO's driving
length (:class:`LaneInfo`); the SUMO adapter and the renderer read it. In the physical world,
:func:`lane_limited_speed` holds the ego to the limits of its lane and the next ones.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path

from kdqn_sumo.world.records import Road


@dataclass(frozen=True, slots=True)
class LaneInfo:
    """What the decision logic needs to know about a SUMO lane."""

    road: Road
    arm: int | None  # arm of an approach/outlet (or of the junction's arm)
    ring_lane: int | None  # 0 outer / 1 inner on the ring, else None
    lane_index: int
    internal: bool  # a lane inside a junction (no lane changes there)
    ground_factor: float = 1.0  # [-] geometric length / SUMO driving length of the lane
    max_speed: float = math.inf  # [m/s] the lane's speed limit, in SUMO's speed (driving length)

    @property
    def max_ground_speed(self) -> float:
        """[m/s] the lane's speed limit over the ground."""
        return self.max_speed * self.ground_factor


def _shape_length(shape: str) -> float:
    pts = [tuple(map(float, p.split(","))) for p in shape.split()]
    return sum(math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False))


def lane_table(net_file: Path) -> dict[str, LaneInfo]:
    """Classify every lane of the generated network, internal junction lanes included.

    An internal lane belongs to the part of the roundabout its connection leads to: into a ring
    edge -> ring, into an outlet -> outlet.

    ``ground_factor``: SUMO gives all lanes of an edge the same driving length (their average),
    so on the ring a vehicle's SUMO speed is not its speed over the ground: on the outer lane
    (r = 26 m) it covers more ground than its SUMO distance, on the inner lane (22 m) less (on
    ``ring_m<i>`` 10 % more and less, on a whole lap 7 %). The factor
    (the lane's shape length over its driving length) converts one into the other.
    """
    root = ET.parse(net_file).getroot()
    table: dict[str, LaneInfo] = {}

    def classify(edge_id: str, index: int, internal: bool) -> LaneInfo | None:
        if edge_id.startswith("ring_"):
            return LaneInfo(Road.RING, int(edge_id[6:]), index, index, internal)
        if edge_id.startswith("in"):
            return LaneInfo(Road.APPROACH, int(edge_id[2:]), None, index, internal)
        if edge_id.startswith("out"):
            return LaneInfo(Road.OUTLET, int(edge_id[3:]), None, index, internal)
        return None

    factors: dict[str, float] = {}
    speeds: dict[str, float] = {}
    for edge in root.iter("edge"):
        for lane in edge.iter("lane"):
            speeds[lane.get("id")] = float(lane.get("speed", "inf"))
            length = float(lane.get("length"))
            factors[lane.get("id")] = (
                _shape_length(lane.get("shape")) / length if length > 0.5 else 1.0
            )
        if edge.get("function") == "internal":
            continue
        for lane in edge.iter("lane"):
            info = classify(edge.get("id"), int(lane.get("index")), False)
            if info is not None:
                lid = lane.get("id")
                table[lid] = replace(info, ground_factor=factors[lid], max_speed=speeds[lid])
    # Internal lanes: follow 'via' chains to the first normal lane they lead into.
    via_to: dict[str, str] = {}
    for con in root.iter("connection"):
        frm, to, via = con.get("from"), con.get("to"), con.get("via")
        to_lane = f"{to}_{con.get('toLane')}"
        if via:
            via_to[via] = to_lane
        if frm.startswith(":"):
            via_to.setdefault(f"{frm}_{con.get('fromLane')}", to_lane)
    for lane_id in via_to:
        target = lane_id
        for _ in range(8):
            if target in table and not target.startswith(":"):
                break
            target = via_to.get(target, target)
        base = table.get(target)
        if base is not None:
            table[lane_id] = replace(
                base,
                internal=True,
                ground_factor=factors.get(lane_id, 1.0),
                max_speed=speeds.get(lane_id, math.inf),
            )
    return table


def lane_limited_speed(
    v: float,
    lane: LaneInfo | None,
    ahead: Iterable[tuple[float, float]],
    decel_max: float,
    dt: float,
) -> float:
    """The physical world's speed limits for the ego at ``v`` [m/s over the ground]: its
    ``lane``'s limit (over the ground), and those of the next lanes ``ahead`` ((distance [m],
    ground speed limit [m/s]), nearest first) anticipated, reached braking at half of
    ``decel_max`` [m/s^2] (v^2 <= v_next^2 + 2 b d, as SUMO's HDVs anticipate them); above that
    the ego brakes at up to ``decel_max`` over the step ``dt`` [s]."""
    cap = lane.max_ground_speed if lane is not None else math.inf
    b = 0.5 * decel_max  # [m/s^2]
    for dist, limit in ahead:
        cap = min(cap, math.sqrt(limit * limit + 2.0 * b * dist))
    return v if v <= cap else max(cap, v - decel_max * dt)
