"""Gap acceptance at the yield line (issue 30, item 1): the critical and follow-up headways on
hand-built scenes, the decisions on a grid of headways, and what the inspector and the
following mode do with a rejected gap."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenes import G, on_approach, on_ring

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.control import idm_follow_command, line_stop_acceleration, stop_line_gap
from kdqn_sumo.safety.gaps import arrival_time, conflict_points, gap_check
from kdqn_sumo.safety.inspector import inspect
from kdqn_sumo.safety.prediction import Forecast
from kdqn_sumo.world.records import Action

ON = InspectorConfig(gap_acceptance=True)  # off by default until issue 30 is measured
OFF = InspectorConfig()
R0 = G.lane_radius(0)
BUFFER = 0.5 * 1.8 + ON.margin_longitudinal  # [m] the conflict area around the point (ego width)


def test_arrival_time_matches_the_kinematics():
    assert arrival_time(10.0, 0.0, 10.0, 25.0) == pytest.approx(2.5)
    assert arrival_time(0.0, 2.0, 10.0, 4.0) == pytest.approx(2.0)  # s = t^2 within the ramp
    assert arrival_time(0.0, 2.0, 10.0, 45.0) == pytest.approx(5.0 + 20.0 / 10.0)  # 25 m ramp
    assert arrival_time(10.0, -5.0, 0.0, 9.0) == pytest.approx((10.0 - math.sqrt(10.0)) / 5.0)
    assert arrival_time(10.0, -5.0, 0.0, 11.0) == math.inf  # stops after 10 m
    assert arrival_time(0.0, 0.0, 0.0, 1.0) == math.inf and arrival_time(5.0, 0.0, 5.0, -1.0) == 0


def _entry(lane: int, speed: float = 8.0):
    ego = on_approach("ego", 0, lane, 40.0, speed, exit_arm=2)
    return ego, stop_line_gap(ego, G, ON)


def test_conflict_points_are_where_the_entry_meets_each_ring_lane():
    """The right entry lane merges into the outer lane; the left one crosses the outer lane,
    then joins the inner one; the inner lane's exit crosses the outer lane."""
    for lane, lanes in ((0, [0]), (1, [0, 1])):
        ego, line = _entry(lane)
        fc = Forecast(ego, [], G, ON)
        pts = conflict_points(fc, fc.ego_path(0), line)
        assert [ln for ln, _, _ in pts] == lanes
        # downstream of the arm's axis (-90 deg), before the join (about 17-19 deg past it)
        assert all(-90.0 < math.degrees(th) < -70.0 for _, th, _ in pts)
    ego = on_ring("ego", 50.0, 1, 8.0, exit_arm=2)
    fc = Forecast(ego, [], G, ON)
    pts = conflict_points(fc, fc.ego_path(0), stop_line_gap(ego, G, ON))
    assert [ln for ln, _, _ in pts] == [0] and 70.0 < math.degrees(pts[0][1]) < 90.0


@pytest.mark.parametrize(("lane", "t_c"), [(0, 4.62), (1, 4.29)])
def test_the_lag_a_driver_accepts_on_a_grid_of_headways(lane, t_c):
    """One HDV at 20 m/s (its desired speed: one hypothesis) on the outer lane, placed so that
    it reaches the conflict point from 0.2 to 6 s after the ego reaches its line (the ego at
    8 m/s, 12 m short of it): the gap is accepted exactly when that lag is at least t_c (right
    entry lane 4.62 s, left 4.29 s)."""
    ego, line = _entry(lane)
    fc0 = Forecast(ego, [], G, ON)
    row = fc0.ego_path(0)
    (_, theta, _), *_ = conflict_points(fc0, row, line)
    t_line = arrival_time(8.0, ON.ego_accel, 20.0, line)
    for lag in np.arange(0.2, 6.0, 0.3):
        d_front = (t_line + lag) * 20.0 + BUFFER  # [m] of arc from its front to the point
        hdv = on_ring("h", math.degrees(theta - d_front / R0), 0, 20.0, exit_arm=1)
        assert ego.distance_to(hdv) <= ON.d_safe  # the inspector sees it
        fc = Forecast(ego, [hdv], G, ON)
        verdict = gap_check(fc, row, line, (8.0, ON.ego_accel, 20.0), critical_headway=t_c)
        assert verdict.t_line == pytest.approx(t_line)
        assert verdict.accepted == (lag >= t_c - 1e-9), lag
        if not verdict.accepted:
            assert verdict.blocker == "h" and verdict.why == "lag"


def test_a_vehicle_gone_before_the_ego_arrives_and_one_that_is_not():
    """An HDV that clears the conflict point at least gap_pass_s (1 s) before the ego reaches
    its line is no obstacle; one that clears it later is ("clear"); one that leaves by an exit
    before the point, or drives on the inner lane, does not conflict with the right lane."""
    ego, line = _entry(0)
    fc0 = Forecast(ego, [], G, ON)
    row = fc0.ego_path(0)
    ((_, theta, _),) = conflict_points(fc0, row, line)
    t_line = arrival_time(8.0, ON.ego_accel, 20.0, line)
    prof = (8.0, ON.ego_accel, 20.0)

    def at(d_front, lane=0, exit_arm=1, v=20.0):
        return on_ring("h", math.degrees(theta - d_front / R0), lane, v, exit_arm=exit_arm)

    def check(hdv):
        return gap_check(Forecast(ego, [hdv], G, ON), row, line, prof, critical_headway=4.62)

    # clears (rear + buffer past the point) at t_line - 1.2 s, then t_line - 0.5 s
    for before, ok in ((1.2, True), (0.5, False)):
        d_front = (t_line - before) * 20.0 - 4.7 - BUFFER
        v = check(at(d_front))
        assert v.accepted == ok and (ok or v.why == "clear")
    close = (t_line + 1.0) * 20.0  # a lag of about 1 s: rejected on the outer lane ...
    assert not check(at(close)).accepted
    assert check(at(close, lane=1)).accepted  # ... but not on the inner one
    assert check(at(close, exit_arm=0)).accepted  # ... nor leaving by arm 0 before the point


def test_the_follow_up_headway_behind_a_vehicle_entering_ahead():
    """A car 8 m ahead on the same entrance lane crosses the line first: the ego may reach the
    line no sooner than t_f (3.19 s) after it."""
    ego, line = _entry(0, speed=8.0)
    ahead = on_approach("l", 0, 0, 28.0, 8.0, exit_arm=1)  # its front 8 m from the line
    fc = Forecast(ego, [ahead], G, ON)
    row = fc.ego_path(0)
    lead = (ahead, 40.0 - 28.0 - 4.7)  # bumper-to-bumper gap
    prof = (8.0, ON.ego_accel, 20.0)
    v = gap_check(fc, row, line, prof, critical_headway=4.62, leader=lead)
    assert not v.accepted and v.why == "follow-up" and v.blocker == "l"
    # the same car at 15 m/s with its front 5 m past the line, still in the entry (0.3 s ago:
    # the ego, 1.2 s from the line, would follow 1.5 s after it); 40 m past it, it is a ring
    # vehicle beyond the entry and not in the ego's queue
    fast = on_approach("l", 0, 0, 28.0, 15.0)
    for past, ok in ((5.0, False), (40.0, True)):
        gone = (fast, line + past - 4.7)
        assert gap_check(fc, row, line, prof, critical_headway=4.62, leader=gone).accepted == ok


def test_a_stop_short_of_the_line_is_always_accepted():
    ego, line = _entry(0)
    fc = Forecast(ego, [on_ring("h", -100.0, 0, 15.0, exit_arm=3)], G, ON)
    v = gap_check(fc, fc.ego_path(0), line, (8.0, -4.5, 0.0), critical_headway=4.62)
    assert v.accepted and v.t_line == math.inf


# The inspector and the following mode, with a 2 s lag on the outer lane: clear of the ego's
# predicted box (no overlap within the horizon), but a gap no driver takes.
def _scene():
    ego, line = _entry(0, speed=8.0)
    fc0 = Forecast(ego, [], G, ON)
    ((_, theta, _),) = conflict_points(fc0, fc0.ego_path(0), line)
    t_line = arrival_time(8.0, ON.ego_accel, 20.0, line)
    d_front = (t_line + 2.5) * 15.0 + BUFFER
    return ego, on_ring("h", math.degrees(theta - d_front / R0), 0, 15.0, exit_arm=1)


def test_the_inspector_does_not_pass_an_action_into_a_rejected_gap():
    ego, hdv = _scene()
    off = inspect(ego, [hdv], G, OFF, policy_action=int(Action.FASTER), target_speed=15.0)
    assert off.reason == "pass"
    on = inspect(ego, [hdv], G, ON, policy_action=int(Action.FASTER), target_speed=15.0)
    assert on.follow_idm and on.overridden  # it yields at the line: IDM following
    assert on.assessments[0].kind == "gap" and on.assessments[0].conflicts == ("h",)


def test_the_following_mode_waits_at_the_line_for_an_accepted_gap():
    ego, hdv = _scene()
    a_off = idm_follow_command(ego, [hdv], G, OFF)
    a_on = idm_follow_command(ego, [hdv], G, ON)
    assert a_off > 0.0  # the IDM command is clear of the HDV's predicted box
    assert a_on == pytest.approx(min(line_stop_acceleration(ego, G, ON), a_off))
    assert a_on < 0.0
    # with nobody about, the same command either way
    assert idm_follow_command(ego, [], G, ON) == idm_follow_command(ego, [], G, OFF)


def test_bad_headways_are_refused():
    with pytest.raises(ValueError, match="critical_headway_s needs two values"):
        InspectorConfig(critical_headway_s=(4.6,))
    with pytest.raises(ValueError, match="follow_up_headway_s must be non-negative"):
        InspectorConfig(follow_up_headway_s=-1.0)


def test_the_inner_lane_exit_waits_for_an_hdv_alongside_on_the_outer_lane():
    """The class of the test bed's hard-mode always-FASTER collision on the corrected world
    (seed 500000, episode 583): the ego on the inner lane 24 deg before its exit's line at
    7.4 m/s, an HDV on the outer lane 13 deg ahead of it at 13.8 m/s, driving on past the exit.
    Free of the predicted box (FASTER passed and the ego cut behind it; the HDV braked and
    they met in the exit junction), but the HDV is not clear of the crossing 1 s before the
    ego reaches its line. 40 deg ahead it is."""
    ego = on_ring("ego", 47.0, 1, 7.4, exit_arm=2)
    fc0 = Forecast(ego, [], G, ON)
    row, line = fc0.ego_path(0), stop_line_gap(ego, G, ON)
    prof = (7.4, ON.ego_accel, 20.0)
    for ahead, ok in ((13.0, False), (40.0, True)):
        hdv = on_ring("h", 47.0 + ahead, 0, 13.8, exit_arm=0)
        v = gap_check(Forecast(ego, [hdv], G, ON), row, line, prof, critical_headway=2.0)
        assert v.accepted == ok and (ok or v.why == "clear")
    hdv = on_ring("h", 60.0, 0, 13.8, exit_arm=0)
    faster = inspect(ego, [hdv], G, ON, policy_action=int(Action.FASTER), target_speed=20.0)
    assert faster.reason != "pass" and faster.assessments[0].kind == "gap"


def test_no_creeping_into_a_junction_lane_an_hdv_is_about_to_use():
    """Issue 30, item 4 (the class of the test bed's random-policy collisions, old world
    episode 695 and corrected world 386: the ego standing with its front just over its line,
    the following mode rolling it on into the entry junction beside an HDV that starts or
    changes lanes there). The ego stands 0.3 m past its line at arm 1; an HDV on the inner
    lane 16 deg upstream at 4 m/s leaves by arm 2, so it may change to the outer lane now:
    without gap acceptance the following mode drives off (the IDM command is clear of its
    predicted boxes), with it the ego stays at the line."""
    ego = on_approach("ego", 1, 0, 27.7, 0.0, exit_arm=3)
    hdv = on_ring("h", -16.0, 1, 4.0, exit_arm=2)
    assert stop_line_gap(ego, G, ON) < 0.0  # over the line, within the tolerance
    assert idm_follow_command(ego, [hdv], G, OFF) > 1.0
    assert idm_follow_command(ego, [hdv], G, ON) <= 0.0
