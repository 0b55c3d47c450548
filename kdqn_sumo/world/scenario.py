"""Traffic demand for the two modes of the paper (Sec. VI, Fig. 5): pure, no SUMO.

Each mode has ``n_circulating`` HDVs in the roundabout when the ego starts (normal: 6, hard: 10;
with the ego, the paper's 7 and 11 vehicles) and HDVs merging in from every entrance.

* The route files (``scenarios/<mode>.rou.xml``, written by :func:`route_xml`) hold the vehicle
  types (IDM HDVs, the ego), one route per entrance/outlet pair, and the merging flows, whose
  arrivals SUMO draws from its ``--seed``.
* The circulating HDVs are placed at every reset by the environment from the episode's seed
  (:func:`sample_circulating`): random lane, position on the whole ring, desired speed and
  destination; a short warm-up of random length lets IDM settle their gaps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from kdqn_sumo.world.geometry import RoundaboutGeometry, ring_edge_ids
from kdqn_sumo.world.idm import IdmConfig, start_speed
from kdqn_sumo.world.records import VEHICLE_LENGTH, VEHICLE_WIDTH

HDV_TYPE = "hdv"
EGO_TYPE = "ego"
EMERGENCY_TYPE = "emergency"  # SUMO's own emergency vehicles (issue 32), off by default
# [m] SUMO's device.bluelight.reactiondist default: how far ahead of an emergency vehicle SUMO's
# drivers react to its siren (MSDevice_Bluelight). Written into the vType so that the route file
# says what the HDVs react to; the inspector's InspectorConfig.emergency_reach_m is the same.
BLUELIGHT_REACTION_M = 25.0
# The HDVs' drivers: more attributes of their vType over IdmConfig's. "paper" (the default):
# none, SUMO's defaults for the junction model and the lane changes. "calibrated": chosen by a
# search against HCM 2010's entry capacity (results/capacity/calibration: paper world, short
# runs, scored by the mean |ln(SUMO/HCM)| over flows and lanes; README "Capacity against field
# data"); a world option, not the paper's.
HDV_DRIVERS: dict[str, dict[str, str]] = {
    "paper": {},
    "calibrated": {
        # [-] LC2013's willingness to change lanes to help others (SUMO's default 1, range
        # 0..1). 0: no cooperative changes and no slowing down to let a lane changer in. With
        # SUMO's default the outer ring lane makes room for every inner-lane HDV moving out
        # before its exit, and the right entry lane, feeding that lane, starves (SUMO/HCM 0.46
        # with nothing circulating); at 0 it is the left lane that waits at its merge. The
        # search's score fell from 1.078 (impatience 0.5 alone) to 0.490 with it (seed 0,
        # rounds 2 and 5); 0.2 and 0.5 stopped the left entry (round 4).
        "lcCooperative": "0",
        # [-] willingness to impede a vehicle with the right of way (SUMO's default 0, range
        # 0..1; it grows further by the waiting time over --time-to-impatience): at 0 an
        # entrant takes only gaps that make no circulating HDV slow down, at 1 any gap the
        # circulating HDV can still brake for at its hardest. 0.5: score 0.460 against 0.556
        # at 0 (seeds 0 and 1, rounds 5-6); 1 scored alike for about four times SUMO's
        # emergency-braking warnings (rounds 3-4).
        "impatience": "0.5",
        # Not lcStrategic 0, though it scored better (0.401, round 5): with lcCooperative 0 it
        # makes HDVs collide at the merge junctions: 7 in 6 h of hard mode's merging traffic
        # (scenarios/hard_calibrated.sumocfg, seeds 1-6), 0 with this set and with the paper's.
    },
}


@dataclass(frozen=True, slots=True)
class ScenarioConfig:
    """Demand of one mode."""

    mode: str = "normal"
    n_circulating: int = 6  # [-] HDVs in the roundabout at the ego's start (paper Fig. 5)
    merge_rate: float = 0.04  # [veh/s] merging HDVs per entrance (SUMO flow probability per s)
    hdv_speed_mean: float = 20.0  # [m/s] mean HDV desired speed (paper Sec. VI)
    hdv_speed_spread: float = 0.15  # [-] HDV desired speeds stay within +-15 % of the mean
    hdv_speed_sigma: float = (
        0.075  # [-] std of the desired speed relative to the mean (2 sigma = 15 %)
    )
    extra_laps: int = 2  # [-] full laps a circulating HDV drives before heading to its outlet
    warmup_min: float = 0.0  # [s] extra warm-up after all circulating HDVs are inserted ...
    warmup_max: float = 3.0  # [s] ... drawn uniformly from [warmup_min, warmup_max]
    min_spacing: float = (
        12.0  # [m] centre-to-centre, between circulating HDVs on one lane at the start
    )
    max_insert_time: float = 30.0  # [s] give up (scenario error) if HDVs cannot be inserted
    # [veh/s] SUMO's emergency vehicles per entrance (SUMO flow probability per s), routed like
    # the merging HDVs; 0 (the default and every mode's): none, the route file as before.
    emergency_rate: float = 0.0

    def __post_init__(self) -> None:
        if self.n_circulating < 0:
            raise ValueError(f"n_circulating must be >= 0, got {self.n_circulating}")
        if not 0.0 <= self.merge_rate <= 1.0:
            raise ValueError(f"merge_rate must be in [0, 1] veh/s, got {self.merge_rate}")
        if not 0.0 <= self.emergency_rate <= 1.0:
            raise ValueError(f"emergency_rate must be in [0, 1] veh/s, got {self.emergency_rate}")
        if self.hdv_speed_mean <= 0.0 or not 0.0 <= self.hdv_speed_spread < 1.0:
            raise ValueError("bad HDV speed distribution")
        if not 0.0 <= self.warmup_min <= self.warmup_max:
            raise ValueError("need 0 <= warmup_min <= warmup_max")


MODES: dict[str, ScenarioConfig] = {
    "normal": ScenarioConfig(mode="normal", n_circulating=6, merge_rate=0.04),
    "hard": ScenarioConfig(mode="hard", n_circulating=10, merge_rate=0.06),
}


def ring_capacity(geo: RoundaboutGeometry, min_spacing: float) -> int:
    """How many circulating HDVs fit on the two ring lanes at ``min_spacing`` [m] centre to
    centre: each lane's circumference (2 pi r, less 2 % for the shorter paths SUMO's junction
    lanes take) over the spacing, rounded down."""
    return sum(int(0.98 * 2.0 * math.pi * geo.lane_radius(lane) // min_spacing) for lane in (0, 1))


def demand(
    mode: str,
    hdvs: int | None = None,
    merge_rate_veh_h: float | None = None,
    emergency_rate_veh_h: float = 0.0,
) -> ScenarioConfig:
    """The demand of ``mode`` (a named preset) with the circulating HDVs and the merging rate
    per entrance [veh/h] overridden where given, and ``emergency_rate_veh_h`` emergency vehicles
    per entrance [veh/h] (none by default)."""
    base = scenario_for(mode)
    changes: dict[str, float | int] = {}
    if hdvs is not None:
        changes["n_circulating"] = int(hdvs)
    if merge_rate_veh_h is not None:
        changes["merge_rate"] = float(merge_rate_veh_h) / 3600.0
    if emergency_rate_veh_h:
        changes["emergency_rate"] = float(emergency_rate_veh_h) / 3600.0
    return replace(base, **changes) if changes else base


def check_demand(
    mode: str,
    geometry: RoundaboutGeometry,
    hdvs: int | None,
    merge_rate_veh_h: float | None,
    hdv_driver: str,
    route_file: str,
    emergency_rate_veh_h: float = 0.0,
) -> None:
    """Raise ``ValueError`` naming the problem unless the demand options go together: a known
    HDV driver, ``hdvs`` within the ring's capacity (:func:`ring_capacity` at the mode's
    spacing), ``merge_rate_veh_h`` and ``emergency_rate_veh_h`` within 0..3600 veh/h per
    entrance, and neither a driver of its own nor a merging or emergency rate with a
    ``route_file`` (theirs is a route file of its own)."""
    hdv_driver_attributes(hdv_driver)  # raises on an unknown driver, naming the known
    if hdv_driver != "paper" and route_file:
        raise ValueError(
            "hdv_driver and route_file exclude each other: the driver's vType is in the "
            "route file (scenarios/<mode>_<driver>.rou.xml)"
        )
    if hdvs is not None:
        cap = ring_capacity(geometry, scenario_for(mode).min_spacing)
        if not 0 <= hdvs <= cap:
            raise ValueError(
                f"hdvs must be in 0..{cap}: the ring holds at most {cap} circulating HDVs at "
                f"{scenario_for(mode).min_spacing:g} m spacing, got {hdvs}"
            )
    if merge_rate_veh_h is not None and not 0.0 <= merge_rate_veh_h <= 3600.0:
        raise ValueError(
            f"merge_rate_veh_h must be in 0..3600 veh/h per entrance, got {merge_rate_veh_h}"
        )
    if merge_rate_veh_h is not None and route_file:
        raise ValueError(
            "merge_rate_veh_h and route_file exclude each other: the rate is "
            "written into a route file of its own"
        )
    if not (math.isfinite(emergency_rate_veh_h) and 0.0 <= emergency_rate_veh_h <= 3600.0):
        raise ValueError(
            "emergency_rate_veh_h (--emergency-rate) must be in 0..3600 veh/h per entrance, "
            f"got {emergency_rate_veh_h}"
        )
    if emergency_rate_veh_h and route_file:
        raise ValueError(
            "emergency_rate_veh_h and route_file exclude each other: the emergency vehicles "
            "are written into a route file of its own"
        )


def scenario_for(mode: str) -> ScenarioConfig:
    try:
        return MODES[mode]
    except KeyError:
        raise ValueError(f"unknown mode {mode!r} (expected one of: {', '.join(MODES)})") from None


def ring_path(
    geo: RoundaboutGeometry, from_arm: int, to_arm: int, start_on_ring: bool
) -> list[str]:
    """Edge ids from arm ``from_arm``'s entrance (or from its merge node, if ``start_on_ring``) to
    arm ``to_arm``'s outlet, counter-clockwise."""
    edges = [] if start_on_ring else [f"in{from_arm}"]
    edges += ring_edge_ids(geo, from_arm, geo.exits_between(from_arm, to_arm))
    edges.append(f"out{to_arm}")
    return edges


def route_id(from_arm: int, to_arm: int) -> str:
    return f"r_{from_arm}_{to_arm}"


def speed_factor_spec(cfg: ScenarioConfig, geo: RoundaboutGeometry) -> str:
    """SUMO's truncated normal ``normc(mean, dev, min, max)`` of the speed factor that gives the
    paper's HDV desired speeds on edges with ``geo.speed_limit``."""
    mean = cfg.hdv_speed_mean / geo.speed_limit
    lo, hi = mean * (1.0 - cfg.hdv_speed_spread), mean * (1.0 + cfg.hdv_speed_spread)
    return f"normc({mean:.4f},{mean * cfg.hdv_speed_sigma:.4f},{lo:.4f},{hi:.4f})"


def hdv_driver_attributes(driver: str) -> dict[str, str]:
    """The vType attributes of the HDV driver ``driver`` (:data:`HDV_DRIVERS`); a ValueError
    names the known drivers."""
    try:
        return HDV_DRIVERS[driver]
    except KeyError:
        raise ValueError(
            f"unknown HDV driver {driver!r} (expected one of: {', '.join(HDV_DRIVERS)})"
        ) from None


def hdv_vtype_xml(
    cfg: ScenarioConfig, geo: RoundaboutGeometry, idm: IdmConfig, driver: str = "paper"
) -> str:
    """The HDVs' ``<vType>``: SUMO's IDM with :class:`IdmConfig`'s parameters and the mode's
    desired-speed distribution, plus the attributes of the HDV ``driver`` (:data:`HDV_DRIVERS`;
    "paper": none), after the others (the capacity check of :mod:`kdqn_sumo.world.capacity`
    uses it too)."""
    extra = "".join(f' {k}="{v}"' for k, v in hdv_driver_attributes(driver).items())
    return (
        f'<vType id="{HDV_TYPE}" vClass="passenger" length="{VEHICLE_LENGTH}" width="{VEHICLE_WIDTH}" '
        f'carFollowModel="IDM" accel="{idm.a_max}" decel="{idm.comfortable_decel}" '
        f'emergencyDecel="{idm.emergency_decel}" tau="{idm.time_gap}" minGap="{idm.min_gap}" '
        f'delta="{idm.delta}" actionStepLength="{idm.reaction_time}" '
        f'speedFactor="{speed_factor_spec(cfg, geo)}" color="0,0.6,1"{extra}/>'
    )


def emergency_vtype_xml(idm: IdmConfig) -> str:
    """The emergency vehicles' ``<vType>``: SUMO's own (``vClass="emergency"`` with its
    blue-light device), so that SUMO's HDVs react to them as SUMO models it (within
    ``device.bluelight.reactiondist`` ahead of one, a share of them per second stops changing
    lanes; junction foes on its way are made to brake) and the vehicle itself disregards the
    right of way at the yield lines (the device sets its speed mode to 7).

    Chosen, not SUMO's vClass defaults: the paper's 4.7 m x 2.1 m car (the inspector's and the
    MPC's models size every neighbour so; an emergency car such as a police car or an
    emergency doctor's), the HDVs' IDM parameters (SUMO's default Krauss with sigma 0.5 would
    add a random driver), and a speed factor of 1: the edges' limit, 25 m/s in the paper world
    (25 % over the HDVs' 20 m/s mean, so it comes up behind the traffic), the curve cap in the
    physical one. SUMO's 1.5 would be 37.5 m/s round a 24 m ring.
    """
    return (
        f'<vType id="{EMERGENCY_TYPE}" vClass="emergency" length="{VEHICLE_LENGTH}" '
        f'width="{VEHICLE_WIDTH}" carFollowModel="IDM" accel="{idm.a_max}" '
        f'decel="{idm.comfortable_decel}" emergencyDecel="{idm.emergency_decel}" '
        f'tau="{idm.time_gap}" minGap="{idm.min_gap}" delta="{idm.delta}" '
        f'actionStepLength="{idm.reaction_time}" speedFactor="1" color="0,0,1" '
        f'guiShape="emergency">'
        '<param key="has.bluelight.device" value="true"/>'
        f'<param key="device.bluelight.reactiondist" value="{BLUELIGHT_REACTION_M:g}"/>'
        "</vType>"
    )


def _flows(geo: RoundaboutGeometry, prefix: str, vtype: str, rate: float) -> list[str]:
    """One flow per (entrance, other outlet): ``rate`` [veh/s] per entrance split evenly over
    the outlets, random arrivals (``probability`` per second), inserted at full speed."""
    n_dest = geo.n_arms - 1
    return [
        f'    <flow id="{prefix}_{a}_{b}" type="{vtype}" route="{route_id(a, b)}" begin="0" '
        f'end="86400" probability="{rate / n_dest:.6f}" departLane="random" '
        f'departPos="base" departSpeed="max"/>'
        for a in range(geo.n_arms)
        for b in range(geo.n_arms)
        if a != b
    ]


def route_xml(
    cfg: ScenarioConfig,
    geo: RoundaboutGeometry,
    idm: IdmConfig,
    ego_accel: float,
    ego_decel: float,
    driver: str = "paper",
) -> str:
    """The route file of one mode: vehicle types (the HDVs' with ``driver``'s attributes),
    routes and merging flows."""
    who = "" if driver == "paper" else f", HDV driver {driver}"
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f"<!-- kdqn_sumo demand, mode {cfg.mode}{who}: regenerate with `python -m scenarios.generate` -->",
        "<routes>",
        "    " + hdv_vtype_xml(cfg, geo, idm, driver),
        f'    <vType id="{EGO_TYPE}" vClass="passenger" length="{VEHICLE_LENGTH}" width="{VEHICLE_WIDTH}" '
        f'accel="{ego_accel}" decel="{ego_decel}" emergencyDecel="{max(ego_decel, idm.emergency_decel)}" '
        f'minGap="0" speedFactor="1" color="1,0.2,0.2"/>',
    ]
    for a in range(geo.n_arms):
        for b in range(geo.n_arms):
            if a != b:
                lines.append(
                    f'    <route id="{route_id(a, b)}" edges="{" ".join(ring_path(geo, a, b, False))}"/>'
                )
    if cfg.merge_rate > 0.0:
        lines += _flows(geo, "merge", HDV_TYPE, cfg.merge_rate)
    if cfg.emergency_rate > 0.0:  # after the HDVs' flows: their lines stay as they were
        lines.insert(5, "    " + emergency_vtype_xml(idm))  # after the ego's vType
        lines += _flows(geo, "emergency", EMERGENCY_TYPE, cfg.emergency_rate)
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True, slots=True)
class HdvSpawn:
    """One circulating HDV: its route and where on the ring it starts."""

    id: str
    edges: tuple[str, ...]  # its route: the entrance of arm ``arm``, laps, then its outlet
    arm: int  # the ring segment it starts in: from arm ``arm``'s merge to arm ``arm + 1``'s
    lane: int  # ring lane 0 (outer) or 1 (inner)
    offset: float  # [m] distance along that lane from the start of ``ring_m<arm>``
    speed: float  # [m/s] desired speed (on an edge at the paper's limit, geo.speed_limit)


def sample_circulating(
    rng: np.random.Generator,
    cfg: ScenarioConfig,
    geo: RoundaboutGeometry,
    lane_circuit: dict[int, list[float]],
    min_spacing: float,
) -> list[HdvSpawn]:
    """Random circulating HDVs for one episode.

    Each HDV gets a uniform ring lane and a uniform position on that lane's whole circuit, at
    least ``min_spacing`` [m] from the HDVs on the same lane (exactly: gaps of a uniform random
    composition); a desired speed normal around ``hdv_speed_mean`` with ``hdv_speed_sigma``,
    truncated to +-``hdv_speed_spread``; and a uniform outlet, reached after ``extra_laps`` laps.

    Args:
        lane_circuit: for ring lane 0 and 1, the length [m] of each of the ``n_arms`` segments
            (segment i runs from the start of ``ring_m<i>`` to the start of ``ring_m<i+1>``).
    """
    n = geo.n_arms
    mean = cfg.hdv_speed_mean
    lo, hi = mean * (1 - cfg.hdv_speed_spread), mean * (1 + cfg.hdv_speed_spread)
    lanes = rng.integers(2, size=cfg.n_circulating)
    # A lane drawn fuller than it can hold gives its surplus to the other lane (only dense
    # demand reaches this; the draws above are the same either way).
    for lane in (0, 1):
        cap = int(sum(lane_circuit[lane]) // min_spacing)
        surplus = int(np.sum(lanes == lane)) - cap
        if surplus > 0:
            lanes[np.flatnonzero(lanes == lane)[-surplus:]] = 1 - lane
    placed: list[tuple[int, float]] = []  # (lane, offset on the whole circuit)
    for lane in (0, 1):
        m = int(np.sum(lanes == lane))
        circ = float(sum(lane_circuit[lane]))
        if m == 0:
            continue
        free = circ - m * min_spacing
        if free < 0:
            raise ValueError(
                f"{m} HDVs do not fit on ring lane {lane} ({circ:.0f} m) at {min_spacing} m spacing"
            )
        start = float(rng.uniform(0.0, circ))
        cuts = np.sort(rng.uniform(0.0, free, size=m))
        for j, c in enumerate(cuts):
            placed.append((lane, (start + c + j * min_spacing) % circ))
    order = rng.permutation(len(placed))
    spawns = []
    for k, idx in enumerate(order):
        lane, s = placed[idx]
        seg_lengths = lane_circuit[lane]
        arm = 0
        while s >= seg_lengths[arm]:
            s -= seg_lengths[arm]
            arm += 1
        speed = float(np.clip(rng.normal(mean, mean * cfg.hdv_speed_sigma), lo, hi))
        dest = int((arm + 1 + rng.integers(n)) % n)
        laps = ring_edge_ids(geo, arm, n * cfg.extra_laps) if cfg.extra_laps else []
        # ...each lap ending where it began: across the arm, into ring_m<arm> again.
        lap = [f"in{arm}"] + laps + ([f"ring_a{arm}"] if laps else [])
        edges = tuple(lap + ring_path(geo, arm, dest, start_on_ring=True))
        spawns.append(HdvSpawn(f"hdv{k}", edges, arm, lane, float(s), speed))
    return spawns


def start_speeds(
    spawns: list[HdvSpawn],
    lane_circuit: dict[int, list[float]],
    desired: list[float],
    idm: IdmConfig,
    length: float = VEHICLE_LENGTH,
) -> list[float]:
    """Each circulating HDV's speed [m/s] at the start: its desired speed where its gap is free,
    less where it is not.

    The rule (:func:`kdqn_sumo.world.idm.start_speed`): the highest speed, at most the HDV's
    ``desired`` speed, from which IDM behind its leader on the same ring lane (the next HDV
    along the lane's circuit, at that leader's own start speed) brakes no harder than the
    comfortable deceleration. A slower leader lowers its follower's speed, so the speeds are
    lowered lane by lane until none changes (a fixed point reached from above: the fastest
    start that meets the rule for every HDV at once). A lone HDV on its lane follows itself
    round the ring.

    Args:
        spawns: the HDVs (:func:`sample_circulating`).
        lane_circuit: for ring lane 0 and 1 the lengths [m] of its segments, as SUMO drives them.
        desired: each HDV's desired speed [m/s] on the ring (SUMO's: speed factor times the
            lane's limit).
        idm: the HDVs' IDM parameters.
        length: [m] a vehicle's length (gaps are bumper to bumper).
    """
    speeds = list(map(float, desired))
    for lane in (0, 1):
        segs = lane_circuit[lane]
        circ = float(sum(segs))
        starts = np.concatenate(([0.0], np.cumsum(segs)[:-1]))
        on = sorted(
            (float(starts[sp.arm] + sp.offset) % circ, k)
            for k, sp in enumerate(spawns)
            if sp.lane == lane
        )
        if not on:
            continue
        # (follower, leader, bumper-to-bumper gap [m]) round the lane's circuit
        links = [
            (k, on[(i + 1) % len(on)][1], (on[(i + 1) % len(on)][0] - s) % circ - length)
            for i, (s, k) in enumerate(on)
        ]
        if len(on) == 1:
            links = [(on[0][1], on[0][1], circ - length)]
        for _ in range(4 * len(on) + 4):  # each pass settles at least one more follower
            changed = False
            for k, lead, gap in links:
                v = min(speeds[k], start_speed(gap, speeds[lead], desired[k], idm))
                if v < speeds[k] - 1e-9:
                    speeds[k], changed = v, True
            if not changed:
                break
    return speeds
