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
the priority list, the safety margin (eq. 41) and the walk of P_t; which overlap counts (an HDV
that would end up behind the ego in its lane may brake for it with IDM up to MOBIL's b_safe) is
:func:`kdqn_sumo.safety.conflicts.classify_pair`, and what an action does to the ego's lane,
target speed and path is :mod:`kdqn_sumo.safety.actions`. Its configuration,
:class:`InspectorConfig`, is in :mod:`kdqn_sumo.safety.config` (and importable from here).

Modules in the order they build on each other (no cycle): ``config`` -> ``prediction`` ->
``actions`` -> ``conflicts``, ``ttc`` -> ``control`` -> ``inspector`` -> ``layer``.

While following, the environment calls :func:`kdqn_sumo.safety.control.idm_follow_command`
every ``follow_period`` SUMO steps for the ego's acceleration;
:func:`kdqn_sumo.safety.ttc.time_to_collision` gives the ``min_ttc_s`` metric, which
:func:`inspect` reports with its decision.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from kdqn_sumo.safety.actions import LANE_SHIFT as _LANE_SHIFT
from kdqn_sumo.safety.actions import ego_path, lane_after, target_speed_after
from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.conflicts import PairResult, Status, classify_pair
from kdqn_sumo.safety.control import can_stop_at_line, path_leader, stop_line_gap
from kdqn_sumo.safety.emergency import EmergencyPlan, emergency_plan, emergency_threat
from kdqn_sumo.safety.gaps import critical_headway, gap_check
from kdqn_sumo.safety.leaders import behind_leaders, can_bind
from kdqn_sumo.safety.prediction import (
    Forecast,
    Scene,
    current_lane,
    ego_half,
    port_lane_offset,
    predict,
)
from kdqn_sumo.safety.ttc import time_to_collision
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.records import Action, Road, VehicleState

HALF_PI = 0.5 * math.pi


N_ACTIONS = len(Action)
IDLE = int(Action.IDLE)

_DEFAULT_CFG = InspectorConfig()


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
# The safety margin (eq. 41); which overlaps count is kdqn_sumo.safety.conflicts (Alg. 2 lines 4-9)
# ---------------------------------------------------------------------------------------------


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


@dataclass(frozen=True, slots=True)
class _Held:
    """The ego's candidates held behind their leaders (:func:`_held_behind_leaders`)."""

    scene: Scene  # one ego row per held candidate
    rows: dict[int, int]  # action -> its row in ``scene``
    leader: dict[int, str]  # action -> the id of the leader it is held behind


def _held_behind_leaders(
    fc: Forecast,
    candidates: Sequence[int],
    rows: Sequence[tuple[float, ...]],
    targets: Sequence[float],
    scene: Scene,
) -> _Held | None:
    """The candidates whose free profile (towards their target speed at ``ego_accel`` /
    ``ego_decel``) would close on the leader on their path (:func:`path_leader`, within
    ``ego_leader_reach``) inside IDM's desired gap, predicted again with that profile capped by
    IDM behind the leader at constant speed (:func:`behind_leaders`, the HDVs' twins' model):
    the speed the controller will hold. None when no candidate is held."""
    cfg, ego, t = fc.cfg, fc.ego, fc.t
    v0 = max(ego.speed, 0.0)
    held_rows, profiles, index, leader = [], [], {}, {}
    for i, a in enumerate(candidates):
        found = path_leader(fc, rows[i])
        if found is None or found[1] > cfg.ego_leader_reach:
            continue
        lead, gap = found
        v_t = float(targets[i])
        acc = cfg.ego_accel if v_t >= v0 else -cfg.ego_decel
        v_lead = max(lead.speed, 0.0)
        if not can_bind(v0, acc, v_t, gap, v_lead, float(t[-1]), cfg.idm):
            continue
        s, v, bound = behind_leaders(
            scene.s_ego[i : i + 1], scene.v_ego[i : i + 1], np.array([acc]), np.array([v_t]),
            np.array([gap]), np.array([v_lead]), t, cfg.idm,
        )  # fmt: skip
        if bound[0]:
            index[a], leader[a] = len(held_rows), lead.id
            held_rows.append(rows[i])
            profiles.append((s[0], v[0]))
    if not held_rows:
        return None
    s_e = np.stack([p[0] for p in profiles])
    v_e = np.stack([p[1] for p in profiles])
    held_scene = predict(
        fc, held_rows, [targets[candidates.index(a)] for a in index], ego_half(ego, cfg),
        ego_profiles=(s_e, v_e),
    )  # fmt: skip
    return _Held(held_scene, index, leader)


def _emergency_order(
    order: tuple[int, ...], plan: EmergencyPlan, policy_action: int
) -> tuple[int, ...]:
    """P_t with an emergency vehicle behind: the actions that clear its path first, then the
    policy's action (unless it holds it up or is the fallback), the fallback, the rest."""
    head = [*plan.prefer]
    if policy_action not in plan.blocked and policy_action != plan.fallback:
        head.append(policy_action)
    if isinstance(plan.fallback, int) and plan.fallback in order:
        head.append(plan.fallback)
    head = list(dict.fromkeys(head))
    return (*head, *(a for a in order if a not in head))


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
        rows = [fc.ego_path(lane_after(ego, a, geometry) - lane_now) for a in candidates]
        targets = [target_speed_after(target_speed, a, cfg) for a in candidates]
        scene = predict(fc, rows, targets, ego_half(ego, cfg))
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
    yielding = cfg.yield_at_line and can_stop_at_line(ego, geometry, cfg)
    v_policy = target_speed_after(target_speed, policy_action, cfg)
    # An emergency vehicle approaching from behind (kdqn_sumo.safety.emergency): the actions
    # that would hold it up are unsafe and the one that clears its path is tried first. None
    # without one: the walk below is the inspector's as before.
    threat = emergency_threat(ego, fc.nbs, geometry, cfg)
    plan = emergency_plan(
        threat, ego, geometry, [a for a in candidates if scores[a] > -math.inf],
        can_yield=threat is not None and can_stop_at_line(ego, geometry, cfg),
    )  # fmt: skip
    if plan is not None:
        if plan.fallback == "yield" and not plan.prefer and len(plan.blocked) == N_ACTIONS:
            return InspectorDecision(
                int(Action.IDLE), True, True, min_ttc, margin[IDLE],
                f"yield to emergency vehicle {plan.threat.vehicle.id} at the line: IDM "
                "following", order, (),
            )  # fmt: skip
        order = _emergency_order(order, plan, policy_action)

    # The ego held behind its leader (InspectorConfig.ego_leader_reach): a second profile for
    # the actions whose own would close on it, judged against everybody but that leader.
    held = (
        _held_behind_leaders(fc, candidates, rows, targets, scene)
        if scene is not None and cfg.ego_leader_reach > 0.0
        else None
    )

    def judge(
        sc: Scene, i: int, keep: bool, skip: str | None, found: tuple[Status, list, str, float]
    ) -> tuple[Status, list, str, float]:
        """The worst outcome of ego row ``i`` of ``sc`` over its neighbours (but ``skip``),
        continuing ``found``: (status, conflicts, kind, first overlap)."""
        status, conflicts, kind, t_first = found
        ov = sc.overlap[i]
        pairs = np.flatnonzero(ov.any(axis=1) | sc.tail[i])
        first_k = np.where(ov[pairs].any(axis=1), np.argmax(ov[pairs], axis=1), ov.shape[1])
        for j in pairs[np.argsort(first_k, kind="stable")]:
            nb = hyps[int(j)].vehicle
            if nb.id == skip:
                continue
            res = classify_pair(sc, i, int(j), nb, ego, keep, cfg)
            if res.status is Status.SAFE:
                continue
            if nb.id not in conflicts:
                conflicts.append(nb.id)
            if float(sc.t[res.first_k]) < t_first:
                t_first, kind = float(sc.t[res.first_k]), res.kind
            if res.status is Status.UNSAFE:
                status = Status.UNSAFE
                break  # decided: the remaining neighbours cannot make it safe
            status = Status.LEADER
        return status, conflicts, kind, t_first

    # Gap acceptance (InspectorConfig.gap_acceptance): short of a line it can stop at, an
    # action whose profile crosses it into a gap a driver rejects is unsafe.
    line_gap = (
        stop_line_gap(ego, geometry, cfg) if cfg.gap_acceptance and scene is not None else None
    )
    gaps_apply = line_gap is not None and can_stop_at_line(ego, geometry, cfg)

    def gap_rejected(a: int) -> str | None:
        """The vehicle that rejects the gap action ``a`` takes at the line, if any."""
        i = row_of[a]
        v0, v_t = max(ego.speed, 0.0), float(targets[i])
        acc = cfg.ego_accel if v_t >= v0 else -cfg.ego_decel
        verdict = gap_check(
            fc, rows[i], float(line_gap), (v0, acc, v_t),
            critical_headway=critical_headway(ego, lane_after(ego, a, geometry), cfg),
            leader=path_leader(fc, rows[i]) if ego.road is Road.APPROACH else None,
        )  # fmt: skip
        return None if verdict.accepted else verdict.blocker

    def assess(a: int) -> ActionAssessment:
        """Alg. 2 lines 3-10 for one action: the worst outcome over its neighbours (and, held
        behind its leader, over everybody else; and the gap it takes at the line)."""
        if plan is not None and a in plan.blocked:  # it would hold the emergency vehicle up
            ev = (plan.threat.vehicle.id,)
            return ActionAssessment(a, Status.UNSAFE, scores[a], 0.0, margin[a], ev, "emergency")
        found: tuple[Status, list, str, float] = (Status.SAFE, [], "", math.inf)
        if scene is not None:
            keep = lane_after(ego, a, geometry) == lane_now
            found = judge(scene, row_of[a], keep, None, found)
            if held is not None and a in held.rows and found[0] is not Status.UNSAFE:
                found = judge(held.scene, held.rows[a], keep, held.leader[a], found)
            if gaps_apply and found[0] is Status.SAFE:
                blocker = gap_rejected(a)
                if blocker is not None:
                    found = (Status.UNSAFE, [blocker], "gap", 0.0)
        status, conflicts, kind, t_first = found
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
    "PairResult",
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
