"""Route planner (paper Sec. IV-B): pure functions, no SUMO.

Three parts, each a pure function over :class:`~kdqn_sumo.world.records.VehicleState` records:

* **initial-lane selection** at the entrance (Alg. 1 lines 1-12, eqs. 28-31):
  :func:`initial_lane` / :func:`initial_lane_decision`;
* the **modified BFS** over the road graph (eqs. 32-35): :class:`RoadGraph`,
  :func:`modified_bfs`, :func:`plan_route`;
* the **lane selection mechanism** on the ring (eqs. 36-40): :func:`lane_density`,
  :func:`lane_change_cost`, :func:`omega`, :func:`lane_choice`.

Equation numbers are the compiled paper's (``docs/equations.md``: eq. 31 is the weighted TTC,
eqs. 32-35 the BFS, eqs. 36-40 the lane selection, eq. 41 the inspector's safety margin). Ring
lanes: 0 is the outer lane, 1 the inner lane (see :mod:`kdqn_sumo.world.records`). Every value the
paper leaves open is a field of :class:`PlannerConfig` with its unit and the reason for it;
``docs/safety_layer.md`` collects them.
"""

from __future__ import annotations

import functools
import heapq
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from kdqn_sumo.world.geometry import TWO_PI, RoundaboutGeometry, ccw_delta
from kdqn_sumo.world.records import Road, VehicleState

OUTER_LANE = 0
INNER_LANE = 1
RING_LANES = (OUTER_LANE, INNER_LANE)


class WeightedRule(StrEnum):
    """How the weighted score of eq. 31 picks a lane when several HDVs are present."""

    # The paper's text: "the lane with the lower score is chosen", score = w1 TTC + w2 TDT.
    LOWER_SCORE = "lower_score"
    # Consistent with the other cases of Alg. 1 (higher TTC is safer): the lane with the higher
    # w1 TTC - w2 TDT. Not the paper's wording; see docs/safety_layer.md.
    SAFETY_CONSISTENT = "safety_consistent"


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """Parameters of the route planner. The paper fixes only ``beta``; the rest are ours."""

    # --- initial-lane selection (Alg. 1, eqs. 28-31) ---
    # [-] w1 of eq. 31. Equal weights: both terms are times in seconds and the paper gives no
    # preference between them.
    ttc_weight: float = 0.5
    # [-] w2 of eq. 31 (see ttc_weight).
    tdt_weight: float = 0.5
    # [s] TTC above this carries no risk information; the cap keeps eq. 31 finite when a lane
    # has no HDV or no closing HDV.
    ttc_cap_s: float = 10.0
    # [m] ring distance upstream of the ego's merge point within which a circulating HDV counts:
    # 2 s of traffic at the paper's 20 m/s mean HDV speed.
    look_back: float = 40.0
    # [m/s] floor on an HDV's speed in the TDT of eq. 31 (a stopped HDV has a finite time).
    tdt_speed_floor: float = 1.0
    # Which lane eq. 31 picks; the default is the paper's wording.
    weighted_rule: WeightedRule = WeightedRule.LOWER_SCORE
    # --- modified BFS (eqs. 32-35) ---
    # [1/m] w1 of eq. 32: one cost unit per metre of road.
    distance_weight: float = 1.0
    # [m/veh] w2 of eq. 32: a jammed edge (one vehicle per ~7 m, 0.14 veh/m) costs as much as
    # ~30 m of extra road, about the length of one ring edge between two ports.
    density_weight: float = 200.0
    # --- lane selection (eqs. 36-40) ---
    # [m] D_safe of eq. 38: the IDM desired gap at 15 m/s (2 m + 15 m/s x 1.2 s, about 20 m).
    d_safe: float = 20.0
    # [m] floor on D(EV, NV) in eq. 38, so that a vehicle level with the ego gives a large but
    # finite cost (D_safe / 0.5 m = 40).
    min_distance: float = 0.5
    # [-] beta of eq. 39, the outer-lane preference at the exit (paper: 0.3).
    beta: float = 0.3
    # [-] two lane costs closer than this are a tie, broken by position (Sec. IV-B).
    tie_tolerance: float = 1e-9

    def __post_init__(self) -> None:
        object.__setattr__(self, "weighted_rule", WeightedRule(self.weighted_rule))
        for name in ("ttc_cap_s", "tdt_speed_floor", "d_safe", "min_distance"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("ttc_weight", "tdt_weight", "look_back", "distance_weight",
                     "density_weight", "beta", "tie_tolerance"):  # fmt: skip
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)}")


# ---------------------------------------------------------------------------------------------
# Shared helpers
# ---------------------------------------------------------------------------------------------


def ring_lane_of(vehicle: VehicleState, geometry: RoundaboutGeometry) -> int:
    """The ring lane of a vehicle: its ``ring_lane`` or, when unset, the lane nearest its radius."""
    if vehicle.ring_lane is not None:
        return vehicle.ring_lane
    return OUTER_LANE if vehicle.radius >= geometry.centre_radius else INNER_LANE


def entry_point(geometry: RoundaboutGeometry, arm: int, ring_lane: int) -> tuple[float, float]:
    """Where an arm's entrance joins a ring lane [m]: the lane's centre line at the merge angle."""
    r = geometry.lane_radius(ring_lane)
    a = geometry.merge_angle(arm)
    return (r * math.cos(a), r * math.sin(a))


def time_to_collision_1d(gap: float, follower_speed: float, leader_speed: float) -> float:
    """TTC [s] of two vehicles in one lane (eq. 28): gap / (v_follower - v_leader).

    Args:
        gap: bumper-to-bumper gap [m]; ``<= 0`` means they already touch (TTC 0).
        follower_speed: speed of the rear vehicle [m/s].
        leader_speed: speed of the front vehicle [m/s].

    Returns:
        The time to collision, ``inf`` when the rear vehicle is not faster.
    """
    if gap <= 0.0:
        return 0.0
    closing = follower_speed - leader_speed
    return gap / closing if closing > 0.0 else math.inf


# ---------------------------------------------------------------------------------------------
# Initial-lane selection (Alg. 1 lines 1-12, eqs. 28-31)
# ---------------------------------------------------------------------------------------------


class InitialLaneCase(StrEnum):
    """Which case of Sec. IV-B decided the initial lane."""

    NO_HDV = "no_hdv"  # eq. 29
    ONE_PER_LANE = "one_per_lane"  # eq. 30, Fig. 4 (a) and (b)
    WEIGHTED = "weighted"  # eq. 31


@dataclass(frozen=True, slots=True)
class LaneTraffic:
    """What the initial-lane selection sees on one ring lane."""

    lane: int
    hdv_ids: tuple[str, ...]  # relevant HDVs on this lane, nearest first
    ttc_min_s: float  # [s] smallest TTC of these HDVs (eq. 28), inf if none
    ttc_nearest_s: float  # [s] TTC of the nearest of them (TTC_nearest of eq. 31)
    tdt_s: float  # [s] TDT of eq. 31: their summed driving time to the ego's outlet


@dataclass(frozen=True, slots=True)
class InitialLaneDecision:
    """Result of :func:`initial_lane_decision`."""

    lane: int  # the selected ring lane (0 outer, 1 inner)
    case: InitialLaneCase
    traffic: tuple[LaneTraffic, LaneTraffic]  # indexed by ring lane
    scores: tuple[float, float] | None  # eq. 31 score per lane (WEIGHTED case only)


def _ego_ring_reference(
    ego: VehicleState, geometry: RoundaboutGeometry, lane: int
) -> tuple[float, float]:
    """(merge angle [rad], ego's distance to the merge point [m]) for the ego's entry to ``lane``.

    On an approach, the ego is mapped onto the ring lane as a virtual vehicle ``d`` metres before
    its merge point; on the ring it is where it is (``d = 0``).
    """
    if ego.road is Road.APPROACH:
        if ego.arm is None:
            raise ValueError(f"ego {ego.id!r} is on an approach without an arm index")
        ex, ey = entry_point(geometry, ego.arm, lane)
        return geometry.merge_angle(ego.arm), math.hypot(ex - ego.x, ey - ego.y)
    return ego.polar_angle, 0.0


def _lane_traffic(
    ego: VehicleState,
    hdvs: Sequence[VehicleState],
    geometry: RoundaboutGeometry,
    lane: int,
    cfg: PlannerConfig,
) -> LaneTraffic:
    """TTC (eq. 28) and TDT (eq. 31) of the HDVs on ``lane`` that matter to the ego's path.

    An HDV matters when it is on the lane between ``look_back`` metres upstream of the ego's merge
    point and the ego's outlet. TTC uses the 1-D gap between the virtual ego and the HDV, in the
    direction of closing (an HDV ahead: ego speed - HDV speed, as in eq. 28; an HDV behind: the
    reverse).
    """
    if ego.exit_arm is None:
        raise ValueError(f"ego {ego.id!r} has no exit arm")
    r = geometry.lane_radius(lane)
    circumference = TWO_PI * r
    merge, d_merge = _ego_ring_reference(ego, geometry, lane)
    path_len = geometry.ring_distance(merge, geometry.diverge_angle(ego.exit_arm), lane)
    rows: list[tuple[float, float, str, float]] = []  # (|ds|, ttc, id, time to outlet)
    for h in hdvs:
        if h.road is not Road.RING or ring_lane_of(h, geometry) != lane:
            continue
        delta = ccw_delta(merge, h.polar_angle) * r  # [m] from the merge point, downstream
        if delta > path_len:
            delta -= circumference  # upstream of the merge point
            if delta < -cfg.look_back:
                continue
        ds = delta + d_merge  # [m] HDV centre minus virtual-ego centre, along the lane
        half = 0.5 * (ego.length + h.length)
        if ds >= 0.0:
            ttc = time_to_collision_1d(ds - half, ego.speed, h.speed)
        else:
            ttc = time_to_collision_1d(-ds - half, h.speed, ego.speed)
        to_outlet = (path_len - delta) / max(h.speed, cfg.tdt_speed_floor)
        rows.append((abs(ds), ttc, h.id, to_outlet))
    rows.sort()
    return LaneTraffic(
        lane=lane,
        hdv_ids=tuple(row[2] for row in rows),
        ttc_min_s=min((row[1] for row in rows), default=math.inf),
        ttc_nearest_s=rows[0][1] if rows else math.inf,
        tdt_s=math.fsum(row[3] for row in rows),
    )


def initial_lane_decision(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: PlannerConfig | None = None,
) -> InitialLaneDecision:
    """Initial-lane selection at the entrance (Alg. 1 lines 1-12, eqs. 28-31).

    * no relevant HDV on the ring: the inner lane (eq. 29);
    * at most one HDV per lane (Fig. 4 (a) and (b)): the lane with the higher TTC (eq. 28), the
      inner lane on ties (eq. 30); an empty lane has TTC = inf;
    * a lane with two or more HDVs: TTC_weighted = w1 TTC_nearest + w2 TDT per lane (eq. 31),
      TTC capped at ``ttc_cap_s``; by default the lane with the **lower** score, as the paper
      says (``cfg.weighted_rule``; see docs/safety_layer.md for why this contradicts eq. 30).

    Args:
        ego: the ego vehicle, on an approach (``arm`` set) or already on the ring; its
            ``exit_arm`` must be set.
        neighbours: the other vehicles; only those on the ring are HDVs "in the roundabout".
        geometry: the roundabout.
        cfg: planner parameters.
    """
    cfg = cfg or PlannerConfig()
    hdvs = [v for v in neighbours if v.id != ego.id]
    out = _lane_traffic(ego, hdvs, geometry, OUTER_LANE, cfg)
    inner = _lane_traffic(ego, hdvs, geometry, INNER_LANE, cfg)
    traffic = (out, inner)
    n_out, n_in = len(out.hdv_ids), len(inner.hdv_ids)
    if n_out + n_in == 0:
        return InitialLaneDecision(INNER_LANE, InitialLaneCase.NO_HDV, traffic, None)
    if max(n_out, n_in) <= 1:
        lane = INNER_LANE if inner.ttc_min_s >= out.ttc_min_s else OUTER_LANE
        return InitialLaneDecision(lane, InitialLaneCase.ONE_PER_LANE, traffic, None)
    ttc = [min(t.ttc_nearest_s, cfg.ttc_cap_s) for t in traffic]
    if cfg.weighted_rule is WeightedRule.LOWER_SCORE:
        scores = tuple(cfg.ttc_weight * ttc[i] + cfg.tdt_weight * traffic[i].tdt_s for i in (0, 1))
        lane = INNER_LANE if scores[INNER_LANE] <= scores[OUTER_LANE] else OUTER_LANE
    else:
        scores = tuple(cfg.ttc_weight * ttc[i] - cfg.tdt_weight * traffic[i].tdt_s for i in (0, 1))
        lane = INNER_LANE if scores[INNER_LANE] >= scores[OUTER_LANE] else OUTER_LANE
    return InitialLaneDecision(lane, InitialLaneCase.WEIGHTED, traffic, (scores[0], scores[1]))


def initial_lane(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: PlannerConfig | None = None,
) -> int:
    """The ring lane chosen at the entrance (0 outer, 1 inner): :func:`initial_lane_decision`."""
    return initial_lane_decision(ego, neighbours, geometry, cfg).lane


# ---------------------------------------------------------------------------------------------
# Modified BFS over the road graph (eqs. 32-35)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class GraphEdge:
    """A drivable road: an edge of the road graph between two junctions (nodes)."""

    id: str
    from_node: str
    to_node: str
    length: float  # [m] L_e of eq. 33, D(e) of eq. 32

    def __post_init__(self) -> None:
        if not self.length > 0.0:
            raise ValueError(f"edge {self.id!r}: length must be positive, got {self.length}")


@dataclass(frozen=True, slots=True)
class RoadGraph:
    """Road graph of Sec. IV-B: nodes are junctions, edges drivable roads.

    ``connections`` (pairs ``(from_edge, to_edge)``) restricts which edge may follow which, as
    SUMO's connections do; without it, any edge leaving a node may follow any edge entering it.
    """

    edges: tuple[GraphEdge, ...]
    connections: frozenset[tuple[str, str]] | None = None
    _by_id: dict[str, GraphEdge] = field(init=False, repr=False, compare=False)
    _leaving: dict[str, tuple[str, ...]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        by_id: dict[str, GraphEdge] = {}
        leaving: dict[str, list[str]] = {}
        for e in self.edges:
            if e.id in by_id:
                raise ValueError(f"duplicate edge id {e.id!r}")
            by_id[e.id] = e
            leaving.setdefault(e.from_node, []).append(e.id)
        if self.connections is not None:
            for a, b in self.connections:
                if a not in by_id or b not in by_id:
                    raise ValueError(f"connection {a!r} -> {b!r} names an unknown edge")
        object.__setattr__(self, "_by_id", by_id)
        object.__setattr__(self, "_leaving", {k: tuple(sorted(v)) for k, v in leaving.items()})

    @classmethod
    def from_sumolib(cls, net: Any, vclass: str = "passenger") -> RoadGraph:
        """Build the graph from a ``sumolib.net.readNet(path)`` network.

        Keeps the normal (non-internal) edges that ``vclass`` may use, and the edge-to-edge
        connections between them.
        """
        edges = []
        for e in net.getEdges():
            if e.getFunction() not in ("", "normal") or not e.allows(vclass):
                continue
            edges.append(
                GraphEdge(e.getID(), e.getFromNode().getID(), e.getToNode().getID(), e.getLength())
            )
        keep = {e.id for e in edges}
        conns = set()
        for e in net.getEdges():
            if e.getID() not in keep:
                continue
            for to_edge in e.getOutgoing():
                if to_edge.getID() in keep:
                    conns.add((e.getID(), to_edge.getID()))
        return cls(tuple(edges), frozenset(conns))

    def edge(self, edge_id: str) -> GraphEdge:
        try:
            return self._by_id[edge_id]
        except KeyError:
            raise KeyError(f"unknown edge {edge_id!r}") from None

    @property
    def nodes(self) -> frozenset[str]:
        return frozenset(n for e in self.edges for n in (e.from_node, e.to_node))

    def leaving(self, node: str) -> tuple[str, ...]:
        """Ids of the edges that start at ``node``."""
        return self._leaving.get(node, ())

    def successors(self, edge_id: str) -> tuple[str, ...]:
        """Ids of the edges a vehicle may take after ``edge_id``."""
        nxt = self.leaving(self.edge(edge_id).to_node)
        if self.connections is None:
            return nxt
        return tuple(b for b in nxt if (edge_id, b) in self.connections)


def edge_cost(edge: GraphEdge, n_vehicles: int, cfg: PlannerConfig | None = None) -> float:
    """C(e) = w1 D(e) + w2 N_e / L_e (eqs. 32-33) [-]: length plus live traffic density."""
    cfg = cfg or PlannerConfig()
    if n_vehicles < 0:
        raise ValueError(f"edge {edge.id!r}: negative vehicle count {n_vehicles}")
    return cfg.distance_weight * edge.length + cfg.density_weight * n_vehicles / edge.length


def _search(
    graph: RoadGraph,
    sources: Sequence[str],
    source_cost: Mapping[str, float],
    is_goal: Callable[[str], bool],
    vehicle_counts: Mapping[str, int],
    cfg: PlannerConfig,
) -> list[str] | None:
    """Best-first (uniform-cost) search over edges; the cheapest edge sequence to a goal edge."""
    heap: list[tuple[float, int, str]] = []
    parent: dict[str, str | None] = {}
    best: dict[str, float] = {}
    for e in sources:
        c = source_cost[e]
        if c < best.get(e, math.inf):
            best[e] = c
            parent[e] = None
            heapq.heappush(heap, (c, 1, e))
    done: set[str] = set()
    while heap:
        cost, hops, e = heapq.heappop(heap)
        if e in done:
            continue
        done.add(e)
        if is_goal(e):
            path = [e]
            while (p := parent[path[-1]]) is not None:
                path.append(p)
            return path[::-1]
        for nxt in graph.successors(e):
            c = cost + edge_cost(graph.edge(nxt), int(vehicle_counts.get(nxt, 0)), cfg)
            if c < best.get(nxt, math.inf):
                best[nxt] = c
                parent[nxt] = e
                heapq.heappush(heap, (c, hops + 1, nxt))
    return None


def modified_bfs(
    graph: RoadGraph,
    start: str,
    goal: str,
    vehicle_counts: Mapping[str, int] | None = None,
    cfg: PlannerConfig | None = None,
) -> list[str]:
    """The paper's "modified BFS" (eqs. 34-35): the minimum-cost path from node to node.

    p* = argmin over paths s -> ... -> g of the summed edge cost C(e) (eq. 32), with the live
    vehicle counts ``N_e``. A first-in-first-out BFS returns the path with the fewest edges, which
    is not the cheapest when costs differ, so this is a uniform-cost (Dijkstra) search: the
    frontier is expanded cheapest first, which is exactly eq. 35 for non-negative costs.

    Args:
        graph: the road graph.
        start: start node (junction) id.
        goal: goal node id.
        vehicle_counts: vehicles per edge id (missing edges count 0).
        cfg: planner parameters (w1, w2 of eq. 32).

    Returns:
        The edge ids of the cheapest path, in driving order (``[]`` when ``start == goal``).

    Raises:
        ValueError: when ``goal`` cannot be reached from ``start``.
    """
    cfg = cfg or PlannerConfig()
    counts = vehicle_counts or {}
    if start == goal:
        return []
    sources = graph.leaving(start)
    costs = {e: edge_cost(graph.edge(e), int(counts.get(e, 0)), cfg) for e in sources}
    path = _search(graph, sources, costs, lambda e: graph.edge(e).to_node == goal, counts, cfg)
    if path is None:
        raise ValueError(f"no path from node {start!r} to node {goal!r}")
    return path


def plan_route(
    graph: RoadGraph,
    from_edge: str,
    to_edge: str,
    vehicle_counts: Mapping[str, int] | None = None,
    cfg: PlannerConfig | None = None,
) -> list[str]:
    """The cheapest edge route from the edge a vehicle is on to a target edge (eqs. 32-35).

    The same search as :func:`modified_bfs`, but between edges and respecting the connections,
    so the result can be given to SUMO as a route (``traci.vehicle.setRoute``).

    Returns:
        ``[from_edge, ..., to_edge]``.

    Raises:
        ValueError: when ``to_edge`` cannot be reached from ``from_edge``.
    """
    cfg = cfg or PlannerConfig()
    counts = vehicle_counts or {}
    graph.edge(from_edge), graph.edge(to_edge)  # unknown ids raise KeyError here
    path = _search(graph, [from_edge], {from_edge: 0.0}, lambda e: e == to_edge, counts, cfg)
    if path is None:
        raise ValueError(f"no route from edge {from_edge!r} to edge {to_edge!r}")
    return path


def path_cost(
    graph: RoadGraph,
    path: Sequence[str],
    vehicle_counts: Mapping[str, int] | None = None,
    cfg: PlannerConfig | None = None,
) -> float:
    """Summed edge cost of a path (the objective of eq. 35)."""
    counts = vehicle_counts or {}
    return sum(edge_cost(graph.edge(e), int(counts.get(e, 0)), cfg) for e in path)


# ---------------------------------------------------------------------------------------------
# Lane selection mechanism on the ring (eqs. 36-40)
# ---------------------------------------------------------------------------------------------


def ring_node(geometry: RoundaboutGeometry, polar_angle: float) -> int:
    """The lane node ``n`` of eq. 36 at a polar angle: the ring segment between two ports.

    The ring is cut at every diverge and merge point, as highway-env's roundabout cuts it into
    lanes between its nodes: segment ``2 i`` runs from arm i's diverge point to its merge point
    (along the port), segment ``2 i + 1`` from arm i's merge point to arm i+1's diverge point.
    """
    base, bounds = _ring_node_bounds(geometry)
    rel = ccw_delta(base, polar_angle)
    node = 0
    for j, b in enumerate(bounds):
        if rel >= b:
            node = j
    return node


@functools.lru_cache(maxsize=16)
def _ring_node_bounds(geometry: RoundaboutGeometry) -> tuple[float, tuple[float, ...]]:
    """(arm 0's diverge angle, the counter-clockwise angle from it to the start of each ring
    segment of :func:`ring_node`) [rad]."""
    base = geometry.diverge_angle(0)
    bounds = []
    for j in range(2 * geometry.n_arms):
        arm, is_merge = divmod(j, 2)
        b = geometry.merge_angle(arm) if is_merge else geometry.diverge_angle(arm)
        bounds.append(ccw_delta(base, b))
    return base, tuple(bounds)


def lane_density(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    lane: int,
) -> int:
    """D(n, l) of eq. 36: vehicles on the ego's node in lane ``l`` minus those in the other lane.

    Only vehicles on the ring count (the node is a ring segment, :func:`ring_node`).
    """
    n = ring_node(geometry, ego.polar_angle)
    d = 0
    for v in neighbours:
        if v.id == ego.id or v.road is not Road.RING:
            continue
        if ring_node(geometry, v.polar_angle) == n:
            d += 1 if ring_lane_of(v, geometry) == lane else -1
    return d


def lane_change_cost(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    lane: int,
    cfg: PlannerConfig | None = None,
) -> float:
    """C(n, l) of eq. 38: sum of D_safe / D(EV, NV) over the vehicles closer than D_safe.

    As printed, eq. 38 does not depend on ``l``; here D(EV, NV) is measured from the ego's
    position moved onto lane ``l`` (same polar angle, that lane's radius), so C is the cost of
    *being* in lane ``l``: a vehicle level with the ego in the other lane makes a change there
    expensive. For the ego's own lane this is (nearly) the paper's formula. D is floored at
    ``min_distance``.
    """
    cfg = cfg or PlannerConfig()
    r = geometry.lane_radius(lane)
    a = ego.polar_angle
    px, py = r * math.cos(a), r * math.sin(a)
    cost = 0.0
    for v in neighbours:
        if v.id == ego.id:
            continue
        d = math.hypot(v.x - px, v.y - py)
        if d < cfg.d_safe:
            cost += cfg.d_safe / max(d, cfg.min_distance)
    return cost


def omega(d: float, d_total: float, beta: float = 0.3) -> float:
    """Outer-lane preference omega(d) of eq. 39 [-].

    0 before half the distance to the exit, then rising linearly to ``beta`` at the exit.

    Args:
        d: distance travelled from the entrance [m] (clipped to ``[0, d_total]``).
        d_total: distance from the entrance to the target exit [m], > 0.
        beta: the preference at the exit (paper: 0.3).
    """
    if not d_total > 0.0:
        raise ValueError(f"d_total must be positive, got {d_total}")
    d = min(max(d, 0.0), d_total)
    half = 0.5 * d_total
    if d < half:
        return 0.0
    return beta * (d - half) / half


def ring_progress(
    ego: VehicleState, geometry: RoundaboutGeometry, entry_arm: int
) -> tuple[float, float]:
    """(d, d_total) of eq. 39 [m] on the ego's lane: travelled since the merge point, and the
    whole way from the merge point to the ego's outlet (``ego.exit_arm``)."""
    if ego.exit_arm is None:
        raise ValueError(f"ego {ego.id!r} has no exit arm")
    lane = ring_lane_of(ego, geometry)
    merge = geometry.merge_angle(entry_arm)
    total_angle = ccw_delta(merge, geometry.diverge_angle(ego.exit_arm))
    travelled = ccw_delta(merge, ego.polar_angle)
    if travelled > total_angle:
        # Either past the outlet, or not yet at the merge point (still on the entry junction).
        travelled = total_angle if travelled - total_angle < 0.5 * (TWO_PI - total_angle) else 0.0
    r = geometry.lane_radius(lane)
    return travelled * r, total_angle * r


@dataclass(frozen=True, slots=True)
class LaneChoice:
    """Result of :func:`lane_choice_decision`."""

    lane: int  # l_c of eq. 40 (0 outer, 1 inner)
    costs: tuple[float, float]  # D + C - omega 1(outer), indexed by ring lane
    density: tuple[int, int]  # D(n, l), eq. 36
    change_cost: tuple[float, float]  # C(n, l), eq. 38
    omega: float  # omega(d), eq. 39
    tie: bool  # the costs were equal and the position decided


def lane_choice_decision(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: PlannerConfig | None = None,
    *,
    entry_arm: int,
) -> LaneChoice:
    """Lane selection on the ring (eqs. 36-40).

    l_c = argmin over l of D(n, l) + C(n, l) - omega(d) 1(l = outer). On a tie the vehicle's
    position decides (Sec. IV-B): the lane whose centre line is nearer the ego, i.e. the lane it
    is in (no lane change for nothing).

    Args:
        ego: the ego on the ring; ``exit_arm`` must be set.
        neighbours: the other vehicles.
        geometry: the roundabout.
        cfg: planner parameters.
        entry_arm: the arm the ego entered by (for d of eq. 39). On the ring a VehicleState's
            ``arm`` is the ring edge's, not the entry's, so it has to be given.
    """
    cfg = cfg or PlannerConfig()
    entry = entry_arm
    nbs = [v for v in neighbours if v.id != ego.id]
    d, d_total = ring_progress(ego, geometry, entry)
    w = omega(d, d_total, cfg.beta)
    dens = tuple(lane_density(ego, nbs, geometry, lane) for lane in RING_LANES)
    chg = tuple(lane_change_cost(ego, nbs, geometry, lane, cfg) for lane in RING_LANES)
    costs = tuple(dens[i] + chg[i] - (w if i == OUTER_LANE else 0.0) for i in RING_LANES)
    tie = abs(costs[0] - costs[1]) <= cfg.tie_tolerance
    if tie:
        r = ego.radius
        lane = min(RING_LANES, key=lambda i: (abs(r - geometry.lane_radius(i)), i))
    else:
        lane = OUTER_LANE if costs[0] < costs[1] else INNER_LANE
    return LaneChoice(lane, (costs[0], costs[1]), (dens[0], dens[1]), (chg[0], chg[1]), w, tie)


def lane_choice(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: PlannerConfig | None = None,
    *,
    entry_arm: int,
) -> int:
    """l_c of eq. 40 (0 outer, 1 inner); see :func:`lane_choice_decision`."""
    return lane_choice_decision(ego, neighbours, geometry, cfg, entry_arm=entry_arm).lane


def preferred_lane(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: PlannerConfig | None = None,
    *,
    entry_arm: int | None = None,
) -> int | None:
    """The planner's lane for the ego now: :func:`initial_lane` on an approach (the approach lane
    that feeds it has the same index), :func:`lane_choice` on the ring (``entry_arm`` needed),
    ``None`` on an outlet.

    This is the lane that the action inspector's priority score (Alg. 1) rewards.
    """
    if ego.road is Road.APPROACH:
        return initial_lane(ego, neighbours, geometry, cfg)
    if ego.road is Road.RING:
        if entry_arm is None:
            raise ValueError("preferred_lane needs the ego's entry arm on the ring")
        return lane_choice(ego, neighbours, geometry, cfg, entry_arm=entry_arm)
    return None
