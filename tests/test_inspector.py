"""Action inspector (Sec. IV-C, Alg. 1 lines 13-17, Alg. 2) on hand-built scenes, no SUMO.

Positions are what SUMO reports (the middle of the front bumper, InspectorConfig's default).
Arm 0 points south; its entrance joins the ring east of the axis, circulation is counter-
clockwise. Ring lane 0 is the outer lane (r = 26 m), 1 the inner (r = 22 m).
"""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError, replace
from pathlib import Path

import numpy as np
import pytest
from scenes import on_approach, on_ring

from kdqn_sumo.config import config_from_dict
from kdqn_sumo.safety.control import (
    can_stop_at_line,
    idm_follow_command,
    line_stop_acceleration,
    stop_line_gap,
)
from kdqn_sumo.safety.inspector import (
    Action,
    InspectorConfig,
    Status,
    feasible_actions,
    inspect,
    port_lane_offset,
    priority_list,
    target_speed_after,
)
from kdqn_sumo.safety.prediction import hypotheses
from kdqn_sumo.safety.ttc import time_to_collision
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.idm import idm_acceleration
from kdqn_sumo.world.records import VehicleState

G = RoundaboutGeometry()
CFG = InspectorConfig()
NET = Path(__file__).resolve().parents[1] / "sumo_net" / "roundabout.net.xml"
LL, IDLE, LR, FASTER, SLOWER = (int(a) for a in Action)


def decide(ego: VehicleState, nbs: list[VehicleState], action: int, target: float, **kw):
    return inspect(ego, nbs, G, kw.pop("cfg", CFG), policy_action=action, target_speed=target, **kw)


def executed_is_safe(dec) -> bool:
    """Alg. 2: the executed action was tested free of overlaps, or the ego follows with IDM."""
    if dec.follow_idm:
        return True
    return any(a.action == dec.action and a.status is Status.SAFE for a in dec.assessments)


# --- actions and the priority list (Alg. 1) -------------------------------------------------


def test_feasible_actions_drop_lane_changes_off_the_road() -> None:
    assert LL not in feasible_actions(on_ring("e", 0.0, 1, 10.0), G)
    assert LR not in feasible_actions(on_ring("e", 0.0, 0, 10.0), G)
    assert feasible_actions(on_approach("e", 0, 0, 50.0, 10.0), G) == (LL, IDLE, FASTER, SLOWER)


def test_no_lane_change_inside_a_junction() -> None:
    # SUMO changes no lane on a junction's internal lane: the inspector neither offers one as a
    # replacement nor lets the policy's through as a lane change (it amounts to IDLE)
    ego = on_ring("e", 0.0, 1, 10.0)
    assert LR in feasible_actions(ego, G)
    assert feasible_actions(ego, G, lane_changes=False) == (IDLE, FASTER, SLOWER)
    beside = on_ring("h", -5.0, 0, 12.0)  # on the outer lane, just behind
    inside = decide(ego, [beside], FASTER, 15.0, lane_changes=False)
    assert LR not in inside.priority and LL not in inside.priority
    assert LR in decide(ego, [beside], FASTER, 15.0).priority
    dec = decide(ego, [], LR, 15.0, lane_changes=False)
    assert dec.action == IDLE and dec.reason == "pass"


def test_target_speed_steps_along_the_grid() -> None:
    assert target_speed_after(10.0, FASTER, CFG) == 15.0
    assert target_speed_after(10.0, SLOWER, CFG) == 5.0
    assert target_speed_after(25.0, FASTER, CFG) == 25.0
    assert target_speed_after(0.0, SLOWER, CFG) == 0.0
    assert target_speed_after(11.0, IDLE, CFG) == 11.0
    assert target_speed_after(11.0, FASTER, CFG) == 15.0  # from the nearest grid value


def test_priority_list_puts_the_policys_action_first_then_q_order() -> None:
    ego = on_ring("ego", 0.0, 0, 10.0)
    q = np.array([0.1, 0.5, -1.0, 2.0, 0.3])
    pt = priority_list(ego, G, policy_action=SLOWER, target_speed=10.0, q_values=q)
    assert pt[0] == SLOWER  # e.g. an exploratory action: only safety may change it
    assert pt[1] == FASTER  # the Q-argmax next
    assert LR not in pt  # infeasible from the outer lane
    assert sorted(pt) == [LL, IDLE, FASTER, SLOWER]


def test_alg1_as_written_orders_every_action_by_score_so_the_planners_lane_can_lead() -> None:
    ego = on_ring("ego", 0.0, 0, 10.0)
    alg1 = replace(InspectorConfig(), policy_leads=False)
    q = np.array([0.1, 0.5, -1.0, 2.0, 0.3])
    pt = priority_list(ego, G, alg1, policy_action=SLOWER, target_speed=10.0, q_values=q)
    assert pt[0] == FASTER and sorted(pt) == [LL, IDLE, FASTER, SLOWER]
    # the policy is indifferent between IDLE and LANE_LEFT: the planner's lane decides
    q = np.array([1.0, 1.0, 0.0, 0.0, 0.0])
    pt = priority_list(ego, G, alg1, policy_action=IDLE, target_speed=10.0, q_values=q,
                       planner_lane=1)  # fmt: skip
    assert pt[0] == LL
    led = priority_list(ego, G, policy_action=IDLE, target_speed=10.0, q_values=q, planner_lane=1)
    assert led[0] == IDLE  # the default: the policy's action leads


def test_priority_score_rewards_the_planners_lane() -> None:
    ego = on_ring("ego", 0.0, 0, 10.0)
    plain = priority_list(ego, G, policy_action=IDLE, target_speed=10.0)
    assert plain == (IDLE, FASTER, SLOWER, LL)  # by speed; a lane change costs alpha_4
    towards = priority_list(ego, G, policy_action=IDLE, target_speed=10.0, planner_lane=1)
    assert towards[1] == LL
    with pytest.raises(ValueError):
        priority_list(ego, G, policy_action=IDLE, target_speed=10.0, q_values=[1.0, 2.0])


# --- conflict 1 (Fig. 1): entering in front of a circulating HDV ------------------------------


def entering_ego(speed: float = 10.0, dist: float = 45.0) -> VehicleState:
    return on_approach("ego", 0, 0, dist, speed, exit_arm=2)


def test_entry_conflict_is_not_let_through() -> None:
    ego = entering_ego()
    hdv = on_ring("h", -165.0, 0, 20.0)  # reaches the entry together with the ego
    for action in (FASTER, IDLE):
        dec = decide(ego, [hdv], action, 10.0)
        assert dec.overridden
        assert dec.follow_idm
        assert dec.action == IDLE
        assert dec.assessments[0].status is not Status.SAFE
        assert "h" in dec.assessments[0].conflicts
    # Following: brake for the yield line instead of entering.
    assert idm_follow_command(ego, [hdv], G) < -1.0


def test_entry_conflict_alg2_literal_slower_replaces_faster_to_let_the_hdv_pass() -> None:
    literal = replace(CFG, yield_at_line=False)
    dec = decide(entering_ego(), [on_ring("h", -175.0, 0, 20.0)], FASTER, 10.0, cfg=literal)
    assert dec.overridden and not dec.follow_idm
    assert dec.action == SLOWER
    assert dec.assessments[0].kind == "behind"  # the HDV would close on the ego after merging
    assert executed_is_safe(dec)


def test_entry_conflict_the_ego_yields_at_the_line_instead_of_lowering_its_target() -> None:
    ego, hdv = entering_ego(), on_ring("h", -175.0, 0, 20.0)
    assert can_stop_at_line(ego, G)
    dec = decide(ego, [hdv], FASTER, 10.0)
    # SLOWER would be safe, but it lowers the target speed for good: the ego yields instead
    assert dec.overridden and dec.follow_idm and dec.action == IDLE
    assert dec.reason.startswith("yield at the line (FASTER behind h)")
    assert [a.action for a in dec.assessments][-1] == SLOWER
    assert dec.assessments[-1].status is Status.SAFE
    # following decides each step: here IDM's own acceleration (2.8 m/s^2 towards 20 m/s, more
    # than the prediction's 3 m/s^2 up to FASTER's 15) takes the gap ahead of the HDV
    assert idm_follow_command(ego, [hdv], G) == pytest.approx(3.0 * (1 - (10 / 20) ** 4))
    # IDLE keeps the target speed: when it is safe it is taken, as Alg. 2 says
    far = on_ring("h", -120.0, 0, 20.0)
    assert decide(ego, [far], FASTER, 10.0).action == FASTER
    # committed (too close to stop at the line): Alg. 2's replacement stands
    close = on_approach("ego", 0, 0, CFG.port_end_distance + 2.0, 12.0, exit_arm=2)
    assert not can_stop_at_line(close, G)


def changes(hdv: VehicleState, cfg: InspectorConfig = CFG) -> list:
    """The hypotheses of ``hdv`` that change its lane."""
    return [h for h in hypotheses([hdv], G, cfg) if h.lane_shift != 0]


def test_an_inner_lane_hdv_whose_exit_is_next_may_change_into_the_entry_lane() -> None:
    # An HDV on the inner lane at the ego's arm, as fast as the ego: kept in its lane it passes
    # the ego's entry to the outer lane. But SUMO's HDVs leave from the outer lane: one whose
    # outlet is the next one changes to it on the way there (results/conflicts, normal 833).
    ego = on_approach("ego", 0, 0, 34.0, 6.0, exit_arm=2)
    angle = math.degrees(G.arm_angle(0))
    for exit_arm in (None, 3):  # unknown, or three quarters of the ring on: keeps its lane
        hdv = on_ring("h", angle, 1, 12.0, exit_arm=exit_arm)
        assert changes(hdv) == []
        assert decide(ego, [hdv], FASTER, 10.0).reason == "pass"
    hdv = on_ring("h", angle, 1, 12.0, exit_arm=1)
    assert [(h.accel, h.v_end) for h in changes(hdv)] == [(0.0, 12.0)]  # at constant speed
    dec = decide(ego, [hdv], FASTER, 10.0)
    assert dec.follow_idm and dec.assessments[0].conflicts == ("h",)
    assert dec.assessments[0].kind == "crossing"
    # on the outer lane already, or with the hypothesis off: nothing more
    assert changes(on_ring("h", angle, 0, 12.0, exit_arm=1)) == []
    assert changes(hdv, replace(CFG, exit_change_reach_deg=0.0)) == []
    assert decide(ego, [hdv], FASTER, 10.0, cfg=replace(CFG, exit_change_reach_deg=0.0)).reason == (
        "pass"
    )


def test_merging_behind_a_fast_hdv_counts_on_it_slowing_to_its_desired_speed() -> None:
    # The ego, 18 m/s on its approach, merges into the outer lane just behind an HDV at 24 m/s.
    # At constant speed the HDV pulls away; but SUMO's HDVs slow to their desired speed (IDM,
    # Sec. IV-A), and the ego would close on it in the entry's curve (the floors' always-FASTER,
    # normal mode, seed 0, episode 82: the ego as SUMO's collider).
    ego = on_approach("ego", 0, 0, 45.0, 18.0, exit_arm=2)
    hdv = on_ring("h", math.degrees(G.arm_angle(0)), 0, 24.0)
    slowing = [h for h in hypotheses([hdv], G, CFG) if h.accel < 0.0]
    assert [(h.v_end, h.lane_shift) for h in slowing] == [(CFG.hdv_desired_speed, 0)]
    assert slowing[0].accel == pytest.approx(idm_acceleration(24.0, 20.0, None, None, CFG.idm))
    dec = decide(ego, [hdv], FASTER, 20.0)
    assert dec.follow_idm and dec.reason == "follow leader (FASTER leader h)"
    # an HDV that is not faster than the HDVs' desired speed keeps pulling away
    assert decide(ego, [hdv], FASTER, 20.0, cfg=replace(CFG, hdv_desired_speed=25.0)).reason == (
        "pass"
    )
    # one already braking that hard is predicted with its own braking instead
    assert not [h for h in hypotheses([replace(hdv, accel=-3.5)], G, CFG) if h.v_end == 20.0]


def test_entry_with_a_far_hdv_is_let_through() -> None:
    for hdv in (on_ring("h", 90.0, 0, 20.0), on_ring("h", -120.0, 0, 20.0)):  # far, or past
        dec = decide(entering_ego(), [hdv], FASTER, 10.0)
        assert dec.action == FASTER and not dec.follow_idm and not dec.overridden
        assert dec.reason == "pass"


def test_waiting_at_the_yield_line_until_the_gap_is_free() -> None:
    ego = on_approach("ego", 0, 0, CFG.port_end_distance, 0.0, exit_arm=2)  # front on the line
    assert stop_line_gap(ego, G) == pytest.approx(0.0, abs=1e-9)
    coming = on_ring("h", -140.0, 0, 20.0)
    assert idm_follow_command(ego, [coming], G) <= 1e-6
    assert idm_follow_command(ego, [], G) > 2.0
    for gone in (on_ring("h", -60.0, 0, 20.0), on_ring("h", 60.0, 0, 20.0)):  # past the entry
        assert idm_follow_command(ego, [gone], G) > 2.0


# --- the inner lane's exit across the outer lane, and the braking there is (issue 14) -------

EXIT0_INNER_DEG = -90.0 - CFG.exit_split_deg[1]  # where outlet 0 leaves the inner lane
R_INNER, R_OUTER = G.lane_radius(1), G.lane_radius(0)


def _deg(metres: float, radius: float = R_INNER) -> float:
    return math.degrees(metres / radius)


def test_the_inner_lane_exit_has_a_yield_line() -> None:
    ego = on_ring("ego", EXIT0_INNER_DEG - _deg(15.0), 1, 8.0, exit_arm=0)
    assert stop_line_gap(ego, G) == pytest.approx(15.0)
    crept = on_ring("ego", EXIT0_INNER_DEG + _deg(0.5), 1, 1.0, exit_arm=0)
    assert stop_line_gap(crept, G) == pytest.approx(-0.5)
    assert stop_line_gap(replace(ego, exit_arm=None), G) is None  # no exit known
    assert stop_line_gap(replace(ego, exit_arm=1), G) is None  # its exit is farther round
    outer = on_ring("ego", EXIT0_INNER_DEG - _deg(15.0), 0, 8.0, exit_arm=0)
    assert stop_line_gap(outer, G) is None  # the outer lane's exit crosses nobody
    past = on_ring("ego", EXIT0_INNER_DEG + _deg(3.0), 1, 8.0, exit_arm=0)
    assert stop_line_gap(past, G) is None  # committed


def test_the_yield_line_counts_only_the_braking_the_controller_delivers() -> None:
    # 14 m/s, 14 m before the line: stopping there takes 7.8 m/s^2 (v^2 / 2 (gap - 0.1 v)),
    # which the ego's controller (6 m/s^2) cannot deliver, and 9 m/s^2 could
    ego = on_approach("ego", 0, 0, CFG.port_end_distance + 14.0, 14.0, exit_arm=2)
    assert can_stop_at_line(ego, G, replace(CFG, ego_brake_max=9.0))
    assert not can_stop_at_line(ego, G)
    assert CFG.ego_brake_max == 6.0
    # 12.5 m/s, 15.6 m before it: 5.4 m/s^2 stops it, though IDM's own braking towards a
    # standing obstacle would ask for more than 6 at first; the line's command is capped at 6
    late = on_approach("ego", 0, 0, CFG.port_end_distance + 15.6, 12.5, exit_arm=2)
    assert can_stop_at_line(late, G)
    assert line_stop_acceleration(late, G) == -CFG.ego_brake_max
    # nor does the following mode predict braking harder than that
    hdv = on_ring("h", -160.0, 0, 20.0)
    assert idm_follow_command(ego, [hdv], G) >= -CFG.ego_brake_max
    with pytest.raises(ValueError, match="ego_brake_max"):
        InspectorConfig(ego_brake_max=0.0)


def test_committed_on_an_approach_the_ego_goes_on_unless_only_braking_avoids_contact() -> None:
    # 12 m/s, 8 m before the line: too late to stop there at 6 m/s^2
    ego = on_approach("ego", 0, 0, CFG.port_end_distance + 8.0, 12.0, exit_arm=2)
    assert not can_stop_at_line(ego, G)
    free = idm_follow_command(ego, [], G)
    assert idm_follow_command(ego, [on_ring("h", -150.0, 0, 10.0)], G) == pytest.approx(free)
    # an HDV coming fast: braking would leave the ego in its path; it goes on, faster than
    # the IDM's own command, and slots in ahead
    assert idm_follow_command(ego, [on_ring("h", -125.0, 0, 18.0)], G) > free
    # an HDV right at the entry: only braking avoids contact
    assert idm_follow_command(ego, [on_ring("h", -115.0, 0, 18.0)], G) < -4.0


def test_exiting_from_the_inner_lane_yields_to_the_outer_lane() -> None:
    # the ego 15 m before its exit line at 8 m/s; an HDV on the outer lane going on round
    ego = on_ring("ego", EXIT0_INNER_DEG - _deg(15.0), 1, 8.0, exit_arm=0)
    for back, yields in ((10.0, True), (20.0, True), (45.0, False), (80.0, False)):
        hdv = on_ring("h", EXIT0_INNER_DEG - _deg(15.0) - _deg(back, R_OUTER), 0, 15.0)
        dec = decide(ego, [hdv], FASTER, 10.0)
        acc = idm_follow_command(ego, [hdv], G)
        if yields:
            assert dec.follow_idm and dec.reason.startswith("yield at the line (FASTER crossing")
            assert acc < 0.0, back
        else:
            assert dec.reason == "pass" and acc > 2.0, back


@pytest.mark.parametrize("back", [6.0, 6.26, 6.5, 7.0])  # [m] front to front
@pytest.mark.parametrize("target", [0.0, 10.0])
def test_a_standing_queue_behind_does_not_hold_the_ego_at_its_line(back, target) -> None:
    # the ego waiting on its line, an HDV standing 1-2 m behind it (IDM's s0 is 2 m): IDM asks
    # that HDV to brake, but it stands; FASTER is safe. Not so if it is moving. (The HDV's
    # braking test integrates IDM towards its standing hypothesis' 0.1 m/s: a 0.25 s step past
    # that speed once the ego pulled away braked it at the emergency rate, and the waiting ego
    # was held at its line, or sent into the other lane, by the queue behind it.)
    for ego, queued in (
        (on_ring("ego", EXIT0_INNER_DEG, 1, 0.0, exit_arm=0),
         on_ring("q", EXIT0_INNER_DEG - _deg(back), 1, 0.0)),
        (on_approach("ego", 0, 0, CFG.port_end_distance, 0.0, exit_arm=2),
         on_approach("q", 0, 0, CFG.port_end_distance + back, 0.0)),
    ):  # fmt: skip
        assert decide(ego, [queued], FASTER, target).reason == "pass"
        moving = decide(ego, [replace(queued, speed=6.0)], FASTER, target)
        assert moving.overridden and moving.assessments[0].kind == "behind"
    ego, queued = (on_ring("ego", EXIT0_INNER_DEG, 1, 0.0, exit_arm=0),
                   on_ring("q", EXIT0_INNER_DEG - _deg(6.0), 1, 0.0))  # fmt: skip
    assert idm_follow_command(ego, [queued], G) > 2.0


def test_inner_lane_exit_waits_for_a_platoon_then_leaves() -> None:
    """Closed loop at 0.1 s, the ego in the following mode on the inner lane towards outlet 0,
    three HDVs on the outer lane 1.1 s apart catching up at 20 m/s: the ego must not pass its
    exit line while one of them is close upstream of the crossing, and must leave once they
    have passed (with a slower vehicle behind it in its lane, which stops for it)."""
    ang, ang_f = EXIT0_INNER_DEG - _deg(25.0), EXIT0_INNER_DEG - _deg(40.0)  # [deg]
    ego, v_f = on_ring("ego", ang, 1, 8.0, exit_arm=0), 6.0
    hdv_deg = [ang - _deg(20.0 + 22.0 * i, R_OUTER) for i in range(3)]
    dt, left = 0.1, None
    for k in range(150):
        hdvs = [on_ring(f"h{i}", a, 0, 20.0) for i, a in enumerate(hdv_deg)]
        acc = idm_follow_command(ego, [on_ring("f", ang_f, 1, v_f), *hdvs], G)
        assert acc >= -CFG.ego_brake_max
        v = max(0.0, ego.speed + acc * dt)
        ang += _deg(0.5 * (ego.speed + v) * dt)
        ego = on_ring("ego", ang, 1, v, exit_arm=0)
        # the follower: IDM behind the ego (as SUMO's HDVs), down to a stop
        gap_f = math.radians(ang - ang_f) * R_INNER - ego.length
        a_f = idm_acceleration(v_f, 20.0, gap_f, v, CFG.idm)
        assert gap_f > 0.5
        v_f_next = max(0.0, v_f + a_f * dt)
        ang_f += _deg(0.5 * (v_f + v_f_next) * dt)
        v_f = v_f_next
        hdv_deg = [a + _deg(20.0 * dt, R_OUTER) for a in hdv_deg]
        gap_line = stop_line_gap(ego, G)
        if gap_line is None or gap_line < -CFG.stop_line_tolerance:
            left = k * dt
            break
        if k == 20:  # the first HDV is 10 m from the line: the ego is slowing to wait
            assert acc < 0.0
    # it left (crossed its line) once the last HDV had passed it, within a few seconds
    assert left is not None and left < 8.0
    upstream = [math.radians(EXIT0_INNER_DEG - a) * R_OUTER for a in hdv_deg]
    assert all(u < -10.0 for u in upstream), upstream


def _bodies_within(a: VehicleState, b: VehicleState, margin: float) -> bool:
    """Whether two vehicles' bodies (front-referenced rectangles) come within ``margin`` [m]:
    a separating-axis test of the rectangles grown by ``margin`` / 2 on every side."""

    def corners(v: VehicleState) -> list[tuple[float, float]]:
        ux, uy = math.cos(v.heading), math.sin(v.heading)
        hl, hw = 0.5 * (v.length + margin), 0.5 * (v.width + margin)
        cx, cy = v.x - 0.5 * v.length * ux, v.y - 0.5 * v.length * uy
        return [(cx + sl * hl * ux - sw * hw * uy, cy + sl * hl * uy + sw * hw * ux)
                for sl, sw in ((1, 1), (1, -1), (-1, -1), (-1, 1))]  # fmt: skip

    ca, cb = corners(a), corners(b)
    for v in (a, b):
        for ax in ((math.cos(v.heading), math.sin(v.heading)),
                   (-math.sin(v.heading), math.cos(v.heading))):  # fmt: skip
            pa = [x * ax[0] + y * ax[1] for x, y in ca]
            pb = [x * ax[0] + y * ax[1] for x, y in cb]
            if max(pa) < min(pb) or max(pb) < min(pa):
                return False
    return True


def test_yielding_ego_lets_a_platoon_pass_before_entering() -> None:
    """Closed loop at 0.1 s, the ego in the following mode: three circulating HDVs 1.1 s apart.
    It must not cross its yield line while one of them is close upstream, and it must enter
    once they have passed."""
    ego = on_approach("ego", 0, 0, 45.0, 8.0, exit_arm=2)
    line_deg = math.degrees(math.atan2(-CFG.port_end_distance, port_lane_offset(G, 0)))
    angles = [-150.0 - math.degrees(i * 22.0 / 26.0) for i in range(3)]  # 20 m/s, 22 m apart
    dt, entered = 0.1, None
    for k in range(100):
        hdvs = [on_ring(f"h{i}", a, 0, 20.0) for i, a in enumerate(angles)]
        acc = idm_follow_command(ego, hdvs, G)
        assert not any(_bodies_within(ego, h, 0.5) for h in hdvs)  # never touching
        v = max(0.0, ego.speed + acc * dt)
        ego = replace(ego, y=ego.y + 0.5 * (ego.speed + v) * dt, speed=v)  # arm 0: northwards
        angles = [a + math.degrees(20.0 * dt / 26.0) for a in angles]
        gap = stop_line_gap(ego, G)
        if gap is None or gap < -0.5:
            entered = k * dt
            break
    assert entered is not None and entered < 6.0
    upstream_m = [math.radians(line_deg - a) * 26.0 for a in angles]  # > 0: not past yet
    assert all(u < 0.0 or u > 40.0 for u in upstream_m), upstream_m


def test_no_prediction_with_horizon_zero() -> None:
    """T_n = 0 (the paper's sweep): current positions only, the entry conflict is not seen."""
    cfg = replace(CFG, horizon_steps=0)
    dec = decide(entering_ego(), [on_ring("h", -165.0, 0, 20.0)], FASTER, 10.0, cfg=cfg)
    assert dec.action == FASTER and not dec.overridden


# --- conflict 2 (Fig. 2 (a)): an HDV merging in front of the ego -------------------------------


def test_hdv_merging_in_front_is_not_run_into() -> None:
    ego = on_ring("ego", -40.0, 0, 15.0, exit_arm=3)
    hdv = on_approach("h", 1, 0, 36.0, 6.0)  # about to enter at arm 1, ahead of the ego
    dec = decide(ego, [hdv], FASTER, 15.0)
    assert dec.overridden
    assert executed_is_safe(dec)
    assert dec.action != FASTER
    assert "h" in dec.assessments[0].conflicts
    if dec.follow_idm:
        assert idm_follow_command(ego, [hdv], G) < 0.0


def test_hdv_far_or_waiting_at_its_entrance_lets_the_ego_go() -> None:
    ego = on_ring("ego", -40.0, 0, 15.0, exit_arm=3)
    for hdv in (on_approach("h", 1, 0, 80.0, 8.0), on_approach("h", 1, 0, 31.0, 0.0)):
        dec = decide(ego, [hdv], FASTER, 15.0)
        assert dec.action == FASTER and not dec.overridden


# --- conflict 3 (Fig. 2 (b)): exiting from the inner lane beside an HDV on the outer lane ------


def test_inner_lane_exit_beside_an_outer_hdv_is_not_let_through() -> None:
    ego = on_ring("ego", -60.0, 1, 12.0, exit_arm=1)  # its exit leaves the ring at about -31 deg
    hdv = on_ring("h", -60.0, 0, 12.0)  # alongside on the outer lane
    dec = decide(ego, [hdv], IDLE, 12.0)
    assert dec.overridden
    assert executed_is_safe(dec)
    assert dec.assessments[0].kind == "crossing"
    if dec.follow_idm:
        assert idm_follow_command(ego, [hdv], G) < 0.0  # let it pass first


def test_inner_lane_exit_with_the_outer_hdv_far_behind_is_let_through() -> None:
    ego = on_ring("ego", -60.0, 1, 12.0, exit_arm=1)
    dec = decide(ego, [on_ring("h", -110.0, 0, 12.0)], IDLE, 12.0)
    assert dec.action == IDLE and not dec.overridden


# --- Alg. 2's other branches ------------------------------------------------------------------


def test_closing_on_a_vehicle_ahead_in_the_lane_means_idm_following() -> None:
    ego = on_ring("ego", 0.0, 0, 15.0)
    leader = on_ring("l", 40.0, 0, 5.0)  # about 18 m ahead, much slower
    dec = decide(ego, [leader], FASTER, 15.0)
    assert dec.follow_idm and dec.overridden and dec.action == IDLE
    assert dec.reason.startswith("follow leader")
    assert idm_follow_command(ego, [leader], G) < 0.0
    assert idm_follow_command(ego, [], G) > 0.0  # free road: IDM accelerates
    far = on_ring("l", 150.0, 0, 15.0)
    assert not decide(ego, [far], FASTER, 15.0).overridden


def test_lane_change_into_an_occupied_lane_is_replaced_by_the_next_action() -> None:
    ego = on_ring("ego", 0.0, 0, 15.0)
    beside = on_ring("b", 2.0, 1, 15.0)
    q = np.array([3.0, 2.0, 0.0, 1.0, 0.5])  # LANE_LEFT, then IDLE, FASTER, SLOWER
    dec = decide(ego, [beside], LL, 15.0, q_values=q)
    assert dec.priority[:2] == (LL, IDLE)
    assert dec.assessments[0].status is Status.UNSAFE
    assert dec.assessments[0].kind == "adjacent"
    assert dec.action == IDLE and dec.overridden and not dec.follow_idm
    # The same lane change with the inner lane free passes.
    free = decide(ego, [on_ring("b", 120.0, 1, 15.0)], LL, 15.0, q_values=q)
    assert free.action == LL and not free.overridden


def test_slowing_down_in_front_of_a_fast_follower_is_replaced() -> None:
    ego = on_ring("ego", 0.0, 0, 10.0)
    close = on_ring("f", -30.0, 0, 20.0)  # 13.6 m behind, 10 m/s faster
    dec = decide(ego, [close], SLOWER, 10.0)
    assert dec.assessments[0].kind == "behind"
    assert dec.action != SLOWER and dec.overridden
    # A follower that can brake for the ego gently (MOBIL's b_safe) does not veto it.
    far = on_ring("f", -110.0, 0, 12.0)  # about 50 m behind
    assert decide(ego, [far], SLOWER, 10.0).action == SLOWER


def test_a_faster_hdv_closing_beyond_a_short_horizon_still_counts() -> None:
    """With T_n = 3 (1.5 s) a fast HDV 60 m behind a slow ego that has just entered overlaps
    nothing within the horizon, but would need more than b_safe to brake for it afterwards."""
    cfg = replace(CFG, horizon_steps=3)
    ego = on_ring("ego", -63.0, 0, 3.0, exit_arm=2)
    hdv = on_ring("h", -63.0 - math.degrees(60.0 / 26.0), 0, 20.0)
    dec = decide(ego, [hdv], IDLE, 5.0, cfg=cfg)
    assert dec.overridden and dec.assessments[0].kind == "behind"
    assert dec.assessments[0].time_to_overlap_s == pytest.approx(1.5)  # the horizon's end
    far = on_ring("h", -63.0 - math.degrees(90.0 / 26.0), 0, 20.0)
    assert not decide(ego, [far], IDLE, 5.0, cfg=cfg).overridden


def test_a_braking_leader_is_predicted_with_its_deceleration() -> None:
    ego = on_ring("ego", 0.0, 0, 15.0)
    cruising = on_ring("l", 55.0, 0, 15.0)
    assert decide(ego, [cruising], IDLE, 15.0).reason == "pass"
    braking = replace(cruising, accel=-4.5)
    assert decide(ego, [braking], IDLE, 15.0).follow_idm


# --- time to collision, stop line, records, config ---------------------------------------------


def test_time_to_collision() -> None:
    ego = on_ring("ego", 0.0, 0, 15.0)
    leader = on_ring("l", math.degrees(20.0 / 26.0), 0, 5.0)  # 20 m ahead along the lane
    ttc = time_to_collision(ego, [leader], G)
    expected = (20.0 - 4.7) / (15.0 - 5.0)  # bumper gap over closing speed
    step = CFG.prediction_dt / CFG.substeps
    assert expected - 0.2 <= ttc <= expected + step + 0.2
    assert decide(ego, [leader], IDLE, 15.0).min_ttc_s == ttc
    assert time_to_collision(ego, [], G) == math.inf
    assert time_to_collision(ego, [on_ring("x", 1.0, 0, 15.0)], G) == 0.0
    assert time_to_collision(ego, [on_ring("s", 40.0, 0, 15.0)], G) == math.inf  # same speed
    # the inspector's min TTC reuses its prediction's paths (an exit-bound HDV's lane change
    # among them, which the metric leaves out): the same number as the metric on its own
    ego = on_approach("ego", 0, 1, 40.0, 10.0, exit_arm=2)
    hdvs = [on_ring("a", -140.0, 0, 15.0), on_ring("b", -150.0, 1, 12.0, exit_arm=1),
            on_ring("c", -60.0, 0, 9.0, accel=-2.0)]  # fmt: skip
    ttc = time_to_collision(ego, hdvs, G)
    assert 1.0 < ttc < 2.0  # "a" crosses the ego's entry
    for action in (LL, IDLE, LR, FASTER, SLOWER):
        assert decide(ego, hdvs, action, 10.0).min_ttc_s == ttc


def test_stop_line_gap() -> None:
    assert stop_line_gap(entering_ego(dist=45.0), G) == pytest.approx(45.0 - CFG.port_end_distance)
    assert stop_line_gap(entering_ego(dist=CFG.port_end_distance - 0.5), G) == pytest.approx(-0.5)
    assert stop_line_gap(entering_ego(dist=CFG.port_end_distance - 3.0), G) is None
    assert stop_line_gap(on_ring("ego", 0.0, 0, 10.0), G) is None


def test_decision_is_a_frozen_record_and_repeatable() -> None:
    ego, hdv = entering_ego(), on_ring("h", -165.0, 0, 20.0)
    a, b = decide(ego, [hdv], FASTER, 10.0), decide(ego, [hdv], FASTER, 10.0)
    assert a == b
    assert 0.0 <= a.safety_margin <= math.pi / 2
    with pytest.raises(FrozenInstanceError):
        a.action = FASTER  # type: ignore[misc]


def test_inspector_config_validation_and_from_dict() -> None:
    cfg = config_from_dict(
        InspectorConfig, {"horizon_steps": 3, "target_speeds": [0, 10, 20], "idm": {"a_max": 2.0}}
    )
    assert cfg.horizon_steps == 3 and cfg.target_speeds == (0.0, 10.0, 20.0)
    assert cfg.idm.a_max == 2.0
    for bad in ({"horizon_steps": -1}, {"substeps": 0}, {"position_reference": "rear"},
                {"target_speeds": (10.0, 5.0)}, {"d_safe": 0.0}):  # fmt: skip
        with pytest.raises(ValueError):
            InspectorConfig(**bad)
    with pytest.raises(ValueError):
        decide(entering_ego(), [], 7, 10.0)


@pytest.mark.skipif(not NET.is_file(), reason="the SUMO network has not been generated")
def test_port_geometry_matches_the_network() -> None:
    """The inspector's port constants are measured from the generated network: keep them so."""
    sumolib = pytest.importorskip("sumolib")
    net = sumolib.net.readNet(str(NET))
    for arm in range(G.n_arms):
        axis = G.arm_angle(arm)
        for lane in (0, 1):
            x, y = net.getEdge(f"in{arm}").getLanes()[lane].getShape()[-1]
            along = x * math.cos(axis) + y * math.sin(axis)
            side = -x * math.sin(axis) + y * math.cos(axis)
            assert along == pytest.approx(CFG.port_end_distance, abs=0.05)
            assert side == pytest.approx(port_lane_offset(G, lane), abs=0.05)
            shape = net.getEdge(f"ring_m{arm}").getLanes()[lane].getShape()
            start = math.degrees(math.atan2(shape[0][1], shape[0][0]) - axis)
            end = math.degrees(G.arm_angle(arm + 1) - math.atan2(shape[-1][1], shape[-1][0]))
            assert (start + 180.0) % 360.0 - 180.0 == pytest.approx(
                CFG.entry_join_deg[lane], abs=0.1
            )
            assert (end + 180.0) % 360.0 - 180.0 == pytest.approx(CFG.exit_split_deg[lane], abs=0.1)


def test_alg1_literal_lets_the_planners_lane_lead_when_the_q_values_are_close() -> None:
    ego = entering_ego()
    q = [0.9, 0.0, 0.0, 1.0, 0.0]  # LANE_LEFT nearly as good as FASTER for the policy
    leads = decide(ego, [], FASTER, 10.0, q_values=q, planner_lane=1)
    assert leads.priority[0] == FASTER and leads.action == FASTER and not leads.overridden
    literal = replace(CFG, policy_leads=False)
    dec = decide(ego, [], FASTER, 10.0, q_values=q, planner_lane=1, cfg=literal)
    # score: LANE_LEFT 0.9 + 0.5 (planner's lane) + 0.3 * 10 / 25 - 0.2 = 1.32 > FASTER's 1.18
    assert dec.priority[0] == LL and dec.action == LL and dec.overridden
    assert dec.priority == priority_list(
        ego, G, literal, policy_action=FASTER, target_speed=10.0, q_values=q, planner_lane=1
    )
