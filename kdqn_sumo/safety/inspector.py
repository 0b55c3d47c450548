"""Action inspector (paper Sec. IV-C, Alg. 1 lines 13-17 and Alg. 2): pure functions, no SUMO.

Once per decision, :func:`inspect` takes the policy's action (and, for K-DQN, its Q-values),
builds the priority list P_t of feasible actions (Alg. 1), predicts the ego's trajectory under
each candidate and every neighbour's within D_safe over T_n steps, and walks P_t as Alg. 2 does:

* no overlap: execute the action;
* overlap with a vehicle ahead in the same lane (lane-keeping actions only): follow it with IDM
  (eq. 26);
* any other overlap (adjacent lane, crossing at a merge or diverge, an HDV behind that could
  not brake for the ego): replace it with the next action of P_t;
* nothing safe: IDM following "until a safe action appears".

The candidates and the neighbours are predicted by :mod:`kdqn_sumo.safety.prediction` (one model
for the inspector, the IDM-following command and the min-TTC metric): paths along the lanes,
neighbour hypotheses, oriented rectangles; the ego's is expanded by half a width (1.05 m) on each
side and half a length (2.35 m) at each end, as Sec. IV-C says; overlap is a separating-axis
test, checked ``substeps`` times per prediction step. Here is the decision on that prediction:
which overlap counts (an HDV that would end up behind the ego in its lane may brake for it with
IDM up to MOBIL's b_safe), the safety margin (eq. 41) and the walk of P_t.

While following, the environment calls :func:`kdqn_sumo.safety.control.idm_follow_command`
every ``follow_period`` SUMO steps for the ego's acceleration;
:func:`kdqn_sumo.safety.ttc.time_to_collision` gives the ``min_ttc_s`` metric, which
:func:`inspect` reports with its decision.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from kdqn_sumo.config import HORIZON_STEPS
from kdqn_sumo.safety.prediction import (
    Forecast,
    Scene,
    current_lane,
    ego_half,
    path_of,
    port_lane_offset,
    predict,
)
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.idm import IdmConfig, idm_acceleration
from kdqn_sumo.world.records import Action, VehicleState

HALF_PI = 0.5 * math.pi


N_ACTIONS = len(Action)
IDLE = int(Action.IDLE)
_LANE_SHIFT = {Action.LANE_LEFT: 1, Action.LANE_RIGHT: -1}  # change of the lane index


@dataclass(frozen=True, slots=True)
class InspectorConfig:
    """Parameters of the action inspector. The paper fixes T_n = 8 and the 1.05 m / 2.35 m
    boundary; every other value is ours, with its reason."""

    # [steps] T_n, the prediction horizon (paper: 8 best; 0, 3, 6 swept). 0 = current positions.
    horizon_steps: int = HORIZON_STEPS
    # [s] length of one prediction step. With T_n = 8 the horizon is 4 s, the usual TTC alarm
    # threshold; steps of one decision period (1 s) would reach 160 m at 20 m/s, a whole lap of
    # the outer lane, and flag every entry.
    prediction_dt: float = 0.5
    # [-] overlap checks per prediction step. 2 (every 0.25 s) keeps a crossing at 20 m/s from
    # passing between two checks (it moves 5 m, the overlap window is ~9 m).
    substeps: int = 2
    # [m] D_safe of Alg. 2: neighbours closer than this are predicted. A circulating HDV at
    # 20 m/s covers 80 m in the 4 s horizon. (Eq. 38 has its own D_safe, PlannerConfig.d_safe.)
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
    # True: short of a yield line it can still stop at (on an approach; on the inner ring lane
    # before its exit, which crosses the outer lane), an unsafe action is not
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
    # [deg] an HDV on the inner ring lane whose outlet is this close ahead (around the ring, to
    # where its exit leaves the outer lane) is also predicted changing to the outer lane: SUMO's
    # HDVs leave from the outer lane, and those on the inner lane change to it (a strategic,
    # instantaneous change) on the ring edge before their exit. 90 deg: once the next exit
    # is theirs (the ring's four arms). 0: no such hypothesis.
    exit_change_reach_deg: float = 90.0
    # [m] a yielding ego stops with its front at the end of its approach lane (SUMO's stop line,
    # where HDVs wait); up to this far past it, it still counts as waiting there.
    stop_line_tolerance: float = 1.0
    # [m/s^2] the hardest braking the ego's controller delivers (the env sets it to
    # EnvConfig.ego_decel_max): whether the ego can still stop at a yield line, and the hardest
    # braking the following mode considers. Not the IDM's emergency deceleration: a stop that
    # needs 9 m/s^2 from a controller that brakes at 6 ends in the ring.
    ego_brake_max: float = 6.0
    # [m/s] desired speed of the IDM following mode: the paper's mean HDV speed ("synchronising
    # with traffic flow", Sec. IV-C); capped by the geometry's speed limit.
    follow_desired_speed: float = 20.0
    # [m] neighbours closer than this enter the relative-angle safety margin (eq. 41).
    margin_radius: float = 15.0
    # [s] horizon of the time-to-collision metric (min_ttc_s). Fixed, so that the metric does
    # not change with T_n.
    ttc_horizon_s: float = 5.0
    # [s] its sampling step: SUMO's. At the prediction's 0.25 s a vehicle crossing the ego's path
    # at 20 m/s moves a car length between two samples, and their bare rectangles (no margin)
    # may touch between them unseen.
    ttc_step_s: float = 0.1
    # IDM parameters (eqs. 26-27): the ego's following mode and the HDVs' predicted braking.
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
                     "follow_desired_speed", "ttc_horizon_s", "ttc_step_s", "ego_brake_max",
                     "follower_max_decel", "accel_hypothesis_min", "hdv_desired_speed"):  # fmt: skip
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("margin_lateral", "margin_longitudinal",
                     "follower_min_gap", "margin_radius", "alpha_policy", "alpha_lane",
                     "alpha_speed", "alpha_lane_change", "accel_hold_time",
                     "stop_line_tolerance", "exit_change_reach_deg"):  # fmt: skip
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
    safety_margin: float  # [rad] eq. 41: smallest relative angle to a close neighbour
    conflicts: tuple[str, ...]  # ids of the neighbours that make it LEADER / UNSAFE
    kind: str  # "", "leader", "adjacent", "crossing" or "behind" (the first conflict's)


@dataclass(frozen=True, slots=True)
class InspectorDecision:
    """What :func:`inspect` decided for this decision period."""

    action: int  # the action to execute (IDLE when following)
    follow_idm: bool  # True: drive by idm_follow_command() every step, keep the lane
    overridden: bool  # the executed command differs from the policy's action
    min_ttc_s: float  # [s] time_to_collision() of the scene now, inf if none within 5 s
    safety_margin: float  # [rad] eq. 41 for the executed action (pi/2 when nobody is close)
    reason: str  # short human-readable explanation
    priority: tuple[int, ...]  # P_t, the order in which the actions were tried
    assessments: tuple[ActionAssessment, ...]  # the actions tried, in P_t order


# ---------------------------------------------------------------------------------------------
# Actions, feasibility and the priority list (Alg. 1 lines 13-17)
# ---------------------------------------------------------------------------------------------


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


def feasible_actions(
    ego: VehicleState, geometry: RoundaboutGeometry, *, lane_changes: bool = True
) -> tuple[int, ...]:
    """A_t of Alg. 1: every action except a lane change towards a lane that does not exist, or
    any lane change where SUMO makes none (``lane_changes=False``: inside a junction)."""
    lane = current_lane(ego, geometry)
    out = []
    for a in Action:
        shift = _LANE_SHIFT.get(a, 0)
        if shift and (not lane_changes or lane + shift not in (0, 1)):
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
    lane_changes: bool = True,
) -> dict[int, float]:
    """Priority score of each feasible action (Alg. 1 lines 14-16) [-].

    score(a) = alpha_1 q(a) + alpha_2 1(lane after a = planner lane) + alpha_3 v*(a) / v_max
    - alpha_4 1(a is a lane change), where q(a) is the policy's preference: the Q-values scaled
    to [0, 1] when given, otherwise 1 for the policy's action and 0 for the others.
    """
    feas = feasible_actions(ego, geometry, lane_changes=lane_changes)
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
    (eq. 41) instead.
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
# Which predicted overlaps count (Alg. 2 lines 4-9)
# ---------------------------------------------------------------------------------------------


_STANDING = 0.1  # [m/s] an HDV this slow is standing: IDM's braking asks nothing of it


def _follower_brakes_in_time(
    scene: Scene,
    a: int,
    j: int,
    nb: VehicleState,
    ego: VehicleState,
    follower: np.ndarray,
    cfg: InspectorConfig,
) -> bool:
    """Whether HDV row ``j``, behind the ego in its lane at the instants ``follower`` (K,), can
    keep clear of ego candidate ``a`` by braking with IDM (eq. 26, the HDV rule of Sec. IV-A)
    no harder than ``follower_max_decel`` and keep ``follower_min_gap`` (MOBIL's safety
    criterion).

    The HDV is integrated along the sampled instants: while behind the ego, IDM towards the
    row's final speed with the ego as leader; otherwise the row's own speed profile (recovering
    it by free-road IDM after braking).
    """
    # (plain floats: the loop is scalar)
    t = scene.t.tolist()
    gap0 = (scene.dist[a, j] - 0.5 * (ego.length + nb.length)).tolist()  # (K,) as predicted
    v_ego, v_row, follower = scene.v_ego[a].tolist(), scene.v_nb[j].tolist(), follower.tolist()
    v_des = max(v_row[-1], 0.1)
    v, lag = v_row[0], 0.0  # speed, and metres behind the row's prediction
    n = len(t)
    for k in range(n):
        gap = gap0[k] + lag
        if k + 1 < n:
            h = t[k + 1] - t[k]
            acc = (v_row[k + 1] - v_row[k]) / h
        else:
            h, acc = 0.0, 0.0
        v_idm = None  # the desired speed of this step's IDM, if IDM drives it
        if follower[k]:
            if gap < cfg.follower_min_gap:
                return False
            v_idm = v_des
            acc = idm_acceleration(v, v_des, gap, v_ego[k], cfg.idm)
            if acc < -cfg.follower_max_decel and v > _STANDING:
                return False  # (a standing HDV does not brake: it stays, as IDM's gap wants)
        elif v < v_row[k] - 1e-6:
            v_idm = max(v_row[k], 0.1)
            acc = idm_acceleration(v, v_idm, None, None, cfg.idm)
        if h > 0.0:
            v_next = max(v + acc * h, 0.0)
            if v_idm is not None and v <= v_idm < v_next:
                # IDM approaches its desired speed from below and never passes it; a step of
                # 0.25 s would (a standing HDV's v_des is 0.1 m/s), and the free-road term past
                # it then brakes at the emergency rate: an HDV staying behind the ego would
                # count as one that cannot brake for it.
                v_next = v_idm
            lag += 0.5 * (v_row[k] + v_row[k + 1]) * h - 0.5 * (v + v_next) * h
            v = v_next
    # Still closing at the end: could it match the ego's speed in the remaining gap?
    dv = v - v_ego[-1]
    if follower[-1] and dv > 0.0:
        gap = gap0[-1] + lag - cfg.follower_min_gap
        return dv * dv / (2.0 * max(gap, 0.1)) <= cfg.follower_max_decel
    return True


@dataclass(frozen=True, slots=True)
class PairResult:
    status: Status
    first_k: int  # first instant of the conflict that counts (-1 if none)
    kind: str


def classify_pair(
    scene: Scene,
    a: int,
    j: int,
    nb: VehicleState,
    ego: VehicleState,
    lane_keeping: bool,
    cfg: InspectorConfig,
) -> PairResult:
    """Alg. 2 lines 4-9 for one candidate and one neighbour, decided at their first overlap.

    * first overlap with the neighbour behind the ego in the ego's lane: SAFE if that HDV can
      brake for the ego (:func:`_follower_brakes_in_time`; its later overlaps are then artefacts
      of the constant-speed prediction driving it through the ego), else UNSAFE ("behind");
    * ahead in the same lane: LEADER for a lane-keeping action, else UNSAFE ("adjacent": the
      ego changed into its lane);
    * otherwise UNSAFE: "adjacent" (the other ring lane, or a lane change) or "crossing"
      (merge or diverge);
    * no overlap: SAFE, unless an HDV behind is still closing too fast at the horizon's end
      (``Scene.tail``): UNSAFE ("behind").
    """
    ov = scene.overlap[a, j]
    k = int(np.argmax(ov))
    if not ov[k]:  # no overlap
        if scene.tail[a, j]:
            return PairResult(Status.UNSAFE, len(scene.t) - 1, "behind")
        return PairResult(Status.SAFE, -1, "")
    code_e, code_n = int(scene.ego_code[a, k]), int(scene.nb_code[j, k])
    same_k = code_e == code_n and code_e >= 0
    if same_k and not scene.lon[a, j, k] > 0.0:
        same = (scene.ego_code[a] == scene.nb_code[j]) & (scene.ego_code[a] >= 0)
        behind = same & ~(scene.lon[a, j] > 0.0)
        if _follower_brakes_in_time(scene, a, j, nb, ego, behind, cfg):
            return PairResult(Status.SAFE, -1, "")
        return PairResult(Status.UNSAFE, k, "behind")
    if same_k:
        if lane_keeping:
            return PairResult(Status.LEADER, k, "leader")
        return PairResult(Status.UNSAFE, k, "adjacent")
    both_ring = 100 <= code_e < 200 and 100 <= code_n < 200
    kind = "adjacent" if (both_ring or not lane_keeping) else "crossing"
    return PairResult(Status.UNSAFE, k, kind)


def _angle_margin(scene: Scene, a: int, radius: float) -> float:
    """Safety margin of eq. 41 for candidate ``a`` [rad]: the smallest angle between the ego's
    heading axis and the line of sight to a neighbour closer than ``radius``, over the horizon.

    Folded to [0, pi/2]: a vehicle dead ahead or behind gives 0 (paths can meet), one abeam
    pi/2 (parallel paths). pi/2 when no neighbour comes that close.
    """
    near = scene.dist[a] < radius
    if not near.any():
        return HALF_PI
    ang = np.abs(np.arctan2(scene.lat[a][near], scene.lon[a][near]))
    return float(np.min(np.minimum(ang, math.pi - ang)))


def ego_path(
    ego: VehicleState, action: int, geometry: RoundaboutGeometry, cfg: InspectorConfig
) -> tuple[float, ...]:
    shift = lane_after(ego, action, geometry) - current_lane(ego, geometry)
    return path_of(ego, geometry, cfg, lane_shift=shift, exit_arm=ego.exit_arm)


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
    lane_changes: bool = True,
    forecast: Forecast | None = None,
) -> InspectorDecision:
    """The action inspector, once per decision (Alg. 1 lines 13-17, Alg. 2, eq. 41).

    Every feasible action is predicted over T_n steps against every neighbour within D_safe
    and classified (:class:`Status`); P_t (:func:`priority_list`, equal scores ordered by the
    safety margin of eq. 41: later first overlap, then wider relative angle) is walked as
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
        planner_lane: the route planner's lane (:func:`kdqn_sumo.safety.planner.preferred_lane`),
            rewarded by the priority score; ``None`` for no preference.
        lane_changes: whether SUMO can change the ego's lane where it is (False inside a
            junction): if not, no lane change is a replacement, and the policy's lane change is
            judged (and executed) as the IDLE it amounts to.
        forecast: the scene's prediction (:class:`~kdqn_sumo.safety.prediction.Forecast` of
            ``ego`` and ``neighbours``), to share it with the other parts of the layer that
            read the same instant; made here if not given.

    Returns:
        The decision: the action to execute or IDM following, whether the policy's action was
        overridden, the scene's minimum TTC and the safety margin of the executed action.
    """
    cfg = cfg or _DEFAULT_CFG
    policy_action = int(policy_action)
    if not 0 <= policy_action < N_ACTIONS:
        raise ValueError(f"policy_action must be in 0..{N_ACTIONS - 1}, got {policy_action}")
    if not lane_changes and Action(policy_action) in _LANE_SHIFT:
        policy_action = IDLE  # what a lane change inside a junction amounts to
    fc = forecast if forecast is not None else Forecast(ego, neighbours, geometry, cfg)
    scores = priority_scores(
        ego, geometry, cfg, policy_action=policy_action, target_speed=target_speed,
        q_values=q_values, planner_lane=planner_lane, lane_changes=lane_changes,
    )  # fmt: skip
    candidates = [policy_action, *(a for a in scores if a != policy_action)]
    scores.setdefault(policy_action, -math.inf)  # an impossible lane change: scored last

    hyps = fc.hyps
    scene, min_ttc = None, math.inf
    if hyps:
        lane_now = current_lane(ego, geometry)
        scene = predict(
            fc,
            [fc.ego_path(lane_after(ego, a, geometry) - lane_now) for a in candidates],
            [target_speed_after(target_speed, a, cfg) for a in candidates],
            ego_half(ego, cfg),
        )
        from kdqn_sumo.safety.ttc import time_to_collision  # the metric builds on this module

        # (the same paths: the ego's keeping its lane, the neighbours' in theirs)
        min_ttc = time_to_collision(ego, fc.nbs, geometry, cfg, forecast=fc)
    # P_t: equal scores are ordered by the safety margin of eq. 41, i.e. a later first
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
    from kdqn_sumo.safety.control import can_stop_at_line  # control builds on this module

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
                nb = hyps[int(j)].vehicle
                res = classify_pair(scene, i, int(j), nb, ego, keep, cfg)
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
        if (
            st.status is Status.SAFE
            and yielding
            and a != policy_action
            and (target_speed_after(target_speed, a, cfg) < min(v_policy, target_speed))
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


__all__ = [
    "Action",
    "ActionAssessment",
    "InspectorConfig",
    "InspectorDecision",
    "Status",
    "classify_pair",
    "current_lane",
    "ego_path",
    "feasible_actions",
    "inspect",
    "lane_after",
    "port_lane_offset",
    "priority_list",
    "priority_scores",
    "target_speed_after",
]
