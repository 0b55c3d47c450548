"""Generator of the two-lane, four-arm roundabout network (paper Sec. II and VI, Fig. 1).

Plain XML (nodes, edges with arc shapes, explicit connections, a ``<roundabout>`` element) is
written to a temporary folder and compiled by ``netconvert`` from the ``eclipse-sumo`` wheel into
``roundabout.net.xml``. Exposed as ``kdqn-sumo net``.

Layout: per arm, a diverge node ``d<i>`` before the arm's axis and a merge node ``m<i>`` after
it, on the carriageway's centre line (r = 24 m by default). Two-lane ring edges (arcs whose lanes
lie at r = 26 m, lane 0 outer, and 22 m, lane 1 inner): ``ring_a<i>`` across arm i (d<i> to
m<i>) and ``ring_m<i>`` from arm i's merge to arm i+1's diverge. Each arm is two straight one-way
roads parallel to its axis, either side of a 0.5 m splitter: the entrance ``in<i>`` on the right
(ending at m<i>), the outlet ``out<i>`` on the left (starting at d<i>) (right-hand traffic,
counter-clockwise circulation). Entrance lane 0 feeds the outer ring lane and lane 1 the inner;
both ring lanes reach every outlet (outer -> outlet lane 0, inner -> lane 1, a minor link that
yields to the outer lane), as Fig. 2(b) needs. The ``<roundabout>`` element gives circulating
traffic priority over entering traffic.

Why two nodes with radius 0: netconvert's one junction per two-way arm, with its default 4 m
corner radius, covered 23.8 m of each 37.7 m quarter (58 % of the outer lane, 69 % of the
inner), and SUMO allows no lane change inside a junction. Now each junction spans only its own
road's width where the kerbs cross the ring: 38.8 % of the outer lane and 40.9 % of the inner
lie inside junctions, leaving 25.0 m / 20.4 m of plain ring per quarter (``ring_figures``, printed
by ``kdqn-sumo net``). ``ring_a<i>`` is what is left between the two junctions, a 0.15 m stub. A
road 8 m wide whose kerbs are parallel lines cannot cross the 20-28 m ring in much less, so this
is close to the floor for this geometry.

The ring-through lanes inside the junctions follow the lane circles: netconvert's own curves
(0.19 m off for the default ring) are kept where they stray at most ``THROUGH_CURVE_TOLERANCE``
(0.25 m), and replaced by the circle's arcs where they stray more (up to 0.58 m, for wide lanes
on small rings). Over the whole range ``kdqn-sumo net`` accepts (lanes 2.5-6 m wide, an inner
radius of 2 lane widths to 200 m; ``kdqn_sumo.world.geometry``) no ring-through junction lane is
more than 0.25 m off its circle (tests/test_net.py sweeps it).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import tempfile
from dataclasses import dataclass, fields
from pathlib import Path
from xml.sax.saxutils import quoteattr

from kdqn_sumo.errors import UserError
from kdqn_sumo.world.geometry import (
    MAX_INNER_RADIUS,
    MAX_LANE_WIDTH,
    MIN_ISLAND_LANES,
    MIN_LANE_WIDTH,
    RoundaboutGeometry,
    ccw_delta,
)

PACKAGE_DIR = Path(__file__).resolve().parent
DEFAULT_NET = PACKAGE_DIR / "roundabout.net.xml"
# The two worlds (``--world``): "paper", the paper's ring with no curve-speed cap (its HDVs
# circulate at 20 m/s, about 17 m/s^2 of lateral acceleration on a 24 m radius), and "physical",
# where no lane is faster than a lateral acceleration of PHYSICAL_LATERAL_ACCEL allows.
WORLDS = ("paper", "physical")
NETS = {"paper": DEFAULT_NET, "physical": PACKAGE_DIR / "roundabout_physical.net.xml"}
PHYSICAL_LATERAL_ACCEL = 5.5  # [m/s^2] netconvert's own default curve-speed cap
ARC_STEP_DEG = 3.0  # [deg] spacing of the shape points on ring arcs
# [m] turning radius of the diverge/merge junctions: 0 cuts the ring right where the arm road's
# kerbs cross it (netconvert's default of 4 m adds about 4 m of junction on either side).
JUNCTION_RADIUS = 0.0
# [m] how far netconvert's own curve for a ring-through lane inside a junction may stray from the
# lane's circle before the generator replaces it by the circle's arc (:func:`generate`). Its
# curve is fitted to the lane ends' directions, and on small rings the 0.15 m ring_a stub's
# direction is several degrees off the tangent: 0.19 m off for the default ring, up to 0.58 m
# for wide lanes on small rings (more than 0.5 m with 5.5-6 m lanes and a 15-18 m inner
# radius). The committed nets stay netconvert's own, byte for byte.
THROUGH_CURVE_TOLERANCE = 0.25

# (from edge, to edge, lane) of a ring-through connection -> the shape of its junction lane
ThroughShapes = dict[tuple[str, str, int], list[tuple[float, float]]]


@dataclass(frozen=True, slots=True)
class NetFiles:
    nodes: str
    edges: str
    connections: str


def _fmt(v: float) -> str:
    s = f"{v:.3f}"
    return "0.000" if s == "-0.000" else s


def _xy(r: float, a: float) -> tuple[float, float]:
    return (r * math.cos(a), r * math.sin(a))


def ring_lane_speeds(geo: RoundaboutGeometry, lateral_accel: float) -> tuple[float, float]:
    """The SUMO speed limit [m/s] of ring lane 0 (outer) and 1 (inner) that keeps a vehicle's
    lateral acceleration v^2 / r at ``lateral_accel`` over the ground: sqrt(a r), converted to
    SUMO's driving-length units (an edge's lanes share one length, about the centre line's, so a
    lane's SUMO speed is its ground speed times centre radius / lane radius)."""
    rc = geo.centre_radius
    return tuple(
        math.sqrt(lateral_accel * geo.lane_radius(lane)) * rc / geo.lane_radius(lane)
        for lane in (0, 1)
    )  # type: ignore[return-value]


def _shape_attr(shape: list[tuple[float, float]]) -> str:
    return " shape=" + quoteattr(" ".join(f"{_fmt(x)},{_fmt(y)}" for x, y in shape))


def plain_xml(
    geo: RoundaboutGeometry,
    lateral_accel: float | None = None,
    through_shapes: ThroughShapes | None = None,
) -> NetFiles:
    """The plain-XML inputs of netconvert for ``geo``; with ``lateral_accel`` [m/s^2] the ring
    lanes' speeds are capped by it (:func:`ring_lane_speeds`); ``through_shapes`` gives
    ring-through connections their junction lane's shape (:func:`through_arcs`)."""
    through_shapes = through_shapes or {}
    rc = geo.centre_radius
    n = geo.n_arms
    node_lines: list[str] = []
    edge_lines: list[str] = []
    con_lines: list[str] = []
    # Centre line of the entrance (+) / outlet (-) road, off the arm's axis [m].
    road_offset = 0.5 * geo.splitter_width + geo.lane_width
    # Polar half-angle of the diverge/merge nodes: where the roads' centre lines meet the
    # carriageway's centre circle, so that a road's lanes end across the ring's two lanes.
    node_half_angle = math.asin(road_offset / rc)

    def node(nid: str, x: float, y: float, ntype: str = "priority") -> None:
        radius = f' radius="{_fmt(JUNCTION_RADIUS)}"' if ntype == "priority" else ""
        node_lines.append(
            f'    <node id="{nid}" x="{_fmt(x)}" y="{_fmt(y)}" type="{ntype}"{radius}/>'
        )

    def edge(eid: str, frm: str, to: str, shape: list[tuple[float, float]] | None = None) -> None:
        shape_attr = _shape_attr(shape) if shape else ""
        head = (
            f'    <edge id="{eid}" from="{frm}" to="{to}" priority="{2 if eid.startswith("ring") else 1}" '
            f'numLanes="2" width="{_fmt(geo.lane_width)}" speed="{_fmt(geo.speed_limit)}" '
            f'spreadType="center"{shape_attr}'
        )
        if lateral_accel is None or not eid.startswith("ring"):
            edge_lines.append(head + "/>")
            return
        speeds = ring_lane_speeds(geo, lateral_accel)
        lanes = "".join(
            f'\n        <lane index="{k}" speed="{_fmt(v)}"/>' for k, v in enumerate(speeds)
        )
        edge_lines.append(head + ">" + lanes + "\n    </edge>")

    def arc(a0: float, a1: float) -> list[tuple[float, float]]:
        span = ccw_delta(a0, a1)
        k = max(2, int(math.ceil(math.degrees(span) / ARC_STEP_DEG)))
        return [_xy(rc, a0 + span * j / k) for j in range(k + 1)]

    def diverge(i: int) -> float:
        return geo.arm_angle(i) - node_half_angle

    def merge(i: int) -> float:
        return geo.arm_angle(i) + node_half_angle

    far = rc + geo.arm_length  # [m] along the axis: the arm's far end
    for i in range(n):
        phi = geo.arm_angle(i)
        ux, uy = math.cos(phi), math.sin(phi)
        vx, vy = -uy, ux  # counter-clockwise normal: the entrance's side (right-hand traffic)
        node(f"d{i}", *_xy(rc, diverge(i)))
        node(f"m{i}", *_xy(rc, merge(i)))
        node(f"in_end{i}", far * ux + road_offset * vx, far * uy + road_offset * vy, "dead_end")
        node(f"out_end{i}", far * ux - road_offset * vx, far * uy - road_offset * vy, "dead_end")

    for i in range(n):
        j = (i + 1) % n
        edge(f"ring_a{i}", f"d{i}", f"m{i}", arc(diverge(i), merge(i)))
        edge(f"ring_m{i}", f"m{i}", f"d{j}", arc(merge(i), diverge(j)))
        # Straight one-way roads parallel to the axis: the entrance on its right (seen from the
        # ring: counter-clockwise), the outlet on its left.
        edge(f"in{i}", f"in_end{i}", f"m{i}")
        edge(f"out{i}", f"d{i}", f"out_end{i}")

    def connection(frm: str, to: str, lane: int) -> str:
        shape = through_shapes.get((frm, to, lane))
        shape_attr = _shape_attr(shape) if shape else ""
        return (
            f'    <connection from="{frm}" to="{to}" fromLane="{lane}" toLane="{lane}"'
            f"{shape_attr}/>"
        )

    for i in range(n):
        prev = f"ring_m{(i - 1) % n}"
        for lane in (0, 1):
            con_lines += [
                connection(prev, f"ring_a{i}", lane),
                connection(prev, f"out{i}", lane),
                connection(f"ring_a{i}", f"ring_m{i}", lane),
                connection(f"in{i}", f"ring_m{i}", lane),
            ]

    ring_nodes = " ".join(f"d{i} m{i}" for i in range(n))
    ring_edges = " ".join(f"ring_a{i} ring_m{i}" for i in range(n))
    edge_lines.append(f'    <roundabout nodes="{ring_nodes}" edges="{ring_edges}"/>')

    def wrap(tag: str, lines: list[str]) -> str:
        return (
            f'<?xml version="1.0" encoding="UTF-8"?>\n<{tag}>\n'
            + "\n".join(lines)
            + f"\n</{tag}>\n"
        )

    return NetFiles(
        wrap("nodes", node_lines), wrap("edges", edge_lines), wrap("connections", con_lines)
    )


def netconvert_binary() -> str:
    import sumolib

    return sumolib.checkBinary("netconvert")


def _netconvert(files: NetFiles, folder: Path, lateral: float | None) -> Path:
    """Compile ``files`` in ``folder`` into ``folder/rb.net.xml``; a failure is a UserError."""
    (folder / "rb.nod.xml").write_text(files.nodes)
    (folder / "rb.edg.xml").write_text(files.edges)
    (folder / "rb.con.xml").write_text(files.connections)
    net = folder / "rb.net.xml"
    cmd = [
        netconvert_binary(),
        "--node-files",
        str(folder / "rb.nod.xml"),
        "--edge-files",
        str(folder / "rb.edg.xml"),
        "--connection-files",
        str(folder / "rb.con.xml"),
        "--output-file",
        str(net),
        "--offset.disable-normalization",
        "true",
        "--no-turnarounds",
        "true",
        # The paper's world keeps its 20 m/s speed scale reachable on the ring: no curvature
        # speed cap (netconvert's default of 5.5 m/s^2 allows ~11.5 m/s at r = 24 m); the
        # physical world keeps netconvert's cap on the junction lanes.
        "--junctions.limit-turn-speed",
        "-1" if lateral is None else f"{lateral:g}",
        "--no-internal-links",
        "false",
        "--output.street-names",
        "false",
        "--geometry.avoid-overlap",
        "false",
        "--junctions.corner-detail",
        "0",
        "--junctions.internal-link-detail",
        "5",
        "--no-warnings",
        "true",
        "--write-license",
        "false",
        "--output.original-names",
        "false",
        "--precision",
        "3",
        "--xml-validation",
        "never",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        msg = (proc.stderr or proc.stdout).strip().splitlines()
        raise UserError(f"netconvert failed: {msg[-1] if msg else proc.returncode}")
    return net


def generate(geo: RoundaboutGeometry, out: Path, world: str = "paper") -> Path:
    """Write ``out`` (a ``.net.xml``) for ``geo`` with netconvert, atomically; ``world`` is
    "paper" (no curve-speed cap) or "physical" (every lane capped at
    :data:`PHYSICAL_LATERAL_ACCEL`: the ring lanes by :func:`ring_lane_speeds`, the junction
    lanes by netconvert's own curvature cap).

    Where netconvert's curve for a ring-through lane inside a junction strays more than
    :data:`THROUGH_CURVE_TOLERANCE` from the lane's circle, a second pass gives those
    connections the circle's arc between the same lane ends (:func:`through_arcs`)."""
    import sumolib

    if world not in WORLDS:
        raise UserError(f"unknown world {world!r} (expected one of: {', '.join(WORLDS)})")
    out = Path(out)
    lateral = PHYSICAL_LATERAL_ACCEL if world == "physical" else None
    with tempfile.TemporaryDirectory(prefix="kdqn_net_") as tmp:
        tmp_net = _netconvert(plain_xml(geo, lateral), Path(tmp), lateral)
        net = sumolib.net.readNet(str(tmp_net), withInternal=True)
        if through_deviation(net, geo) > THROUGH_CURVE_TOLERANCE:
            arcs = through_arcs(net, geo)
            tmp_net = _netconvert(plain_xml(geo, lateral, arcs), Path(tmp), lateral)
        text = _strip_header_comment(tmp_net.read_text())
        from kdqn_sumo.io import atomic_write_text, check_writable_file

        check_writable_file(out)
        atomic_write_text(out, text)
    return out


def _ring_through(net) -> list[tuple[object, object, list[object]]]:
    """Every ring-through connection of a sumolib net read ``withInternal``: (ring lane, next
    ring lane of the same index, the junction lanes between them in driving order; an internal
    lane may be split at an internal junction)."""
    found = []
    for e in net.getEdges(withInternal=False):
        if not e.getID().startswith("ring_"):
            continue
        for lane in e.getLanes():
            for con in lane.getOutgoing():
                to = con.getToLane()
                if not (
                    to.getEdge().getID().startswith("ring_") and to.getIndex() == lane.getIndex()
                ):
                    continue
                chain = [net.getLane(con.getViaLaneID())]
                while True:
                    nxt = [c.getToLane() for c in chain[-1].getOutgoing()]
                    if not nxt or not nxt[0].getID().startswith(":"):
                        break
                    chain.append(nxt[0])
                found.append((lane, to, chain))
    return found


def through_deviation(net, geo: RoundaboutGeometry) -> float:
    """The largest distance [m] of a shape point of a ring-through junction lane from its ring
    lane's circle, in a sumolib net read ``withInternal``."""
    worst = 0.0
    for lane, _, chain in _ring_through(net):
        r = geo.lane_radius(lane.getIndex())
        for via in chain:
            worst = max(worst, *(abs(math.hypot(x, y) - r) for x, y in via.getShape()))
    return worst


def through_arcs(net, geo: RoundaboutGeometry) -> ThroughShapes:
    """For every ring-through connection of ``net``, the shape of its junction lane on its ring
    lane's circle: from where the incoming lane ends to where the outgoing one starts (both kept
    as netconvert cut them, so the lanes still join), points every :data:`ARC_STEP_DEG` between."""
    shapes: ThroughShapes = {}
    for lane, to, _ in _ring_through(net):
        r = geo.lane_radius(lane.getIndex())
        start, end = lane.getShape()[-1], to.getShape()[0]
        a0, a1 = math.atan2(start[1], start[0]), math.atan2(end[1], end[0])
        span = ccw_delta(a0, a1)
        k = max(2, int(math.ceil(math.degrees(span) / ARC_STEP_DEG)))
        inner = [_xy(r, a0 + span * j / k) for j in range(1, k)]
        shapes[(lane.getEdge().getID(), to.getEdge().getID(), lane.getIndex())] = [
            start,
            *inner,
            end,
        ]
    return shapes


def _strip_header_comment(text: str) -> str:
    """Drop netconvert's leading comment (it holds a date and temporary paths), so regenerating
    gives byte-identical output."""
    start = text.find("<!--")
    end = text.find("-->", start)
    if start != -1 and end != -1 and start < text.find("<net"):
        text = text[:start] + text[end + 3 :].lstrip("\n")
    return text


@dataclass(frozen=True, slots=True)
class RingFigures:
    """The ring as netconvert built it, measured from the lane shapes (lengths over the ground,
    indexed by ring lane, 0 outer and 1 inner)."""

    junction_fraction: tuple[float, float]  # [-] share of a lap inside junctions
    lap_length: tuple[float, float]  # [m] one lap of the lane
    plain_per_quarter: tuple[float, float]  # [m] plain edge per quarter (lane changes allowed)
    radius_range: tuple[tuple[float, float], tuple[float, float]]  # [m] of the plain ring lanes
    entrance_length: float  # [m] of an entrance's lanes
    through_deviation: float  # [m] ring-through junction lanes' largest distance from the circles

    def summary(self) -> str:
        (o_lo, o_hi), (i_lo, i_hi) = self.radius_range
        return (
            f"ring inside junctions {100 * self.junction_fraction[0]:.1f} % (outer lane) / "
            f"{100 * self.junction_fraction[1]:.1f} % (inner); plain ring per quarter "
            f"{self.plain_per_quarter[0]:.1f} / {self.plain_per_quarter[1]:.1f} m of "
            f"{self.lap_length[0] / 4:.1f} / {self.lap_length[1] / 4:.1f} m; lane radii "
            f"{o_lo:.3f}-{o_hi:.3f} / {i_lo:.3f}-{i_hi:.3f} m; junction lanes within "
            f"{self.through_deviation:.3f} m of the circles; entrances {self.entrance_length:.1f} m"
        )


def _ground_length(shape: list[tuple[float, float]]) -> float:
    return sum(math.dist(a, b) for a, b in zip(shape, shape[1:], strict=False))


def ring_figures(net_file: Path, geo: RoundaboutGeometry) -> RingFigures:
    """Measure a generated network's ring: how much of each lane lies inside junctions (where
    SUMO allows no lane change), following every lane's ring-through connections."""
    import sumolib

    net = sumolib.net.readNet(str(net_file), withInternal=True)
    ring = [e for e in net.getEdges(withInternal=False) if e.getID().startswith("ring_")]
    through = _ring_through(net)
    fraction, lap, plain, radii = [], [], [], []
    for lane_index in (0, 1):
        plain_len = inside = 0.0
        rad: list[float] = []
        for e in ring:
            lane = e.getLanes()[lane_index]
            plain_len += _ground_length(lane.getShape())
            rad += [math.hypot(x, y) for x, y in lane.getShape()]
        for lane, _, chain in through:
            if lane.getIndex() == lane_index:
                inside += sum(_ground_length(via.getShape()) for via in chain)
        fraction.append(inside / (inside + plain_len))
        lap.append(inside + plain_len)
        plain.append(plain_len / geo.n_arms)
        radii.append((min(rad), max(rad)))
    entrance = net.getEdge("in0").getLanes()[0]
    return RingFigures(
        (fraction[0], fraction[1]),
        (lap[0], lap[1]),
        (plain[0], plain[1]),
        (radii[0], radii[1]),
        _ground_length(entrance.getShape()),
        through_deviation(net, geo),
    )


# --- command line ------------------------------------------------------------------------------

_ARG_FIELDS = (
    "inner_radius",
    "outer_radius",
    "lane_width",
    "arm_length",
    "speed_limit",
    "port_half_angle_deg",
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = RoundaboutGeometry()
    units = {"port_half_angle_deg": "deg", "speed_limit": "m/s"}
    ranges = {
        "inner_radius": f"{MIN_ISLAND_LANES:g} lane widths to {MAX_INNER_RADIUS:g} m; ",
        "outer_radius": "inner radius + 2 lane widths; ",
        "lane_width": f"{MIN_LANE_WIDTH:g}-{MAX_LANE_WIDTH:g} m; ",
        "arm_length": "at least 10 m; ",
    }
    for f in fields(RoundaboutGeometry):
        if f.name in _ARG_FIELDS:
            p.add_argument(
                "--" + f.name.replace("_", "-"),
                type=float,
                default=getattr(d, f.name),
                help=f"[{units.get(f.name, 'm')}] ({ranges.get(f.name, '')}"
                f"default {getattr(d, f.name)})",
            )
    p.add_argument(
        "--world",
        choices=WORLDS,
        default="paper",
        help="paper: no curve-speed cap (default); physical: every lane capped at "
        f"{PHYSICAL_LATERAL_ACCEL} m/s^2 of lateral acceleration",
    )
    p.add_argument(
        "--out", type=Path, default=None,
        help=f"output .net.xml (default {DEFAULT_NET.name}, or {NETS['physical'].name} for the "
        "physical world, in sumo_net/)",
    )  # fmt: skip


def geometry_from_args(args: argparse.Namespace) -> RoundaboutGeometry:
    try:
        return RoundaboutGeometry(**{k: getattr(args, k) for k in _ARG_FIELDS})
    except ValueError as exc:
        raise UserError(str(exc)) from None


def main(args: argparse.Namespace) -> int:
    geo = geometry_from_args(args)
    out = generate(geo, args.out or NETS[args.world], args.world)
    print(f"wrote {out}")
    print(ring_figures(out, geo).summary())
    return 0
