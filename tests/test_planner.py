"""Route planner (Sec. IV-B): initial-lane selection, modified BFS, lane selection mechanism.

Hand-built scenes on the paper's roundabout (no SUMO). Ring lane 0 is the outer lane.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
from scenes import on_approach, on_ring

from kdqn_sumo.config import config_from_dict
from kdqn_sumo.errors import UserError
from kdqn_sumo.safety.planner import (
    INNER_LANE,
    OUTER_LANE,
    GraphEdge,
    InitialLaneCase,
    PlannerConfig,
    RoadGraph,
    WeightedRule,
    edge_cost,
    initial_lane,
    initial_lane_decision,
    lane_change_cost,
    lane_choice,
    lane_choice_decision,
    lane_density,
    modified_bfs,
    omega,
    path_cost,
    plan_route,
    preferred_lane,
    ring_node,
    ring_progress,
    time_to_collision_1d,
)
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.records import Road, VehicleState

G = RoundaboutGeometry()
MERGE0 = math.degrees(G.merge_angle(0))  # where arm 0's entrance joins the ring [deg]
NET = Path(__file__).resolve().parents[1] / "sumo_net" / "roundabout.net.xml"


def ego_at_entrance(speed: float = 12.0) -> VehicleState:
    return on_approach("ego", 0, 0, 45.0, speed, exit_arm=2)


# --- TTC (eq. 28) -----------------------------------------------------------------------------


def test_ttc_1d_closing_and_not_closing() -> None:
    assert time_to_collision_1d(20.0, 15.0, 10.0) == pytest.approx(4.0)
    assert time_to_collision_1d(20.0, 10.0, 15.0) == math.inf
    assert time_to_collision_1d(-1.0, 10.0, 15.0) == 0.0


# --- initial-lane selection (Alg. 1, eqs. 28-31, Fig. 4) ------------------------------------


def test_no_hdv_selects_inner_lane() -> None:
    d = initial_lane_decision(ego_at_entrance(), [], G)
    assert d.case is InitialLaneCase.NO_HDV
    assert d.lane == INNER_LANE


def test_hdvs_off_the_egos_path_do_not_count() -> None:
    # Downstream of the ego's outlet (arm 2 at +90 deg), and far upstream of its entrance.
    far = [on_ring("past_exit", 120.0, 0, 15.0), on_ring("far_up", MERGE0 - 120.0, 1, 15.0)]
    assert initial_lane_decision(ego_at_entrance(), far, G).case is InitialLaneCase.NO_HDV


def test_fig5a_one_hdv_in_outer_lane_selects_inner_lane() -> None:
    hdv = on_ring("h", MERGE0 + 15.0, OUTER_LANE, 8.0)  # ahead of the merge, slower: TTC finite
    d = initial_lane_decision(ego_at_entrance(), [hdv], G)
    assert d.case is InitialLaneCase.ONE_PER_LANE
    assert math.isfinite(d.traffic[OUTER_LANE].ttc_min_s)
    assert d.traffic[INNER_LANE].ttc_min_s == math.inf
    assert d.lane == INNER_LANE


def test_one_hdv_in_inner_lane_only_selects_outer_lane() -> None:
    hdv = on_ring("h", MERGE0 + 15.0, INNER_LANE, 8.0)
    assert initial_lane(ego_at_entrance(), [hdv], G) == OUTER_LANE


def test_fig5b_one_hdv_per_lane_selects_higher_ttc() -> None:
    ego = ego_at_entrance()
    # Same speed; the inner-lane HDV farther ahead -> higher TTC -> inner (paper's example).
    inner_far = [
        on_ring("hi", MERGE0 + 40.0, INNER_LANE, 8.0),
        on_ring("ho", MERGE0 + 20.0, 0, 8.0),
    ]
    d = initial_lane_decision(ego, inner_far, G)
    assert d.case is InitialLaneCase.ONE_PER_LANE
    assert d.traffic[INNER_LANE].ttc_min_s > d.traffic[OUTER_LANE].ttc_min_s
    assert d.lane == INNER_LANE
    # Swapped: the outer-lane HDV is the farther one -> outer.
    outer_far = [
        on_ring("hi", MERGE0 + 20.0, INNER_LANE, 8.0),
        on_ring("ho", MERGE0 + 40.0, 0, 8.0),
    ]
    assert initial_lane(ego, outer_far, G) == OUTER_LANE


def test_fig5b_equal_ttc_prefers_inner_lane() -> None:
    # Both HDVs faster than the ego: no closing, TTC = inf in both lanes -> tie -> inner.
    hdvs = [on_ring("hi", MERGE0 + 20.0, INNER_LANE, 20.0), on_ring("ho", MERGE0 + 25.0, 0, 20.0)]
    d = initial_lane_decision(ego_at_entrance(), hdvs, G)
    assert d.traffic[0].ttc_min_s == d.traffic[1].ttc_min_s == math.inf
    assert d.lane == INNER_LANE


def _crowded_outer() -> list[VehicleState]:
    """Two slow HDVs in the outer lane just ahead of the merge, one fast HDV in the inner lane."""
    return [
        on_ring("o1", MERGE0 + 10.0, OUTER_LANE, 8.0),
        on_ring("o2", MERGE0 + 60.0, OUTER_LANE, 10.0),
        on_ring("i1", MERGE0 + 30.0, INNER_LANE, 14.0),
    ]


def test_weighted_case_scores_follow_eq26() -> None:
    cfg = PlannerConfig()
    d = initial_lane_decision(ego_at_entrance(), _crowded_outer(), G, cfg)
    assert d.case is InitialLaneCase.WEIGHTED
    assert d.traffic[OUTER_LANE].hdv_ids == ("o1", "o2")  # nearest first
    assert d.scores is not None
    for lane in (OUTER_LANE, INNER_LANE):
        t = d.traffic[lane]
        expect = cfg.ttc_weight * min(t.ttc_nearest_s, cfg.ttc_cap_s) + cfg.tdt_weight * t.tdt_s
        assert d.scores[lane] == pytest.approx(expect)
    # "The lane with the lower score is chosen" (the paper's wording, the default rule).
    assert d.lane == min((OUTER_LANE, INNER_LANE), key=lambda lane: d.scores[lane])


def test_weighted_lower_score_rule_can_contradict_the_higher_ttc_rule() -> None:
    """The contradiction documented in docs/safety_layer.md: with w1 > 0, "lower score" prefers
    the lane with the *lower* TTC, the opposite of eq. 30. An empty inner lane (TTC capped at
    its maximum, TDT 0) against an outer lane with two slow HDVs just past the merge point (TTC
    under 2 s): with the TTC term weighted up, the paper's rule sends the ego behind them."""
    cfg = PlannerConfig(ttc_weight=1.0, tdt_weight=0.1)
    hdvs = [on_ring("o1", MERGE0 + 8.0, OUTER_LANE, 2.0), on_ring("o2", MERGE0 + 16.0, 0, 2.0)]
    ego = on_approach("ego", 0, 0, 45.0, 12.0, exit_arm=1)  # the next outlet: short TDT
    paper = initial_lane_decision(ego, hdvs, G, cfg)
    assert paper.case is InitialLaneCase.WEIGHTED
    assert paper.traffic[OUTER_LANE].ttc_nearest_s < paper.traffic[INNER_LANE].ttc_nearest_s
    assert paper.lane == OUTER_LANE  # the lane with the close, slow HDVs
    consistent = initial_lane_decision(
        ego, hdvs, G, replace(cfg, weighted_rule=WeightedRule.SAFETY_CONSISTENT)
    )
    assert consistent.lane == INNER_LANE


def test_initial_lane_needs_the_exit_arm() -> None:
    with pytest.raises(ValueError, match="exit arm"):
        initial_lane(on_approach("ego", 0, 0, 45.0, 12.0), [], G)


# --- modified BFS (eqs. 32-35) --------------------------------------------------------------


def _two_routes() -> RoadGraph:
    """s -> a -> g: 2 edges, 200 m; s -> b -> c -> g: 3 edges, 90 m."""
    return RoadGraph(
        (
            GraphEdge("sa", "s", "a", 100.0),
            GraphEdge("ag", "a", "g", 100.0),
            GraphEdge("sb", "s", "b", 30.0),
            GraphEdge("bc", "b", "c", 30.0),
            GraphEdge("cg", "c", "g", 30.0),
        )
    )


def test_edge_cost_is_eq27() -> None:
    cfg = PlannerConfig(distance_weight=2.0, density_weight=100.0)
    e = GraphEdge("e", "u", "v", 50.0)
    assert edge_cost(e, 5, cfg) == pytest.approx(2.0 * 50.0 + 100.0 * 5 / 50.0)
    with pytest.raises(ValueError):
        edge_cost(e, -1, cfg)


def test_bfs_returns_min_cost_not_fewest_hops() -> None:
    g = _two_routes()
    path = modified_bfs(g, "s", "g")
    assert path == ["sb", "bc", "cg"]
    fewest_hops = ["sa", "ag"]
    assert len(path) > len(fewest_hops)
    assert path_cost(g, path) < path_cost(g, fewest_hops)


def test_bfs_replans_when_density_changes() -> None:
    g = _two_routes()
    counts = {"bc": 20}  # 200 * 20 / 30 m: the short route now costs 223 > 200
    assert modified_bfs(g, "s", "g", counts) == ["sa", "ag"]
    assert modified_bfs(g, "s", "g", {"bc": 2}) == ["sb", "bc", "cg"]


def test_bfs_edge_cases() -> None:
    g = _two_routes()
    assert modified_bfs(g, "s", "s") == []
    with pytest.raises(ValueError, match="no path"):
        modified_bfs(g, "g", "s")


def test_connections_restrict_successors() -> None:
    edges = _two_routes().edges
    g = RoadGraph(edges, frozenset({("sa", "ag"), ("sb", "bc")}))  # no bc -> cg
    assert modified_bfs(g, "s", "g") == ["sa", "ag"]
    with pytest.raises(ValueError, match="unknown edge"):
        RoadGraph(edges, frozenset({("sa", "zz")}))


def test_plan_route_between_edges() -> None:
    g = _two_routes()
    assert plan_route(g, "sb", "cg") == ["sb", "bc", "cg"]
    assert plan_route(g, "sa", "sa") == ["sa"]
    with pytest.raises(ValueError, match="no route"):
        plan_route(g, "ag", "sb")


_TINY_NET = """<?xml version="1.0" encoding="UTF-8"?>
<net version="1.20">
  <location netOffset="0,0" convBoundary="0,0,200,10" origBoundary="0,0,200,10" projParameter="!"/>
  <edge id="sa" from="s" to="a" priority="1">
    <lane id="sa_0" index="0" speed="13.9" length="100" shape="0,0 100,0"/></edge>
  <edge id="ag" from="a" to="g" priority="1">
    <lane id="ag_0" index="0" speed="13.9" length="100" shape="100,0 200,0"/></edge>
  <edge id="sb" from="s" to="b" priority="1">
    <lane id="sb_0" index="0" speed="13.9" length="30" shape="0,0 30,10"/></edge>
  <edge id="bc" from="b" to="c" priority="1">
    <lane id="bc_0" index="0" speed="13.9" length="30" shape="30,10 60,10"/></edge>
  <edge id="cg" from="c" to="g" priority="1">
    <lane id="cg_0" index="0" speed="13.9" length="30" shape="60,10 200,0"/></edge>
  <edge id="sw" from="s" to="w" priority="1">
    <lane id="sw_0" index="0" speed="13.9" length="10" allow="pedestrian" shape="0,0 0,10"/></edge>
  <junction id="s" type="dead_end" x="0" y="0" incLanes="" intLanes="" shape="0,0"/>
  <junction id="a" type="priority" x="100" y="0" incLanes="sa_0" intLanes="" shape="100,0"/>
  <junction id="b" type="priority" x="30" y="10" incLanes="sb_0" intLanes="" shape="30,10"/>
  <junction id="c" type="priority" x="60" y="10" incLanes="bc_0" intLanes="" shape="60,10"/>
  <junction id="g" type="dead_end" x="200" y="0" incLanes="ag_0 cg_0" intLanes="" shape="200,0"/>
  <junction id="w" type="dead_end" x="0" y="10" incLanes="sw_0" intLanes="" shape="0,10"/>
  <connection from="sa" to="ag" fromLane="0" toLane="0" dir="s" state="M"/>
  <connection from="sb" to="bc" fromLane="0" toLane="0" dir="s" state="M"/>
  <connection from="bc" to="cg" fromLane="0" toLane="0" dir="s" state="M"/>
</net>
"""


def test_graph_from_sumolib_hand_written_net(tmp_path: Path) -> None:
    sumolib = pytest.importorskip("sumolib")
    path = tmp_path / "tiny.net.xml"
    path.write_text(_TINY_NET)
    g = RoadGraph.from_sumolib(sumolib.net.readNet(str(path)))
    assert {e.id for e in g.edges} == {"sa", "ag", "sb", "bc", "cg"}  # no pedestrian edge
    assert g.edge("sa").length == pytest.approx(100.0)
    assert g.connections == frozenset({("sa", "ag"), ("sb", "bc"), ("bc", "cg")})
    assert modified_bfs(g, "s", "g") == ["sb", "bc", "cg"]


@pytest.mark.skipif(not NET.is_file(), reason="the SUMO network has not been generated")
def test_graph_from_the_roundabout_network() -> None:
    sumolib = pytest.importorskip("sumolib")
    g = RoadGraph.from_sumolib(sumolib.net.readNet(str(NET)))
    # Counter-clockwise: from the south entrance to the north outlet passes the east arm.
    assert plan_route(g, "in0", "out2") == ["in0", "ring_m0", "ring_a1", "ring_m1", "out2"]
    # No U-turn inside a junction: back to the own arm means a full lap.
    assert plan_route(g, "in0", "out0") == [
        "in0", "ring_m0", "ring_a1", "ring_m1", "ring_a2", "ring_m2", "ring_a3", "ring_m3", "out0",
    ]  # fmt: skip


# --- lane selection mechanism (eqs. 36-40) ---------------------------------------------------


def test_omega_is_zero_before_half_way_and_beta_at_the_exit() -> None:
    assert omega(0.0, 100.0) == 0.0
    assert omega(49.9, 100.0) == 0.0
    assert omega(50.0, 100.0) == 0.0
    assert omega(75.0, 100.0) == pytest.approx(0.15)
    assert omega(100.0, 100.0) == pytest.approx(0.3)
    assert omega(150.0, 100.0, beta=0.5) == pytest.approx(0.5)  # clipped at the exit
    with pytest.raises(ValueError):
        omega(1.0, 0.0)


def test_ring_nodes_are_the_segments_between_ports() -> None:
    half = G.port_half_angle_deg
    nodes = [ring_node(G, math.radians(a)) for a in (-90.0, -90.0 + half + 1.0, -half + 1.0)]
    assert nodes == [0, 1, 2]  # arm 0's port, then to arm 1, then arm 1's port
    assert ring_node(G, math.radians(180.0 + half + 1.0)) == 7
    assert len({ring_node(G, math.radians(a)) for a in range(-180, 180, 5)}) == 2 * G.n_arms


def test_ring_progress_from_merge_to_outlet() -> None:
    ego = on_ring("ego", 0.0, OUTER_LANE, 10.0, exit_arm=2)  # entered at arm 0
    d, d_total = ring_progress(ego, G, entry_arm=0)
    r = G.lane_radius(OUTER_LANE)
    assert d == pytest.approx(math.radians(-MERGE0) * r)
    assert d_total == pytest.approx(math.radians(180.0 - 2 * G.port_half_angle_deg) * r)


def test_density_counts_own_lane_minus_other_lane_on_the_node() -> None:
    ego = on_ring("ego", -45.0, OUTER_LANE, 10.0, exit_arm=2)
    nbs = [
        on_ring("a", -40.0, OUTER_LANE, 10.0),
        on_ring("b", -30.0, OUTER_LANE, 10.0),
        on_ring("c", -35.0, INNER_LANE, 10.0),
        on_ring("d", 45.0, OUTER_LANE, 10.0),  # another node
    ]
    assert lane_density(ego, nbs, G, OUTER_LANE) == 2 - 1
    assert lane_density(ego, nbs, G, INNER_LANE) == 1 - 2


def test_lane_change_cost_is_high_next_to_a_vehicle() -> None:
    cfg = PlannerConfig()
    ego = on_ring("ego", 0.0, INNER_LANE, 10.0, exit_arm=2)
    beside = on_ring("b", 0.0, OUTER_LANE, 10.0)
    assert lane_change_cost(ego, [beside], G, OUTER_LANE, cfg) == pytest.approx(
        cfg.d_safe / cfg.min_distance
    )
    assert lane_change_cost(ego, [beside], G, INNER_LANE, cfg) == pytest.approx(cfg.d_safe / 4.0)
    far = on_ring("f", 90.0, OUTER_LANE, 10.0)
    assert lane_change_cost(ego, [far], G, OUTER_LANE, cfg) == 0.0


def test_lane_choice_tie_keeps_the_lane_by_position() -> None:
    for lane in (OUTER_LANE, INNER_LANE):
        ego = on_ring("ego", MERGE0 + 20.0, lane, 12.0, exit_arm=2)  # before half-way
        d = lane_choice_decision(ego, [], G, entry_arm=0)
        assert d.tie and d.omega == 0.0
        assert d.lane == lane


def test_lane_choice_moves_out_after_half_way() -> None:
    ego = on_ring("ego", 60.0, INNER_LANE, 12.0, exit_arm=2)  # most of the way to arm 2
    d = lane_choice_decision(ego, [], G, entry_arm=0)
    assert 0.0 < d.omega <= PlannerConfig().beta
    assert d.lane == OUTER_LANE


def test_lane_choice_avoids_a_dense_lane_and_a_vehicle_alongside() -> None:
    # Two vehicles ahead in the outer lane on the ego's node: stay inner, though past half-way.
    ego = on_ring("ego", 50.0, INNER_LANE, 12.0, exit_arm=2)
    busy = [on_ring("a", 55.0, OUTER_LANE, 12.0), on_ring("b", 62.0, OUTER_LANE, 12.0)]
    assert lane_choice(ego, busy, G, entry_arm=0) == INNER_LANE
    # A vehicle alongside in the outer lane.
    assert lane_choice(ego, [on_ring("c", 50.0, OUTER_LANE, 12.0)], G, entry_arm=0) == INNER_LANE
    # ... and the inner lane crowded instead: go out.
    crowd = [on_ring("d", 55.0, INNER_LANE, 12.0), on_ring("e", 62.0, INNER_LANE, 12.0)]
    ego_out = on_ring("ego", 50.0, OUTER_LANE, 12.0, exit_arm=2)
    assert lane_choice(ego_out, crowd, G, entry_arm=0) == OUTER_LANE


def test_preferred_lane_dispatches_on_the_road() -> None:
    assert preferred_lane(ego_at_entrance(), [], G) == INNER_LANE
    ring_ego = on_ring("ego", 60.0, INNER_LANE, 12.0, exit_arm=2)
    assert preferred_lane(ring_ego, [], G, entry_arm=0) == OUTER_LANE
    with pytest.raises(ValueError, match="entry arm"):
        preferred_lane(ring_ego, [], G)
    out = VehicleState("ego", 0.0, 50.0, 10.0, math.pi / 2, Road.OUTLET, None, 0, 2, exit_arm=2)
    assert preferred_lane(out, [], G) is None


def test_planner_config_validation_and_from_dict() -> None:
    cfg = config_from_dict(PlannerConfig, {"beta": 0.5, "weighted_rule": "safety_consistent"})
    assert cfg.beta == 0.5 and cfg.weighted_rule is WeightedRule.SAFETY_CONSISTENT
    with pytest.raises(UserError):
        config_from_dict(PlannerConfig, {"bogus": 1})
    with pytest.raises(ValueError):
        PlannerConfig(d_safe=0.0)
    with pytest.raises(ValueError):
        PlannerConfig(weighted_rule="higher")
