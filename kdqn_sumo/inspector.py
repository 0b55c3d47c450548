"""Action inspector (paper Sec. IV-C, Alg. 1 lines 13-17 and Alg. 2): pure functions, no SUMO.

Once per decision, :func:`inspect` takes the policy's action (and, for K-DQN, its Q-values),
builds the priority list P_t of feasible actions (Alg. 1), predicts the ego's trajectory under
each candidate and every neighbour's within D_safe over T_n steps, and walks P_t as Alg. 2 does:

* no overlap: execute the action;
* overlap with a vehicle ahead in the same lane (lane-keeping actions only): follow it with IDM
  (eq. 18);
* any other overlap (adjacent lane, crossing at a merge or diverge, an HDV behind that could
  not brake for the ego): replace it with the next action of P_t;
* nothing safe: IDM following "until a safe action appears".

While following, the environment calls :func:`idm_follow_command` every SUMO step (0.1 s) for the
ego's acceleration: IDM behind the vehicle ahead on its path, waiting at the yield line of an
entrance for a gap, slowing for a vehicle crossing or joining its path.
:func:`time_to_collision` gives the ``min_ttc_s`` metric, with or without the inspector.

Prediction (vectorised with numpy over vehicles x instants): every vehicle follows a path of at
most four pieces, a straight approach to its merge point, an arc of the ring (the radius easing
from its current one to its lane's: lane changes, entries), a straight exit connection and the
outlet lane. Neighbours keep their speed; those accelerating or braking are also predicted with
that acceleration, slow ones on the ring also speeding up as IDM would (Sec. IV-A); an HDV that
would end up behind the ego in its lane may brake for it with IDM up to MOBIL's b_safe. The ego's
speed moves towards the candidate's target speed with bounded acceleration. Vehicles are oriented
rectangles (4.7 m x 2.1 m); the ego's is expanded by half a width (1.05 m) on each side and half a
length (2.35 m) at each end, as Sec. IV-C says; overlap is a separating-axis test, checked
``substeps`` times per prediction step.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from enum import IntEnum, StrEnum

import numpy as np

from kdqn_sumo.geometry import TWO_PI, RoundaboutGeometry
from kdqn_sumo.idm import IdmConfig, idm_acceleration
from kdqn_sumo.planner import ring_lane_of
from kdqn_sumo.records import Road, VehicleState

HALF_PI = 0.5 * math.pi


class Action(IntEnum):
    """The five discrete actions, in highway-env's order."""

    LANE_LEFT = 0  # towards the inner ring lane / the left lane of an arm
    IDLE = 1
    LANE_RIGHT = 2  # towards the outer ring lane / the right lane of an arm
    FASTER = 3
    SLOWER = 4


N_ACTIONS = len(Action)
IDLE = int(Action.IDLE)
_LANE_SHIFT = {Action.LANE_LEFT: 1, Action.LANE_RIGHT: -1}  # change of the lane index


@dataclass(frozen=True, slots=True)
class InspectorConfig:
    """Parameters of the action inspector. The paper fixes T_n = 8 and the 1.05 m / 2.35 m
    boundary; every other value is ours, with its reason."""

    # [steps] T_n, the prediction horizon (paper: 8 best; 0, 3, 6 swept). 0 = current positions.
    horizon_steps: int = 8
    # [s] length of one prediction step. With T_n = 8 the horizon is 4 s, the usual TTC alarm
    # threshold; steps of one decision period (1 s) would reach 160 m at 20 m/s, a whole lap of
    # the outer lane, and flag every entry.
    prediction_dt: float = 0.5
    # [-] overlap checks per prediction step. 2 (every 0.25 s) keeps a crossing at 20 m/s from
    # passing between two checks (it moves 5 m, the overlap window is ~9 m).
    substeps: int = 2
    # [m] D_safe of Alg. 2: neighbours closer than this are predicted. A circulating HDV at
    # 20 m/s covers 80 m in the 4 s horizon. (Eq. 33 has its own D_safe, PlannerConfig.d_safe.)
    d_safe: float = 80.0
    # [m] expansion of the ego's boundary on each side: half the width (paper, Sec. IV-C).
    margin_lateral: float = 1.05
    # [m] expansion of the ego's boundary at each end: half the length (paper, Sec. IV-C).
    margin_longitudinal: float = 2.35
    # [m/s] the grid FASTER / SLOWER step the target speed along (one step each). Must match
    # EnvConfig.target_speeds; its last value is v_max of the priority score.
    target_speeds: tuple[float, ...] = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0)
    # Where (x, y) of a VehicleState is on the car: "front" (the middle of the front bumper, what
    # SUMO's VAR_POSITION gives and sumo_adapter passes on) or "centre".
    position_reference: str = "front"
    # [m/s^2] the ego's acceleration / braking towards its target speed in the prediction; the
    # IDM's a_max and comfortable deceleration (the controller's bounds should be close).
    ego_accel: float = 3.0
    ego_decel: float = 4.5
    # [s] duration of a commanded lane change in the prediction: SUMO's default lane change is
    # instantaneous; 0.3 s keeps the heading during the change finite.
    lane_change_duration: float = 0.3
    # [s] time over which a predicted vehicle eases onto its lane's centre line (after an entry,
    # or when SUMO's lane shape is off the nominal radius).
    lane_convergence_time: float = 1.0
    # The ports as the generated network has them (measured in sumo_net/roundabout.net.xml;
    # test_inspector checks them against it): arm lanes are straight, 2.25 m and 6.25 m off the
    # axis (port_lane_offset); they end / begin this far from the centre along the axis (the
    # junction's edge, SUMO's stop line: at the ring's outer kerb) [m]:
    port_end_distance: float = 27.99
    # [deg] past the arm's axis where an entry joins ring lane 0 (outer) / 1 (inner)
    entry_join_deg: tuple[float, float] = (17.56, 18.63)
    # [deg] before the arm's axis where an exit leaves ring lane 0 / 1
    exit_split_deg: tuple[float, float] = (17.56, 18.63)
    # Priority score of Alg. 1 (lines 13-17): score(a) = alpha_policy q(a) + alpha_lane lane(a)
    # + alpha_speed v*(a) / v_max - alpha_lane_change lc(a); see priority_scores().
    # [-] alpha_1: the policy's preference (normalised Q-value) dominates.
    alpha_policy: float = 1.0
    # [-] alpha_2: ending in the planner's lane (Sec. IV-B) is worth half of the policy's range.
    alpha_lane: float = 0.5
    # [-] alpha_3: efficiency, the target speed over v_max (as r_s = v / v_max of eq. 11).
    alpha_speed: float = 0.3
    # [-] alpha_4: a lane change costs (as r_lc of eq. 11; its weight w3 is 0.2).
    alpha_lane_change: float = 0.2
    # True: the policy's action leads P_t whatever its score, and the inspector changes it only
    # for safety. False: P_t as Alg. 1 writes it, every feasible action by its score, so that the
    # planner's lane can lead; but with Q-values as the score's first term an epsilon-greedy
    # exploratory action then never leads (the Q-argmax outscores it), which takes exploration
    # away from a learner that passes its Q-values. Which one learns better is for a study.
    policy_leads: bool = True
    # True: on an approach, short of a yield line it can still stop at, an unsafe action is not
    # replaced by one that lowers the target speed (SLOWER, or IDLE after a lower target): the
    # ego yields instead, i.e. IDM following up to the line, waiting there for a gap and
    # entering when it is clear (as the HDVs' entry rule, Sec. IV-A). Alg. 2 read literally
    # (False) ratchets the target speed down to 0 m/s metres before the line, where the ego then
    # stands until a gap opens that a start from rest at that distance can use.
    yield_at_line: bool = True
    # [m/s^2] an HDV that would end up behind the ego may brake this hard (IDM, Sec. IV-A) before
    # the ego's action counts as unsafe: MOBIL's b_safe, below the IDM comfortable 4.5 m/s^2.
    follower_max_decel: float = 3.0
    # [m] ...and must keep at least this bumper-to-bumper gap.
    follower_min_gap: float = 1.0
    # [m/s^2] a neighbour accelerating or braking harder than this is predicted twice: at
    # constant speed and with its current acceleration held for accel_hold_time (an HDV braking
    # behind a queue arrives later than its speed says). Both must be clear.
    accel_hypothesis_min: float = 0.5
    # [s] how long the current acceleration is held in that second prediction.
    accel_hold_time: float = 2.0
    # [m/s] desired speed of the HDVs in the prediction (IDM, Sec. IV-A): the paper's mean HDV
    # speed.
    hdv_desired_speed: float = 20.0
    # [m] a yielding ego stops with its front at the end of its approach lane (SUMO's stop line,
    # where HDVs wait); up to this far past it, it still counts as waiting there.
    stop_line_tolerance: float = 1.0
    # [m/s] desired speed of the IDM following mode: the paper's mean HDV speed ("synchronising
    # with traffic flow", Sec. IV-C); capped by the geometry's speed limit.
    follow_desired_speed: float = 20.0
    # [m] neighbours closer than this enter the relative-angle safety margin (eq. 36).
    margin_radius: float = 15.0
    # [s] horizon of the time-to-collision metric (min_ttc_s), sampled every prediction_dt /
    # substeps. Fixed, so that the metric does not change with T_n.
    ttc_horizon_s: float = 5.0
    # IDM parameters (eqs. 18-19): the ego's following mode and the HDVs' predicted braking.
    idm: IdmConfig = field(default_factory=IdmConfig)

    def __post_init__(self) -> None:
        if isinstance(self.idm, dict):
            object.__setattr__(self, "idm", IdmConfig(**self.idm))
        if self.horizon_steps < 0 or int(self.horizon_steps) != self.horizon_steps:
            raise ValueError(
                f"horizon_steps must be a non-negative integer, got {self.horizon_steps}"
            )
        if self.substeps < 1 or int(self.substeps) != self.substeps:
            raise ValueError(f"substeps must be a positive integer, got {self.substeps}")
        object.__setattr__(self, "target_speeds", tuple(float(v) for v in self.target_speeds))
        object.__setattr__(self, "entry_join_deg", tuple(float(v) for v in self.entry_join_deg))
        object.__setattr__(self, "exit_split_deg", tuple(float(v) for v in self.exit_split_deg))
        ts = self.target_speeds
        if not ts or list(ts) != sorted(ts) or ts[0] < 0.0 or ts[-1] <= 0.0:
            raise ValueError(f"target_speeds must be increasing, >= 0 and end > 0, got {ts}")
        if self.position_reference not in ("front", "centre"):
            raise ValueError(
                f"position_reference must be 'front' or 'centre', got {self.position_reference!r}"
            )
        if len(self.entry_join_deg) != 2 or len(self.exit_split_deg) != 2:
            raise ValueError("entry_join_deg and exit_split_deg need one angle per ring lane")
        for name in ("prediction_dt", "d_safe", "port_end_distance", "ego_accel",
                     "ego_decel", "lane_change_duration", "lane_convergence_time",
                     "follow_desired_speed", "ttc_horizon_s",
                     "follower_max_decel", "accel_hypothesis_min", "hdv_desired_speed"):  # fmt: skip
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("margin_lateral", "margin_longitudinal",
                     "follower_min_gap", "margin_radius", "alpha_policy", "alpha_lane",
                     "alpha_speed", "alpha_lane_change", "accel_hold_time",
                     "stop_line_tolerance"):  # fmt: skip
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)}")


_DEFAULT_CFG = InspectorConfig()


class Status(StrEnum):
    """Outcome of the overlap test of one candidate action (Alg. 2 lines 3-10)."""

    SAFE = "safe"  # no overlap within T_n: execute
    LEADER = "leader"  # only overlaps with vehicles ahead in the same lane: follow with IDM
    UNSAFE = "unsafe"  # any other overlap: replace with the next action of P_t


@dataclass(frozen=True, slots=True)
class ActionAssessment:
    """The inspector's view of one candidate action."""

    action: int
    status: Status
    score: float  # priority score of Alg. 1 [-]
    time_to_overlap_s: float  # [s] first predicted overlap that counts, inf if none
    safety_margin: float  # [rad] eq. 36: smallest relative angle to a close neighbour
    conflicts: tuple[str, ...]  # ids of the neighbours that make it LEADER / UNSAFE
    kind: str  # "", "leader", "adjacent", "crossing" or "behind" (the first conflict's)


@dataclass(frozen=True, slots=True)
class InspectorDecision:
    """What :func:`inspect` decided for this decision period."""

    action: int  # the action to execute (IDLE when following)
    follow_idm: bool  # True: drive by idm_follow_command() every step, keep the lane
    overridden: bool  # the executed command differs from the policy's action
    min_ttc_s: float  # [s] time_to_collision() of the scene now, inf if none within 5 s
    safety_margin: float  # [rad] eq. 36 for the executed action (pi/2 when nobody is close)
    reason: str  # short human-readable explanation
    priority: tuple[int, ...]  # P_t, the order in which the actions were tried
    assessments: tuple[ActionAssessment, ...]  # the actions tried, in P_t order


# ---------------------------------------------------------------------------------------------
# Actions, feasibility and the priority list (Alg. 1 lines 13-17)
# ---------------------------------------------------------------------------------------------


def current_lane(ego: VehicleState, geometry: RoundaboutGeometry) -> int:
    """Lane index of a vehicle: the ring lane on the ring (0 outer), the lane index on an arm."""
    if ego.road is Road.RING:
        return ring_lane_of(ego, geometry)
    return ego.lane_index


def lane_after(ego: VehicleState, action: int, geometry: RoundaboutGeometry) -> int:
    """The lane index after ``action`` (an impossible lane change keeps the lane)."""
    lane = current_lane(ego, geometry)
    target = lane + _LANE_SHIFT.get(Action(action), 0)
    return target if target in (0, 1) else lane


def target_speed_after(target_speed: float, action: int, cfg: InspectorConfig) -> float:
    """The target speed [m/s] after ``action``: FASTER / SLOWER move one step along
    ``cfg.target_speeds`` from the grid value nearest ``target_speed``; other actions keep it."""
    shift = {Action.FASTER: 1, Action.SLOWER: -1}.get(Action(action), 0)
    if not shift:
        return float(target_speed)
    grid = cfg.target_speeds
    i = min(range(len(grid)), key=lambda k: (abs(grid[k] - target_speed), k))
    return grid[min(max(i + shift, 0), len(grid) - 1)]


def feasible_actions(ego: VehicleState, geometry: RoundaboutGeometry) -> tuple[int, ...]:
    """A_t of Alg. 1: every action except a lane change towards a lane that does not exist."""
    lane = current_lane(ego, geometry)
    out = []
    for a in Action:
        shift = _LANE_SHIFT.get(a, 0)
        if shift and lane + shift not in (0, 1):
            continue
        out.append(int(a))
    return tuple(out)


def priority_scores(
    ego: VehicleState,
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig,
    *,
    policy_action: int,
    target_speed: float,
    q_values: Sequence[float] | np.ndarray | None = None,
    planner_lane: int | None = None,
) -> dict[int, float]:
    """Priority score of each feasible action (Alg. 1 lines 14-16) [-].

    score(a) = alpha_1 q(a) + alpha_2 1(lane after a = planner lane) + alpha_3 v*(a) / v_max
    - alpha_4 1(a is a lane change), where q(a) is the policy's preference: the Q-values scaled
    to [0, 1] when given, otherwise 1 for the policy's action and 0 for the others.
    """
    feas = feasible_actions(ego, geometry)
    if q_values is not None:
        q = np.asarray(q_values, dtype=float)
        if q.shape != (N_ACTIONS,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q_values must be {N_ACTIONS} finite numbers, got {q_values!r}")
        span = float(q.max() - q.min())
        pref = (q - q.min()) / span if span > 0.0 else np.ones(N_ACTIONS)
    else:
        pref = np.zeros(N_ACTIONS)
        pref[policy_action] = 1.0
    scores = {}
    for a in feas:
        lane_ok = planner_lane is not None and lane_after(ego, a, geometry) == planner_lane
        scores[a] = (
            cfg.alpha_policy * float(pref[a])
            + cfg.alpha_lane * float(lane_ok)
            + cfg.alpha_speed * target_speed_after(target_speed, a, cfg) / cfg.target_speeds[-1]
            - cfg.alpha_lane_change * float(a in _LANE_SHIFT)
        )
    return scores


def priority_list(
    ego: VehicleState,
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig | None = None,
    *,
    policy_action: int,
    target_speed: float,
    q_values: Sequence[float] | np.ndarray | None = None,
    planner_lane: int | None = None,
) -> tuple[int, ...]:
    """P_t of Alg. 1: the feasible actions by priority score (:func:`priority_scores`).

    The score's first term is the policy's preference, so the policy's action leads unless the
    planner's lane, the target speed and the lane-change cost together outweigh it. With
    ``cfg.policy_leads`` the policy's action comes first whatever its score (then the others by
    score). Equal scores keep action order; :func:`inspect` breaks them by the safety margin
    (eq. 36) instead.
    """
    cfg = cfg or _DEFAULT_CFG
    scores = priority_scores(
        ego, geometry, cfg, policy_action=policy_action, target_speed=target_speed,
        q_values=q_values, planner_lane=planner_lane,
    )  # fmt: skip
    if not cfg.policy_leads:
        return tuple(sorted(scores, key=lambda a: (-scores[a], a)))
    rest = sorted((a for a in scores if a != policy_action), key=lambda a: (-scores[a], a))
    return (policy_action, *rest)


# ---------------------------------------------------------------------------------------------
# Paths and trajectories
# ---------------------------------------------------------------------------------------------

_NO_LANE = -1  # lane code of junction pieces: never "the same lane" as anything


def _code_ring(lane: int) -> int:
    return 100 + lane


def _code_approach(arm: int, lane: int) -> int:
    return 200 + 10 * arm + lane


def _code_outlet(arm: int | None, lane: int) -> int:
    return _NO_LANE if arm is None else 300 + 10 * arm + lane


def port_lane_offset(geometry: RoundaboutGeometry, lane_index: int) -> float:
    """Lateral offset [m] of an arm lane's centre line from the arm's axis, as in the generated
    network (:meth:`RoundaboutGeometry.arm_lane_offset`: lane 1 next to the splitter island,
    lane 0 outside it)."""
    return geometry.arm_lane_offset(lane_index)


_PATH_FIELDS = (
    "ax", "ay", "aux", "auy", "aL", "a_code",
    "th0", "r0", "r1", "s_tr", "b_lt", "bL", "b_code",
    "cx", "cy", "cux", "cuy", "cL",
    "dx", "dy", "dux", "duy", "d_code",
)  # fmt: skip
# A: straight (x, y, unit direction, length, lane code). B: ring arc from polar (th0, r0), the
# radius easing to r1 over the first s_tr metres (b_lt of them along the ring), length bL. C:
# straight exit connection. D: the outlet lane, straight and unbounded.


def _transition(r0: float, r1: float, length: float) -> tuple[float, float]:
    """(path length, length along the ring) [m] of a radius change r0 -> r1 over ``length``
    metres of path (at least the radial distance)."""
    dr = abs(r1 - r0)
    s_tr = max(length, dr + 0.5)
    return s_tr, math.sqrt(s_tr * s_tr - dr * dr)


def _ring_arc_end(r0: float, r1: float, s_tr: float, lt: float, dtheta: float) -> float:
    """Arc length [m] along a ring piece at which its polar angle has advanced by ``dtheta``.

    Inverse of the angle law of :func:`_evaluate`: over the transition (fraction f of s_tr) the
    angle is lt f / (r0 + (r1 - r0) f / 2); after it, it grows by 1 / r1 per metre.
    """
    th_tr = lt / (0.5 * (r0 + r1))
    if dtheta <= th_tr:
        return s_tr * dtheta * r0 / (lt - 0.5 * dtheta * (r1 - r0))
    return s_tr + (dtheta - th_tr) * r1


@dataclass(frozen=True, slots=True)
class _Geo:
    """Per-geometry constants of the ports used by :func:`_path` (computed once)."""

    radius: tuple[float, float]  # [m] by ring lane
    lane_end: tuple[tuple[tuple[float, float], tuple[float, float]], ...]  # [m] by arm, lane
    entry: tuple[tuple[tuple[float, float, float, float], ...], ...]  # th0, r0, s_tr, lt
    split: tuple[tuple[float, float], ...]  # [rad] by arm, lane: where exits leave the ring
    outlet_start: tuple[tuple[tuple[float, float], tuple[float, float]], ...]  # [m]
    axis: tuple[tuple[float, float], ...]  # unit vector of each arm's axis, outwards


@functools.lru_cache(maxsize=16)
def _geo(
    geometry: RoundaboutGeometry,
    port_end: float,
    entry_join_deg: tuple[float, float],
    exit_split_deg: tuple[float, float],
) -> _Geo:
    arms = range(geometry.n_arms)
    axis = tuple((math.cos(geometry.arm_angle(a)), math.sin(geometry.arm_angle(a))) for a in arms)
    radius = (geometry.lane_radius(0), geometry.lane_radius(1))

    def port_point(arm: int, lane: int, side: float) -> tuple[float, float]:
        ux, uy = axis[arm]
        off = side * port_lane_offset(geometry, lane)  # side +1: counter-clockwise (entrance)
        return (port_end * ux - off * uy, port_end * uy + off * ux)

    def entry(arm: int, lane: int) -> tuple[float, float, float, float]:
        x, y = port_point(arm, lane, 1.0)
        th0, r0 = math.atan2(y, x), math.hypot(x, y)
        join = geometry.arm_angle(arm) + math.radians(entry_join_deg[lane])
        lt = ((join - th0) % TWO_PI) * 0.5 * (r0 + radius[lane])
        s_tr = math.hypot(lt, r0 - radius[lane])
        return (th0, r0, s_tr, lt)

    return _Geo(
        radius=radius,
        lane_end=tuple((port_point(a, 0, 1.0), port_point(a, 1, 1.0)) for a in arms),
        entry=tuple((entry(a, 0), entry(a, 1)) for a in arms),
        split=tuple(
            tuple(geometry.arm_angle(a) - math.radians(exit_split_deg[ln]) for ln in (0, 1))
            for a in arms
        ),
        outlet_start=tuple((port_point(a, 0, -1.0), port_point(a, 1, -1.0)) for a in arms),
        axis=axis,
    )


_ZEROS_CD = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, float(_NO_LANE))


def _centre(v: VehicleState, cfg: InspectorConfig) -> tuple[float, float]:
    """Centre of a vehicle's rectangle [m] (its (x, y) may be the front bumper's middle)."""
    if cfg.position_reference == "front":
        h = 0.5 * v.length
        return (v.x - h * math.cos(v.heading), v.y - h * math.sin(v.heading))
    return (v.x, v.y)


def _path(
    v: VehicleState,
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig,
    *,
    lane_shift: int = 0,
    exit_arm: int | None = None,
) -> tuple[float, ...]:
    """The path parameters of a vehicle's centre (see ``_PATH_FIELDS``), with an optional lane
    change (SUMO's are instantaneous: the path jumps sideways to the other lane).

    * approach: straight to the end of its lane, then the entry connection into the ring lane of
      the same index (the radius easing onto it, joining at ``entry_join_deg``);
    * ring (the entry and through junction lanes included): from where it is, easing onto its
      lane's radius; with a known exit, until ``exit_split_deg`` before the exit's axis, then a
      straight connection to the start of the outlet lane of the same index, then that lane;
    * outlet (the exit junction lanes included): straight along its heading.
    """
    g = _geo(geometry, cfg.port_end_distance, cfg.entry_join_deg, cfg.exit_split_deg)
    inf = math.inf
    ch, sh = math.cos(v.heading), math.sin(v.heading)
    lane0 = current_lane(v, geometry)
    lane = min(max(lane0 + lane_shift, 0), 1)
    side = geometry.lane_width * (lane - lane0)
    x, y = _centre(v, cfg)
    if v.road is Road.OUTLET or (v.road is Road.APPROACH and v.arm is None):
        code = _code_outlet(v.arm, lane) if v.road is Road.OUTLET else _NO_LANE
        px, py = x - sh * side, y + ch * side
        return (px, py, ch, sh, inf, code, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0, _NO_LANE, *_ZEROS_CD)

    r1 = g.radius[lane]
    if v.road is Road.APPROACH:
        assert v.arm is not None
        px, py = x - sh * side, y + ch * side
        ex, ey = g.lane_end[v.arm][lane]
        dx, dy = ex - px, ey - py
        dist = math.hypot(dx, dy)
        if dist > 0.5 and dx * ch + dy * sh > 0.0:
            a_piece = (px, py, dx / dist, dy / dist, dist, _code_approach(v.arm, lane))
            th0, r0, s_tr, lt = g.entry[v.arm][lane]
        else:  # at or past the end of its lane: continue as on the entry connection
            a_piece = (px, py, ch, sh, 0.0, _NO_LANE)
            th0, r0 = math.atan2(py, px), math.hypot(px, py)
            s_tr, lt = _transition(r0, r1, v.speed * cfg.lane_convergence_time)
    else:  # ring
        a_piece = (x, y, ch, sh, 0.0, _NO_LANE)
        th0, r0 = math.atan2(y, x), math.hypot(x, y)
        t_tr = cfg.lane_change_duration if lane != lane0 else cfg.lane_convergence_time
        s_tr, lt = _transition(r0, r1, max(v.speed * t_tr, 1.0))

    if exit_arm is None:
        return (*a_piece, th0, r0, r1, s_tr, lt, inf, _code_ring(lane), *_ZEROS_CD)

    dtheta = (g.split[exit_arm][lane] - th0) % TWO_PI
    if dtheta > TWO_PI - 0.35:
        dtheta = 0.0  # (20 deg) just past the point where its exit leaves the ring: exiting now
    b_len = _ring_arc_end(r0, r1, s_tr, lt, dtheta)
    f = min(b_len / s_tr, 1.0)
    r_end = r0 + (r1 - r0) * f
    th_end = th0 + dtheta
    cx, cy = r_end * math.cos(th_end), r_end * math.sin(th_end)
    tx, ty = g.outlet_start[exit_arm][lane]
    ux, uy = g.axis[exit_arm]
    c_len = max(math.hypot(tx - cx, ty - cy), 1e-6)
    return (
        *a_piece,
        *(th0, r0, r1, s_tr, lt, b_len, _code_ring(lane)),
        *(cx, cy, (tx - cx) / c_len, (ty - cy) / c_len, c_len),
        *(tx, ty, ux, uy, _code_outlet(exit_arm, lane)),
    )


_COL = {name: i for i, name in enumerate(_PATH_FIELDS)}
_CPLX_X = [_COL[n] for n in ("ax", "aux", "cx", "cux", "dx", "dux")]
_CPLX_Y = [_COL[n] for n in ("ay", "auy", "cy", "cuy", "dy", "duy")]


@dataclass(frozen=True, slots=True)
class _Paths:
    """Path parameters of R vehicles: ``p[r, _COL[name]]`` for each field of ``_PATH_FIELDS``."""

    p: np.ndarray  # (R, len(_PATH_FIELDS))

    @classmethod
    def of(cls, rows: Sequence[tuple[float, ...]]) -> _Paths:
        return cls(np.array(rows, dtype=float).reshape(len(rows), len(_PATH_FIELDS)))


def _evaluate(paths: _Paths, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pose on each path at arc lengths ``s`` (R, K).

    Returns:
        position ``x + i y`` [m] (complex), heading as a unit complex number, lane code; each
        (R, K). Pieces are taken in order A (straight), B (ring arc), C (straight), D (straight,
        unbounded).
    """
    p = paths.p

    def col(name: str) -> np.ndarray:
        return p[:, _COL[name], None]  # (R, 1)

    # The six complex columns (A, C, D start points and directions) in two numpy calls.
    xy = p[:, _CPLX_X] + 1j * p[:, _CPLX_Y]  # (R, 6)
    za, ua, zc, uc, zd, ud = (xy[:, i, None] for i in range(6))
    a_len, b_len, c_len = col("aL"), col("bL"), col("cL")
    r0, r1, s_tr, lt = col("r0"), col("r1"), col("s_tr"), col("b_lt")
    in_a = s < a_len
    rem = s - a_len  # -inf where A is unbounded
    in_b = (rem < b_len) & ~in_a
    sb = np.minimum(np.maximum(rem, 0.0), b_len)  # np.clip, without its Python wrapper
    in_tr = sb < s_tr
    frac = np.minimum(sb / s_tr, 1.0)
    dr = r1 - r0
    th = col("th0") + np.where(
        in_tr, lt * frac / (r0 + 0.5 * dr * frac), lt / (0.5 * (r0 + r1)) + (sb - s_tr) / r1
    )
    e = np.exp(1j * th)
    k = dr / lt  # radial over tangential progress in the transition: heading turned by -atan(k)
    tilt = (1.0 - 1j * k) / np.sqrt(1.0 + k * k)
    z_b = (r0 + dr * frac) * e
    u_b = 1j * e * np.where(in_tr, tilt, 1.0)
    rem2 = rem - b_len
    in_c = (rem2 < c_len) & ~in_a & ~in_b
    z = np.where(
        in_a,
        za + ua * np.minimum(s, a_len),
        np.where(
            in_b,
            z_b,
            np.where(
                in_c,
                zc + uc * np.minimum(np.maximum(rem2, 0.0), c_len),
                zd + ud * np.maximum(rem2 - c_len, 0.0),
            ),
        ),
    )
    u = np.where(in_a, ua, np.where(in_b, u_b, np.where(in_c, uc, ud)))
    code = np.where(
        in_a, col("a_code"), np.where(in_b, col("b_code"), np.where(in_c, -1.0, col("d_code")))
    )
    return z, u, code


def _speed_profile(
    v0: float | np.ndarray,
    v_target: np.ndarray,
    accel: np.ndarray,
    decel: np.ndarray,
    t: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Distance [m] and speed [m/s] at times ``t`` (K,) of R profiles that start at ``v0``
    (scalar or (R,)) and move towards ``v_target`` (R,) with acceleration ``accel`` or braking
    ``decel`` (R,), > 0, then hold it. Shapes (R, K)."""
    vt = v_target[:, None]
    v0 = (
        np.asarray(v0, dtype=float)
        if isinstance(v0, np.ndarray)
        else np.full(v_target.shape, v0, dtype=float)  # (np.broadcast_to costs 5-10x more)
    )[:, None]
    up = vt >= v0
    rate = np.where(up, accel[:, None], decel[:, None])
    a = np.where(up, rate, -rate)
    t_reach = np.abs(vt - v0) / rate
    tt = np.minimum(t[None, :], t_reach)
    s = v0 * tt + 0.5 * a * tt * tt + vt * (t[None, :] - tt)
    return s, v0 + a * tt


def _overlaps(
    ze: np.ndarray, ue: np.ndarray, e_half: tuple[float, float],
    zn: np.ndarray, un: np.ndarray, n_half: tuple[np.ndarray, np.ndarray],
    e_core: tuple[float, float] | None = None,
    core_from: int = 0,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Separating-axis test of ego rectangles (A, K) against neighbour rectangles (N, K).

    Args:
        ze, ue: ego centres (complex, [m]) and unit headings, (A, K).
        e_half: the ego's (half length, half width) [m], margins included.
        zn, un: the neighbours', (N, K).
        n_half: the neighbours' (half length, half width) [m], arrays of shape (N, 1).
        e_core: a second, smaller ego rectangle (the bare car) to test as well, or ``None``.
        core_from: test ``e_core`` only for the ego rows from this one on.

    Returns:
        overlap (A, N, K) bool, the same for ``e_core`` (rows ``core_from:``, or ``None``),
        and the neighbour's
        position in the ego's frame: longitudinal, lateral [m] and the centre distance [m].
    """
    d = zn[None] - ze[:, None]  # (A, N, K)
    ce = np.conj(ue)[:, None]
    rel = d * ce  # in the ego's frame
    lon, lat = rel.real, rel.imag
    rot = un[None] * ce  # relative heading
    cr, sr = np.abs(rot.real), np.abs(rot.imag)
    reln = d * np.conj(un)[None]  # in the neighbour's frame
    p_fe, p_ne = np.abs(lon), np.abs(lat)
    p_fn, p_nn = np.abs(reln.real), np.abs(reln.imag)
    hl_n, hw_n = n_half[0][None], n_half[1][None]
    r_fe, r_ne = hl_n * cr + hw_n * sr, hl_n * sr + hw_n * cr

    def overlap(half: tuple[float, float], r: slice) -> np.ndarray:
        hl_e, hw_e = half
        sep = p_fe[r] > hl_e + r_fe[r]
        sep |= p_ne[r] > hw_e + r_ne[r]
        sep |= p_fn[r] > hl_n + hl_e * cr[r] + hw_e * sr[r]
        sep |= p_nn[r] > hw_n + hl_e * sr[r] + hw_e * cr[r]
        return ~sep

    core = overlap(e_core, slice(core_from, None)) if e_core is not None else None
    return overlap(e_half, slice(None)), core, lon, lat, np.abs(d)


@dataclass(frozen=True, slots=True)
class _Scene:
    """Predicted ego candidates (A rows) against neighbours (N rows) at K instants."""

    t: np.ndarray  # (K,) [s]
    s_ego: np.ndarray  # (A, K) [m] arc length along each ego path
    v_ego: np.ndarray  # (A, K) [m/s]
    v_nb: np.ndarray  # (N, K) [m/s]
    ego_code: np.ndarray  # (A, K)
    nb_code: np.ndarray  # (N, K)
    overlap: np.ndarray  # (A, N, K), the ego's expanded boundary
    core: np.ndarray | None  # (A - core_from, N, K), the bare cars (when asked for)
    core_from: int  # first ego row of ``core``
    lon: np.ndarray  # (A, N, K)
    lat: np.ndarray  # (A, N, K)
    dist: np.ndarray  # (A, N, K)
    tail: np.ndarray  # (A, N) an HDV still closing on the ego from behind at the horizon's end
    #                   would have to brake harder than follower_max_decel (see _tail_risk)


def _tail_risk(
    ego_code: np.ndarray, nb_code: np.ndarray, v_ego: np.ndarray, v_nb: np.ndarray,
    lon: np.ndarray, dist: np.ndarray, half_len: np.ndarray, cfg: InspectorConfig,
) -> np.ndarray:  # fmt: skip
    """(A, N) bool: at the last instant the neighbour is behind the ego in its lane, faster,
    and would need more than ``follower_max_decel`` to match the ego's speed before the gap
    shrinks below ``follower_min_gap`` (dv^2 / 2 gap). This carries the check of a merge in
    front of a faster HDV past the end of a short horizon. Nothing with T_n = 0."""
    if lon.shape[-1] < 2:
        return np.zeros(lon.shape[:2], dtype=bool)
    same = (ego_code[:, None, -1] == nb_code[None, :, -1]) & (ego_code[:, None, -1] >= 0)
    dv = v_nb[None, :, -1] - v_ego[:, None, -1]
    gap = dist[:, :, -1] - half_len[None, :] - cfg.follower_min_gap
    need = dv * dv / (2.0 * np.maximum(gap, 0.1))
    return same & (lon[:, :, -1] < 0.0) & (dv > 0.0) & (need > cfg.follower_max_decel)


def _sample_times(cfg: InspectorConfig, with_ttc: bool = False) -> np.ndarray:
    """Prediction instants [s]: every prediction_dt / substeps over T_n steps (and, with
    ``with_ttc``, at least over the time-to-collision horizon)."""
    step = cfg.prediction_dt / cfg.substeps
    n = cfg.horizon_steps * cfg.substeps
    if with_ttc:
        n = max(n, math.ceil(cfg.ttc_horizon_s / step - 1e-9))
    return np.arange(n + 1, dtype=float) * step


def _head(scene: _Scene, n_ego: int, k: int, half_len: np.ndarray, cfg: InspectorConfig) -> _Scene:
    """The first ``n_ego`` ego rows and ``k`` instants of a scene (views, without ``core``);
    ``half_len`` (N,) is the ego's plus each neighbour's half length [m]."""
    e, c, ve, vn = (
        scene.ego_code[:n_ego, :k],
        scene.nb_code[:, :k],
        scene.v_ego[:n_ego, :k],
        scene.v_nb[:, :k],
    )
    lon, dist = scene.lon[:n_ego, :, :k], scene.dist[:n_ego, :, :k]
    return _Scene(
        scene.t[:k], scene.s_ego[:n_ego, :k], ve, vn, e, c, scene.overlap[:n_ego, :, :k], None, 0,
        lon, scene.lat[:n_ego, :, :k], dist, _tail_risk(e, c, ve, vn, lon, dist, half_len, cfg),
    )  # fmt: skip


def _first_contact(scene: _Scene, row: int, n_nb: int) -> float:
    """First instant [s] at which ego row ``row``'s bare rectangle touches one of the first
    ``n_nb`` neighbour rows (inf if never)."""
    assert scene.core is not None
    hit = scene.core[row - scene.core_from, :n_nb].any(axis=0)
    return float(scene.t[np.argmax(hit)]) if hit.any() else math.inf


def _hypotheses(
    nbs: Sequence[VehicleState], geometry: RoundaboutGeometry, cfg: InspectorConfig
) -> list[tuple[VehicleState, float, float]]:
    """Predicted futures of the neighbours: (vehicle, acceleration [m/s^2], final speed [m/s]).

    Every neighbour at constant speed. One that accelerates or brakes noticeably also with its
    current acceleration, held for ``accel_hold_time``. One on the ring slower than
    ``hdv_desired_speed`` also speeding up to it as IDM would on a free road (Sec. IV-A): a
    queue dissolving, an HDV accelerating out of an entry. All of them must be clear.
    """
    cap = geometry.speed_limit
    out = [(n, 0.0, max(n.speed, 0.0)) for n in nbs]
    for n in nbs:
        v = max(n.speed, 0.0)
        if abs(n.accel) >= cfg.accel_hypothesis_min:
            out.append((n, n.accel, min(max(v + n.accel * cfg.accel_hold_time, 0.0), max(cap, v))))
        v_d = min(cfg.hdv_desired_speed, cap)
        if n.road is Road.RING and v < v_d - 1.0:
            a_up = idm_acceleration(v, v_d, None, None, cfg.idm)
            if a_up >= cfg.accel_hypothesis_min and n.accel < a_up - cfg.accel_hypothesis_min:
                out.append((n, a_up, v_d))
    return out


def _predict(
    ego: VehicleState,
    ego_rows: Sequence[tuple[float, ...]],
    ego_targets: Sequence[float],
    hyps: Sequence[tuple[VehicleState, float, float]],
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig,
    t: np.ndarray,
    e_half: tuple[float, float],
    ego_rates: tuple[np.ndarray, np.ndarray] | None = None,
    core_from: int | None = None,
    rows: dict[str, tuple[float, ...]] | None = None,
) -> _Scene:
    """Sample every ego candidate (A rows) and every neighbour hypothesis (N rows, see
    :func:`_hypotheses`) at times ``t`` and test overlaps.

    ``ego_rates`` are the (acceleration, braking) [m/s^2] of each ego row, > 0; default the
    config's ``ego_accel`` / ``ego_decel``. ``core_from`` also tests the bare ego rectangle, for
    the ego rows from that one on.
    ``rows`` caches the neighbours' paths by id across calls on one scene.
    """
    n_a = len(ego_rows)
    nbs = [n for n, _, _ in hyps]
    rows = {} if rows is None else rows
    for n in nbs:
        if n.id not in rows:
            rows[n.id] = _path(n, geometry, cfg, exit_arm=n.exit_arm)
    paths = _Paths.of([*ego_rows, *(rows[n.id] for n in nbs)])
    if ego_rates is None:
        ego_rates = (np.full(n_a, cfg.ego_accel), np.full(n_a, cfg.ego_decel))
    s_e, v_e = _speed_profile(
        max(ego.speed, 0.0), np.asarray(ego_targets, dtype=float), *ego_rates, t
    )
    v0 = np.array([max(n.speed, 0.0) for n in nbs], dtype=float)
    acc = np.array([a for _, a, _ in hyps], dtype=float)
    v_end = np.array([v for _, _, v in hyps], dtype=float)
    rate = np.maximum(np.abs(acc), 1e-6)
    s_n, v_n = _speed_profile(v0, v_end, rate, rate, t)
    z, u, code = _evaluate(paths, np.concatenate([s_e, s_n], axis=0))
    n_half = (
        np.array([0.5 * n.length for n in nbs], dtype=float).reshape(-1, 1),
        np.array([0.5 * n.width for n in nbs], dtype=float).reshape(-1, 1),
    )
    e_core = None if core_from is None else (0.5 * ego.length, 0.5 * ego.width)
    overlap, core_ov, lon, lat, dist = _overlaps(
        z[:n_a], u[:n_a], e_half, z[n_a:], u[n_a:], n_half, e_core, core_from or 0
    )
    half_len = 0.5 * (ego.length + n_half[0][:, 0] * 2.0)
    tail = _tail_risk(code[:n_a], code[n_a:], v_e, v_n, lon, dist, half_len, cfg)
    return _Scene(
        t, s_e, v_e, v_n, code[:n_a], code[n_a:], overlap, core_ov, core_from or 0, lon, lat, dist,
        tail,
    )  # fmt: skip


def _follower_brakes_in_time(
    scene: _Scene,
    a: int,
    j: int,
    nb: VehicleState,
    ego: VehicleState,
    follower: np.ndarray,
    cfg: InspectorConfig,
) -> bool:
    """Whether HDV row ``j``, behind the ego in its lane at the instants ``follower`` (K,), can
    keep clear of ego candidate ``a`` by braking with IDM (eq. 18, the HDV rule of Sec. IV-A)
    no harder than ``follower_max_decel`` and keep ``follower_min_gap`` (MOBIL's safety
    criterion).

    The HDV is integrated along the sampled instants: while behind the ego, IDM towards the
    row's final speed with the ego as leader; otherwise the row's own speed profile (recovering
    it by free-road IDM after braking).
    """
    t = scene.t
    gap0 = scene.dist[a, j] - 0.5 * (ego.length + nb.length)  # (K,) as the row predicts
    v_ego, v_row = scene.v_ego[a], scene.v_nb[j]
    v_des = max(float(v_row[-1]), 0.1)
    v, lag = float(v_row[0]), 0.0  # speed, and metres behind the row's prediction
    for k in range(len(t)):
        gap = float(gap0[k]) + lag
        if k + 1 < len(t):
            h = float(t[k + 1] - t[k])
            acc = (float(v_row[k + 1]) - float(v_row[k])) / h
        else:
            h, acc = 0.0, 0.0
        if follower[k]:
            if gap < cfg.follower_min_gap:
                return False
            acc = idm_acceleration(v, v_des, gap, float(v_ego[k]), cfg.idm)
            if acc < -cfg.follower_max_decel:
                return False
        elif v < float(v_row[k]) - 1e-6:
            acc = idm_acceleration(v, max(float(v_row[k]), 0.1), None, None, cfg.idm)
        if h > 0.0:
            v_next = max(v + acc * h, 0.0)
            lag += 0.5 * (float(v_row[k]) + float(v_row[k + 1])) * h - 0.5 * (v + v_next) * h
            v = v_next
    # Still closing at the end: could it match the ego's speed in the remaining gap?
    dv = v - float(v_ego[-1])
    if follower[-1] and dv > 0.0:
        gap = float(gap0[-1]) + lag - cfg.follower_min_gap
        return dv * dv / (2.0 * max(gap, 0.1)) <= cfg.follower_max_decel
    return True


@dataclass(frozen=True, slots=True)
class _PairResult:
    status: Status
    first_k: int  # first instant of the conflict that counts (-1 if none)
    kind: str


def _classify_pair(
    scene: _Scene,
    a: int,
    j: int,
    nb: VehicleState,
    ego: VehicleState,
    lane_keeping: bool,
    cfg: InspectorConfig,
) -> _PairResult:
    """Alg. 2 lines 4-9 for one candidate and one neighbour, decided at their first overlap.

    * first overlap with the neighbour behind the ego in the ego's lane: SAFE if that HDV can
      brake for the ego (:func:`_follower_brakes_in_time`; its later overlaps are then artefacts
      of the constant-speed prediction driving it through the ego), else UNSAFE ("behind");
    * ahead in the same lane: LEADER for a lane-keeping action, else UNSAFE ("adjacent": the
      ego changed into its lane);
    * otherwise UNSAFE: "adjacent" (the other ring lane, or a lane change) or "crossing"
      (merge or diverge);
    * no overlap: SAFE, unless an HDV behind is still closing too fast at the horizon's end
      (``_Scene.tail``): UNSAFE ("behind").
    """
    ov = scene.overlap[a, j]
    if not ov.any():
        if scene.tail[a, j]:
            return _PairResult(Status.UNSAFE, len(scene.t) - 1, "behind")
        return _PairResult(Status.SAFE, -1, "")
    same = (scene.ego_code[a] == scene.nb_code[j]) & (scene.ego_code[a] >= 0)
    ahead = scene.lon[a, j] > 0.0
    k = int(np.argmax(ov))
    if same[k] and not ahead[k]:
        if _follower_brakes_in_time(scene, a, j, nb, ego, same & ~ahead, cfg):
            return _PairResult(Status.SAFE, -1, "")
        return _PairResult(Status.UNSAFE, k, "behind")
    if same[k]:
        if lane_keeping:
            return _PairResult(Status.LEADER, k, "leader")
        return _PairResult(Status.UNSAFE, k, "adjacent")
    both_ring = 100 <= scene.ego_code[a, k] < 200 and 100 <= scene.nb_code[j, k] < 200
    kind = "adjacent" if (both_ring or not lane_keeping) else "crossing"
    return _PairResult(Status.UNSAFE, k, kind)


def _angle_margin(scene: _Scene, a: int, radius: float) -> float:
    """Safety margin of eq. 36 for candidate ``a`` [rad]: the smallest angle between the ego's
    heading axis and the line of sight to a neighbour closer than ``radius``, over the horizon.

    Folded to [0, pi/2]: a vehicle dead ahead or behind gives 0 (paths can meet), one abeam
    pi/2 (parallel paths). pi/2 when no neighbour comes that close.
    """
    near = scene.dist[a] < radius
    if not near.any():
        return HALF_PI
    ang = np.abs(np.arctan2(scene.lat[a][near], scene.lon[a][near]))
    return float(np.min(np.minimum(ang, math.pi - ang)))


def _ego_row(
    ego: VehicleState, action: int, geometry: RoundaboutGeometry, cfg: InspectorConfig
) -> tuple[float, ...]:
    shift = lane_after(ego, action, geometry) - current_lane(ego, geometry)
    return _path(ego, geometry, cfg, lane_shift=shift, exit_arm=ego.exit_arm)


def _ego_half(ego: VehicleState, cfg: InspectorConfig) -> tuple[float, float]:
    return (0.5 * ego.length + cfg.margin_longitudinal, 0.5 * ego.width + cfg.margin_lateral)


def _near(
    ego: VehicleState, neighbours: Iterable[VehicleState], radius: float
) -> list[VehicleState]:
    return [n for n in neighbours if n.id != ego.id and ego.distance_to(n) <= radius]


# ---------------------------------------------------------------------------------------------
# Public entry points
# ---------------------------------------------------------------------------------------------


def inspect(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig | None = None,
    *,
    policy_action: int,
    target_speed: float,
    q_values: Sequence[float] | np.ndarray | None = None,
    planner_lane: int | None = None,
) -> InspectorDecision:
    """The action inspector, once per decision (Alg. 1 lines 13-17, Alg. 2, eq. 36).

    Every feasible action is predicted over T_n steps against every neighbour within D_safe
    and classified (:class:`Status`); P_t (:func:`priority_list`, equal scores ordered by the
    safety margin of eq. 36: later first overlap, then wider relative angle) is walked as
    Alg. 2 does: the first SAFE action is executed; a LEADER action (it only closes on a vehicle
    ahead in its lane) switches to IDM following; UNSAFE actions are replaced by the next one;
    when none is left, IDM following.

    Args:
        ego: the ego vehicle; ``exit_arm`` (its target outlet) should be set so that its exit is
            predicted, and ``arm`` while it is on an approach.
        neighbours: the other vehicles (those farther than ``cfg.d_safe`` are ignored); their
            ``accel`` is used (see ``InspectorConfig.accel_hypothesis_min``).
        geometry: the roundabout.
        cfg: inspector parameters (T_n is ``cfg.horizon_steps``, the step ``cfg.prediction_dt``).
        policy_action: the action the policy chose (0..4, highway-env order).
        target_speed: the environment's current target speed [m/s], which FASTER / SLOWER move
            along ``cfg.target_speeds`` and IDLE keeps (keep it unchanged through periods of
            IDM following: a SAFE verdict then means resuming it is safe).
        q_values: the policy's Q-values, shape (5,), to order the other actions (optional).
        planner_lane: the route planner's lane (:func:`kdqn_sumo.planner.preferred_lane`),
            rewarded by the priority score; ``None`` for no preference.

    Returns:
        The decision: the action to execute or IDM following, whether the policy's action was
        overridden, the scene's minimum TTC and the safety margin of the executed action.
    """
    cfg = cfg or _DEFAULT_CFG
    policy_action = int(policy_action)
    if not 0 <= policy_action < N_ACTIONS:
        raise ValueError(f"policy_action must be in 0..{N_ACTIONS - 1}, got {policy_action}")
    nbs = _near(ego, neighbours, cfg.d_safe)
    scores = priority_scores(
        ego, geometry, cfg, policy_action=policy_action, target_speed=target_speed,
        q_values=q_values, planner_lane=planner_lane,
    )  # fmt: skip
    candidates = [policy_action, *(a for a in scores if a != policy_action)]
    scores.setdefault(policy_action, -math.inf)  # an impossible lane change: scored last

    hyps = _hypotheses(nbs, geometry, cfg)
    scene, min_ttc = None, math.inf
    if hyps:
        # One prediction for all candidates plus the constant-speed row of time_to_collision().
        t = _sample_times(cfg, with_ttc=True)
        scene = _predict(
            ego,
            [*(_ego_row(ego, a, geometry, cfg) for a in candidates), _ego_row(ego, IDLE, geometry, cfg)],
            [*(target_speed_after(target_speed, a, cfg) for a in candidates), max(ego.speed, 0.0)],
            hyps, geometry, cfg, t, _ego_half(ego, cfg), core_from=len(candidates),
        )  # fmt: skip
        min_ttc = _first_contact(scene, len(candidates), len(nbs))
        half_len = np.array([0.5 * (ego.length + n.length) for n, _, _ in hyps])
        scene = _head(scene, len(candidates), cfg.horizon_steps * cfg.substeps + 1, half_len, cfg)
    # P_t: equal scores are ordered by the safety margin of eq. 36, i.e. a later first
    # overlap, then a wider relative angle to the close neighbours.
    row_of = {a: i for i, a in enumerate(candidates)}
    first_overlap: dict[int, float] = {}
    margin: dict[int, float] = {}
    for a, i in row_of.items():
        first_overlap[a], margin[a] = math.inf, HALF_PI
        if scene is not None:
            ov = scene.overlap[i].any(axis=0)
            first_overlap[a] = float(scene.t[np.argmax(ov)]) if ov.any() else math.inf
            margin[a] = _angle_margin(scene, i, cfg.margin_radius)
    def rank(a: int) -> tuple:
        return (-round(scores[a], 9), -first_overlap[a], -margin[a], a)

    if cfg.policy_leads:
        order = (policy_action, *sorted(candidates[1:], key=rank))
    else:  # Alg. 1 as written: every feasible action by its score (an infeasible one last)
        order = tuple(sorted(candidates, key=rank))
    lane_now = current_lane(ego, geometry)
    # Short of a yield line it can still stop at, the ego does not slow down for good (SLOWER
    # lowers the target speed until a FASTER is let through): every prediction assumes it
    # enters, none that it waits at the line as the HDVs do (Sec. IV-A). It yields instead.
    yielding = cfg.yield_at_line and can_stop_at_line(ego, geometry, cfg)
    v_policy = target_speed_after(target_speed, policy_action, cfg)

    def assess(a: int) -> ActionAssessment:
        """Alg. 2 lines 3-10 for one action: the worst outcome over its neighbours."""
        status, conflicts, kind, t_first = Status.SAFE, [], "", math.inf
        if scene is not None:
            i = row_of[a]
            keep = lane_after(ego, a, geometry) == lane_now
            ov = scene.overlap[i]
            pairs = np.flatnonzero(ov.any(axis=1) | scene.tail[i])
            first_k = np.where(ov[pairs].any(axis=1), np.argmax(ov[pairs], axis=1), ov.shape[1])
            for j in pairs[np.argsort(first_k, kind="stable")]:
                nb = hyps[int(j)][0]
                res = _classify_pair(scene, i, int(j), nb, ego, keep, cfg)
                if res.status is Status.SAFE:
                    continue
                if nb.id not in conflicts:
                    conflicts.append(nb.id)
                if float(scene.t[res.first_k]) < t_first:
                    t_first, kind = float(scene.t[res.first_k]), res.kind
                if res.status is Status.UNSAFE:
                    status = Status.UNSAFE
                    break  # decided: the remaining neighbours cannot make it safe
                status = Status.LEADER
        return ActionAssessment(a, status, scores[a], t_first, margin[a], tuple(conflicts), kind)

    def why(x: ActionAssessment) -> str:
        return f"{Action(x.action).name} {x.kind} {','.join(x.conflicts)}"

    tried: list[ActionAssessment] = []
    for a in order:
        st = assess(a)
        tried.append(st)
        if st.status is Status.SAFE and yielding and a != policy_action and (
            target_speed_after(target_speed, a, cfg) < min(v_policy, target_speed)
        ):
            return InspectorDecision(
                int(Action.IDLE), True, True, min_ttc, st.safety_margin,
                f"yield at the line ({why(tried[0])}): IDM following", order, tuple(tried),
            )  # fmt: skip
        if st.status is Status.SAFE:
            reason = (
                "pass" if a == policy_action else f"replaced ({why(tried[0])}) by {Action(a).name}"
            )
            return InspectorDecision(
                a, False, a != policy_action, min_ttc, st.safety_margin, reason, order, tuple(tried)
            )
        if st.status is Status.LEADER:
            return InspectorDecision(
                int(Action.IDLE), True, True, min_ttc, st.safety_margin,
                f"follow leader ({why(st)})", order, tuple(tried),
            )  # fmt: skip
    return InspectorDecision(
        int(Action.IDLE), True, True, min_ttc, margin.get(int(Action.IDLE), HALF_PI),
        f"no safe action ({why(tried[0])}): IDM following", order, tuple(tried),
    )  # fmt: skip


def _follow_profiles(cfg: InspectorConfig) -> list[float]:
    """Constant accelerations [m/s^2] the following mode falls back to, highest first: half
    the IDM's a_max, holding the speed, and braking from gentle to the emergency deceleration.
    """
    a_max, b, b_max = cfg.idm.a_max, cfg.idm.comfortable_decel, cfg.idm.emergency_decel
    cand = {round(x, 6) for x in (0.5 * a_max, 0.0, -1.5, -0.5 * b, -b, -0.5 * (b + b_max))}
    return sorted(cand | {-b_max}, reverse=True)


def stop_line_gap(
    ego: VehicleState, geometry: RoundaboutGeometry, cfg: InspectorConfig | None = None
) -> float | None:
    """Distance [m] from the ego's front bumper to its yield line on an approach: the end of its
    approach lane (SUMO's stop line, ``port_end_distance`` from the centre).

    Negative (down to ``-stop_line_tolerance``) when the front has crept a little over it.
    ``None`` when the ego is not on an approach, or is farther past the line (committed).
    """
    cfg = cfg or _DEFAULT_CFG
    if ego.road is not Road.APPROACH or ego.arm is None:
        return None
    g = _geo(geometry, cfg.port_end_distance, cfg.entry_join_deg, cfg.exit_split_deg)
    ex, ey = g.lane_end[ego.arm][current_lane(ego, geometry)]
    cx, cy = _centre(ego, cfg)
    ux, uy = math.cos(ego.heading), math.sin(ego.heading)
    gap = (ex - cx) * ux + (ey - cy) * uy - 0.5 * ego.length
    return gap if gap >= -cfg.stop_line_tolerance else None


def can_stop_at_line(
    ego: VehicleState, geometry: RoundaboutGeometry, cfg: InspectorConfig | None = None
) -> bool:
    """Whether the ego, on an approach, can still stop at its yield line with IDM (eq. 18)
    braking short of the emergency deceleration: the condition under which
    :func:`idm_follow_command` waits there for a gap."""
    cfg = cfg or _DEFAULT_CFG
    gap = stop_line_gap(ego, geometry, cfg)
    if gap is None:
        return False
    v_des = max(min(cfg.follow_desired_speed, geometry.speed_limit), 0.1)
    a_line = idm_acceleration(
        max(ego.speed, 0.0), v_des, max(gap + cfg.idm.min_gap, 0.1), 0.0, cfg.idm
    )
    return a_line > -cfg.idm.emergency_decel


def idm_follow_command(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig | None = None,
    *,
    desired_speed: float | None = None,
) -> float:
    """The ego's acceleration [m/s^2] in the inspector's IDM following mode; call every step.

    1. IDM (eq. 18) behind the nearest vehicle ahead on the ego's own path (its lane, through
       the entry, round the ring and out to its outlet); free-road IDM when there is none.
    2. If that command, held over the horizon, overlaps nobody else (with the same prediction
       as :func:`inspect`), it is the answer.
    3. Otherwise, on an approach where the ego can still stop at its yield line
       (:func:`stop_line_gap`): IDM towards that line, so that it waits outside the ring for a
       gap, as the HDVs' entry rule says (Sec. IV-A).
    4. Otherwise the highest of a few slower constant accelerations (down to the emergency
       deceleration) that overlaps nobody: the wait before exiting across the outer lane, room
       for an HDV merging in; when none is clear, the one that avoids contact of the bare cars
       and whose first overlap comes latest (e.g. not braking for a vehicle closing from behind).

    Args:
        ego, neighbours, geometry, cfg: as for :func:`inspect`.
        desired_speed: IDM desired speed v_e [m/s]; default ``cfg.follow_desired_speed``.
    """
    cfg = cfg or _DEFAULT_CFG
    v_des = cfg.follow_desired_speed if desired_speed is None else desired_speed
    v_des = max(min(v_des, geometry.speed_limit), 0.1)
    v = max(ego.speed, 0.0)
    acc = idm_acceleration(v, v_des, None, None, cfg.idm)
    nbs = _near(ego, neighbours, cfg.d_safe)
    if not nbs:
        return acc
    row = _ego_row(ego, int(Action.IDLE), geometry, cfg)

    # 1) the leader on the ego's path: project the neighbours onto a polyline of the path.
    s_poly = np.arange(0.0, cfg.d_safe + 1.0, 1.0)[None, :]
    zp, up, _ = _evaluate(_Paths.of([row]), s_poly)
    zn = np.array([complex(*_centre(n, cfg)) for n in nbs])
    dist = np.abs(zn[:, None] - zp)  # (N, M)
    idx = np.argmin(dist, axis=1)
    lat = dist[np.arange(len(nbs)), idx]
    hn = np.exp(1j * np.array([n.heading for n in nbs], dtype=float))
    aligned = (hn * np.conj(up[0, idx])).real > 0.5  # within 60 deg of the path's direction
    on_path = (idx > 0) & (lat < 0.5 * geometry.lane_width) & aligned
    leader_id, acc_leader = None, math.inf
    if on_path.any():
        j = int(np.flatnonzero(on_path)[np.argmin(s_poly[0, idx[on_path]])])
        leader = nbs[j]
        leader_id = leader.id
        gap = float(s_poly[0, idx[j]]) - 0.5 * (ego.length + leader.length)
        acc_leader = idm_acceleration(v, v_des, gap, leader.speed, cfg.idm)
    acc = min(acc, acc_leader)

    # 2) is that IDM command itself clear of everybody else over the horizon? (A vehicle that
    #    would end up ahead in the ego's lane but is not on its path yet, e.g. one passing the
    #    entry, counts: IDM from its present distance does not see it crossing.)
    hyps = _hypotheses(nbs, geometry, cfg)
    t = _sample_times(cfg)
    rows: dict[str, tuple[float, ...]] = {}

    def evaluate(profiles: list[float], rank: bool) -> list[tuple[float, bool, tuple]]:
        """(acceleration, free, ranking key) of constant-acceleration profiles."""
        prof = np.array(profiles, dtype=float)
        targets = np.where(prof > 0.0, v_des, np.where(prof < 0.0, 0.0, v))
        rates = (np.where(prof > 0.0, prof, 1.0), np.where(prof < 0.0, -prof, 1.0))
        scene = _predict(
            ego, [row] * len(prof), list(targets), hyps, geometry, cfg, t, _ego_half(ego, cfg),
            rates, core_from=0, rows=rows,
        )  # fmt: skip
        assert scene.core is not None
        out = []
        for i, a in enumerate(profiles):
            first, contact = math.inf, math.inf
            for j in np.flatnonzero(scene.overlap[i].any(axis=1) | scene.tail[i]):
                nb = hyps[int(j)][0]
                if nb.id == leader_id:
                    continue  # followed by IDM
                res = _classify_pair(scene, i, int(j), nb, ego, True, cfg)
                if res.status is Status.SAFE:
                    continue
                first = min(first, float(scene.t[res.first_k]))
                if not rank:
                    break
                hit = scene.core[i, int(j)]
                if hit.any():
                    contact = min(contact, float(scene.t[np.argmax(hit)]))
            # Ranking when nothing is clear: no contact of the bare cars (or the latest), then
            # the latest overlap of the expanded boundary, then the least braking.
            out.append((a, first == math.inf, (contact, first, a)))
        return out

    a_line = None
    gap_line = stop_line_gap(ego, geometry, cfg)
    if gap_line is not None:
        a_line = idm_acceleration(v, v_des, max(gap_line + cfg.idm.min_gap, 0.1), 0.0, cfg.idm)
        if a_line <= -cfg.idm.emergency_decel:
            a_line = None  # too late to stop at the line: it has to go on
    first_try = evaluate([acc], rank=a_line is None)
    if first_try[0][1]:
        return acc
    if a_line is not None:
        # Wait at the yield line (behind any queue) for a gap, as the HDVs do (Sec. IV-A).
        return min(a_line, acc)

    # 3) otherwise the highest slower constant acceleration that is clear; if none is, the one
    #    that avoids contact of the bare cars and whose first overlap comes latest (the least
    #    braking among equals).
    lower = [a for a in _follow_profiles(cfg) if a < acc - 0.05]
    tried = first_try + (evaluate(lower, rank=True) if lower else [])
    for a, free, _ in tried:
        if free:
            return a
    if ego.road is Road.APPROACH and gap_line is None:
        # Past the yield line, entering: stopping here blocks the ring. Go on as fast as the
        # IDM allows unless only braking avoids contact.
        no_contact = [r for r in tried if r[2][0] == math.inf]
        return no_contact[0][0] if no_contact else max(tried, key=lambda r: r[2])[0]
    return max(tried, key=lambda r: r[2])[0]


def time_to_collision(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig | None = None,
) -> float:
    """The scene's time to collision [s]: when the ego and a neighbour would first touch.

    Every vehicle within ``d_safe`` keeps its current speed along its path (the ego along its
    route to ``exit_arm``, keeping its lane); plain 4.7 m x 2.1 m rectangles (no margin);
    sampled every ``prediction_dt / substeps`` up to ``ttc_horizon_s``. ``inf`` when no contact
    within the horizon, 0 when they already touch. It does not depend on T_n, so it is
    comparable across the sweep and with the inspector switched off; :func:`inspect` reports
    the same number as ``min_ttc_s``.
    """
    cfg = cfg or _DEFAULT_CFG
    nbs = _near(ego, neighbours, cfg.d_safe)
    if not nbs:
        return math.inf
    # The constant-speed case of _predict, without its speed profiles, tail check and expanded
    # boundary: s = v t exactly as _speed_profile gives it, so the number is the same.
    t = _sample_times(cfg, with_ttc=True)
    paths = _Paths.of(
        [
            _ego_row(ego, int(Action.IDLE), geometry, cfg),
            *(_path(n, geometry, cfg, exit_arm=n.exit_arm) for n in nbs),
        ]
    )
    v = np.array([max(ego.speed, 0.0), *(max(n.speed, 0.0) for n in nbs)], dtype=float)
    z, u, _ = _evaluate(paths, v[:, None] * t[None, :])
    n_half = (
        np.array([0.5 * n.length for n in nbs], dtype=float).reshape(-1, 1),
        np.array([0.5 * n.width for n in nbs], dtype=float).reshape(-1, 1),
    )
    touch = _overlaps(z[:1], u[:1], (0.5 * ego.length, 0.5 * ego.width), z[1:], u[1:], n_half)[0]
    hit = touch[0].any(axis=0)
    return float(t[np.argmax(hit)]) if hit.any() else math.inf


__all__ = [
    "Action",
    "ActionAssessment",
    "InspectorConfig",
    "InspectorDecision",
    "Status",
    "current_lane",
    "feasible_actions",
    "idm_follow_command",
    "inspect",
    "lane_after",
    "port_lane_offset",
    "priority_list",
    "priority_scores",
    "stop_line_gap",
    "target_speed_after",
    "time_to_collision",
]
