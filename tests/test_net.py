"""The generated roundabout network, checked from its own lane shapes (paper Sec. VI)."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import pytest
import sumolib

from kdqn_sumo.world.geometry import (
    MAX_INNER_RADIUS,
    MAX_LANE_WIDTH,
    MIN_ISLAND_LANES,
    MIN_LANE_WIDTH,
    RoundaboutGeometry,
)
from sumo_net.generate import (
    DEFAULT_NET,
    NETS,
    THROUGH_CURVE_TOLERANCE,
    generate,
    ring_figures,
    through_deviation,
)

# [m] how far a ring-through lane inside a junction may lie from its ring lane's circle, at any
# geometry `net` accepts (issue 13)
THROUGH_TOLERANCE = 0.5


def _read(path: Path):
    return sumolib.net.readNet(str(path), withInternal=True)


def _radii(lane) -> list[float]:
    return [math.hypot(x, y) for x, y in lane.getShape()]


def check_geometry(net, geo: RoundaboutGeometry) -> None:
    r_outer, r_inner = geo.lane_radius(0), geo.lane_radius(1)
    ring = [e for e in net.getEdges(withInternal=False) if e.getID().startswith("ring_")]
    # Two ring edges per arm: ring_a<i> across the arm, ring_m<i> from its merge to the next
    # arm's diverge.
    assert sorted(e.getID() for e in ring) == sorted(
        f"ring_{k}{i}" for i in range(geo.n_arms) for k in "am"
    )
    for e in ring:
        lanes = e.getLanes()
        assert len(lanes) == 2
        for lane, r in ((lanes[0], r_outer), (lanes[1], r_inner)):
            assert lane.getWidth() == pytest.approx(geo.lane_width)
            for rad in _radii(lane):
                assert abs(rad - r) <= 0.3, (lane.getID(), rad, r)
    # The ring-through lanes inside the junctions stay close to the circles too (netconvert's
    # smooth curves: 0.19 m off at most for the default, 0.24 m for the 16/24 m ring; the
    # generator's arcs where netconvert strays further).
    through = 0
    for e in ring:
        for lane in e.getLanes():
            for con in lane.getOutgoing():
                to = con.getToLane()
                if to.getEdge().getID().startswith("ring_"):
                    assert to.getIndex() == lane.getIndex()
                    via = net.getLane(con.getViaLaneID())
                    r = r_outer if to.getIndex() == 0 else r_inner
                    for rad in _radii(via):
                        assert abs(rad - r) <= THROUGH_TOLERANCE, (via.getID(), rad, r)
                    through += 1
    assert through == 4 * geo.n_arms  # both lanes through each diverge and merge junction
    assert through_deviation(net, geo) <= THROUGH_TOLERANCE


def check_connectivity(net, geo: RoundaboutGeometry) -> None:
    n = geo.n_arms
    entrances = [e for e in net.getEdges(withInternal=False) if e.getID().startswith("in")]
    outlets = [e for e in net.getEdges(withInternal=False) if e.getID().startswith("out")]
    assert len(entrances) == n and len(outlets) == n
    for i in range(n):
        ent = net.getEdge(f"in{i}")
        assert ent.getLaneNumber() == 2 and net.getEdge(f"out{i}").getLaneNumber() == 2
        # Both ring lanes are reachable from every entrance: lane 0 -> outer, lane 1 -> inner.
        reached = {
            c.getToLane().getIndex()
            for lane in ent.getLanes()
            for c in lane.getOutgoing()
            if c.getToLane().getEdge().getID().startswith("ring_")
        }
        assert reached == {0, 1}
        # Both ring lanes can reach every outlet.
        feeder = net.getEdge(f"ring_m{(i - 1) % n}")
        exits = {
            lane.getIndex()
            for lane in feeder.getLanes()
            for c in lane.getOutgoing()
            if c.getToLane().getEdge().getID() == f"out{i}"
        }
        assert exits == {0, 1}
        # Entering traffic yields (minor link 'm'); circulating traffic has priority ('M').
        assert {c.getState() for lane in ent.getLanes() for c in lane.getOutgoing()} == {"m"}
        through = [
            c
            for lane in feeder.getLanes()
            for c in lane.getOutgoing()
            if c.getToLane().getEdge().getID().startswith("ring_")
        ]
        assert {c.getState() for c in through} == {"M"}
        # ...through the merge junction too; the inner lane's exit yields to the outer lane.
        across = net.getEdge(f"ring_a{i}")
        assert {c.getState() for lane in across.getLanes() for c in lane.getOutgoing()} == {"M"}
        exit_state = {
            lane.getIndex(): c.getState()
            for lane in feeder.getLanes()
            for c in lane.getOutgoing()
            if c.getToLane().getEdge().getID() == f"out{i}"
        }
        assert exit_state == {0: "M", 1: "m"}
    # A real SUMO roundabout, so entering traffic yields to circulating traffic.
    assert len(net.getRoundabouts()) == 1
    assert len(net.getRoundabouts()[0].getEdges()) == 2 * n
    # Counter-clockwise circulation: along each ring edge the polar angle increases.
    for e in net.getEdges(withInternal=False):
        if e.getID().startswith("ring_m"):
            (x0, y0), (x1, y1) = e.getShape()[0], e.getShape()[-1]
            assert x0 * y1 - y0 * x1 > 0


def test_committed_network_has_the_papers_geometry():
    net = _read(DEFAULT_NET)
    geo = RoundaboutGeometry()
    assert (geo.lane_radius(0), geo.lane_radius(1)) == (26.0, 22.0)
    check_geometry(net, geo)
    check_connectivity(net, geo)


def test_regenerating_gives_the_committed_file(tmp_path):
    out = generate(RoundaboutGeometry(), tmp_path / "rb.net.xml")
    assert out.read_text() == DEFAULT_NET.read_text()


@pytest.mark.parametrize(
    "params",
    [
        {"inner_radius": 16.0, "outer_radius": 24.0},
        {"inner_radius": 25.0, "outer_radius": 32.0, "lane_width": 3.5, "arm_length": 60.0},
    ],
)
def test_other_parameter_sets(tmp_path, params):
    geo = RoundaboutGeometry(**params)
    net = _read(generate(geo, tmp_path / "other.net.xml"))
    check_geometry(net, geo)
    check_connectivity(net, geo)


def test_net_command_writes_the_network(cli, tmp_path):
    out = tmp_path / "n.net.xml"
    code, stdout, _ = cli("net", "--inner-radius", "18", "--outer-radius", "26", "--out", out)
    assert code == 0 and out.is_file() and "wrote" in stdout
    check_geometry(_read(out), RoundaboutGeometry(inner_radius=18, outer_radius=26))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--inner-radius", "28", "--outer-radius", "20"), "must exceed"),
        (("--lane-width", "3"), "exactly two"),
        (("--lane-width", "-4"), "positive"),
        # the range the generator builds faithfully (kdqn_sumo.world.geometry)
        (("--inner-radius", "24", "--outer-radius", "28", "--lane-width", "2"), "2.5-6 m"),
        (("--inner-radius", "20", "--outer-radius", "34", "--lane-width", "7"), "2.5-6 m"),
        (("--inner-radius", "7", "--outer-radius", "15"), "8-200 m"),
        (("--inner-radius", "201", "--outer-radius", "209"), "8-200 m"),
    ],
)
def test_bad_radii_are_refused_with_one_line(cli, tmp_path, args, message):
    out = tmp_path / "bad.net.xml"
    code, _, err = cli("net", *args, "--out", out)
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


# [-] the default ring's share inside junctions, per lane (measured 38.8 % outer, 40.9 % inner;
# the old one-junction-per-arm layout had 58 % / 69 %). SUMO allows no lane change there.
MAX_JUNCTION_FRACTION = 0.42


def test_most_of_the_ring_is_plain_edge_where_lanes_can_change():
    geo = RoundaboutGeometry()
    fig = ring_figures(DEFAULT_NET, geo)
    for lane in (0, 1):
        assert fig.junction_fraction[lane] < MAX_JUNCTION_FRACTION, fig.summary()
        # The lap is the lane's circle: plain edges and junction lanes together.
        assert fig.lap_length[lane] == pytest.approx(2 * math.pi * geo.lane_radius(lane), rel=0.01)
    # Each quarter keeps a long plain stretch: 25.0 m outer / 20.4 m inner (13.9 m before).
    assert fig.plain_per_quarter[0] > 24.0 and fig.plain_per_quarter[1] > 20.0


# --- the whole range `net` accepts -------------------------------------------------------------
# Lane width MIN_LANE_WIDTH..MAX_LANE_WIDTH (2.5-6 m), inner radius from MIN_ISLAND_LANES lane
# widths (5-12 m) up to MAX_INNER_RADIUS (200 m); the outer radius follows (two lanes). Arm
# length (>= 10 m) and the world do not shape the ring but are varied too. netconvert's own
# curves stray up to 0.58 m (6 m lanes, 15 m inner radius); with the generator's arcs no
# junction lane of the grid is more than 0.25 m off.


def _geometry(inner_radius: float, lane_width: float, **kw) -> RoundaboutGeometry:
    return RoundaboutGeometry(
        inner_radius=inner_radius,
        outer_radius=inner_radius + 2 * lane_width,
        lane_width=lane_width,
        **kw,
    )


def _smallest(lane_width: float) -> float:
    return MIN_ISLAND_LANES * lane_width


RANGE_CORNERS = [
    (_smallest(MIN_LANE_WIDTH), MIN_LANE_WIDTH),
    (_smallest(MAX_LANE_WIDTH), MAX_LANE_WIDTH),
    (MAX_INNER_RADIUS, MIN_LANE_WIDTH),
    (MAX_INNER_RADIUS, MAX_LANE_WIDTH),
    (100.0, 4.25),  # the middle
    (15.0, MAX_LANE_WIDTH),  # netconvert's worst curve (0.58 m), replaced by arcs
]
RANGE_GRID = sorted(
    {
        (r, w)
        for w in (MIN_LANE_WIDTH, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, MAX_LANE_WIDTH)
        for r in (_smallest(w), 1.5 * _smallest(w), 15.0, 20.0, 30.0, 60.0, 120.0, MAX_INNER_RADIUS)
        if r >= _smallest(w)
    }
)


def _check_range_point(
    tmp_path: Path, inner_radius: float, lane_width: float, world: str = "paper", **kw
) -> None:
    geo = _geometry(inner_radius, lane_width, **kw)
    net = _read(generate(geo, tmp_path / "n.net.xml", world))
    check_geometry(net, geo)
    check_connectivity(net, geo)


@pytest.mark.parametrize(("inner_radius", "lane_width"), RANGE_CORNERS)
def test_junction_lanes_follow_the_circles_at_the_corners_of_the_range(
    tmp_path, inner_radius, lane_width
):
    _check_range_point(tmp_path, inner_radius, lane_width)


@pytest.mark.slow
@pytest.mark.parametrize(("inner_radius", "lane_width"), RANGE_GRID)
def test_junction_lanes_follow_the_circles_across_the_range(tmp_path, inner_radius, lane_width):
    _check_range_point(tmp_path, inner_radius, lane_width)


@pytest.mark.slow
@pytest.mark.parametrize(("inner_radius", "lane_width"), RANGE_CORNERS)
@pytest.mark.parametrize("kw", [{"world": "physical"}, {"arm_length": 10.0}])
def test_the_range_holds_in_the_physical_world_and_with_short_arms(
    tmp_path, inner_radius, lane_width, kw
):
    _check_range_point(tmp_path, inner_radius, lane_width, **kw)


def test_arcs_replace_only_the_curves_that_stray(tmp_path):
    # The committed nets keep netconvert's own curves (0.19 m off), byte for byte
    # (test_regenerating_gives_the_committed_file); a ring whose curves stray more gets arcs
    # between the same lane ends, so the ring edges are the ones netconvert cut.
    geo = RoundaboutGeometry()
    for net_file in NETS.values():
        assert through_deviation(_read(net_file), geo) <= THROUGH_CURVE_TOLERANCE
    geo = _geometry(15.0, MAX_LANE_WIDTH)
    fixed = _read(generate(geo, tmp_path / "fixed.net.xml"))
    assert through_deviation(fixed, geo) <= THROUGH_CURVE_TOLERANCE
    # the lanes of the ring edges are where netconvert put them in the first pass
    import sumo_net.generate as gen

    with tempfile.TemporaryDirectory() as tmp:
        own = _read(gen._netconvert(gen.plain_xml(geo), Path(tmp), None))
        assert through_deviation(own, geo) > THROUGH_CURVE_TOLERANCE
        for e in own.getEdges(withInternal=False):
            for lane in e.getLanes():
                assert fixed.getLane(lane.getID()).getShape() == lane.getShape()
