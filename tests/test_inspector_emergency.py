"""Emergency vehicles (issue 32): the action inspector's response on hand-built scenes (no
SUMO): from behind on the same lane (ring and approach), on the other lane, coming round to the
ego's entry, ahead (no response), beyond reach, and the response off.

Scenes as in test_inspector.py: positions are front bumpers, circulation counter-clockwise,
ring lane 0 the outer (r = 26 m), 1 the inner (r = 22 m); arm 0 points south, arm 2 north.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from scenes import G, on_approach, on_ring

from kdqn_sumo.safety.emergency import emergency_threat
from kdqn_sumo.safety.inspector import Action, InspectorConfig, inspect
from kdqn_sumo.world.records import VEHICLE_LENGTH

CFG = InspectorConfig()
OFF = replace(CFG, emergency_response=False)
LL, IDLE, LR, FASTER, SLOWER = (int(a) for a in Action)


def behind_on_ring(vid: str, ego_deg: float, lane: int, gap: float, speed: float, **kw):
    """A ring vehicle ``gap`` metres (bumper to bumper) behind a point at ``ego_deg`` on
    ``lane``."""
    back = math.degrees((gap + VEHICLE_LENGTH) / G.lane_radius(lane))
    return on_ring(vid, ego_deg - back, lane, speed, **kw)


def decide(ego, nbs, action, target, cfg=CFG):
    return inspect(ego, nbs, G, cfg, policy_action=action, target_speed=target)


def as_hdv(vehicles):
    return [replace(v, emergency=False) for v in vehicles]


def same(a, b) -> bool:
    """Two decisions alike in what the ego does and why."""
    return (a.action, a.follow_idm, a.overridden, a.reason) == (
        b.action,
        b.follow_idm,
        b.overridden,
        b.reason,
    )


def test_from_behind_on_the_same_ring_lane_the_ego_clears_its_path() -> None:
    ego = on_ring("ego", 130.0, 1, 15.0, exit_arm=0)
    ev = behind_on_ring("ev", 130.0, 1, 15.0, 18.0, emergency=True)
    threat = emergency_threat(ego, [ev], G, CFG)
    assert threat is not None and threat.where == "lane" and threat.gap_m == pytest.approx(15.0)
    dec = decide(ego, [ev], IDLE, 15.0)
    assert dec.action == LR and not dec.follow_idm and dec.overridden  # to the outer lane
    assert dec.assessments[0].action == LR  # the lane change that clears it is tried first
    # FASTER would hold it up just as well
    assert decide(ego, [ev], FASTER, 15.0).action == LR
    # The response off, or the same car as an HDV: the inspector as before, which keeps the
    # lane and pulls away from it (FASTER: IDLE would make the HDV brake too hard)
    off = decide(ego, [ev], IDLE, 15.0, OFF)
    assert same(off, decide(ego, as_hdv([ev]), IDLE, 15.0))
    assert off.action == FASTER


def test_from_behind_on_the_same_lane_with_the_other_lane_taken_the_ego_slows() -> None:
    ego = on_ring("ego", 130.0, 1, 15.0, exit_arm=0)
    ev = behind_on_ring("ev", 130.0, 1, 15.0, 18.0, emergency=True)
    beside = on_ring("hdv", 130.0, 0, 15.0)  # abreast on the outer lane: no change there
    dec = decide(ego, [ev, beside], FASTER, 15.0)
    assert dec.action != LR
    assert dec.action == SLOWER or dec.follow_idm  # slowing, never IDLE / FASTER
    kinds = {a.action: a.kind for a in dec.assessments}
    assert kinds[FASTER] == "emergency"
    assert kinds[LR] != "emergency"  # unsafe by the usual checks (the HDV beside)


def test_from_behind_on_the_other_lane_the_ego_does_not_change_into_it() -> None:
    ego = on_ring("ego", 130.0, 0, 15.0, exit_arm=0)  # outer lane
    ev = behind_on_ring("ev", 130.0, 1, 6.0, 22.0, emergency=True)  # inner lane, behind
    threat = emergency_threat(ego, [ev], G, CFG)
    assert threat is not None and threat.where == "other_lane"
    dec = decide(ego, [ev], LL, 15.0)
    assert dec.action != LL and dec.overridden
    assert dec.assessments[0].action == LL and dec.assessments[0].kind == "emergency"
    # keeping its own lane does not hold it up: as before
    assert same(decide(ego, [ev], IDLE, 15.0), decide(ego, as_hdv([ev]), IDLE, 15.0))
    assert same(decide(ego, [ev], LL, 15.0, OFF), decide(ego, as_hdv([ev]), LL, 15.0))


def test_from_behind_on_the_approach_the_ego_changes_to_the_other_entry_lane() -> None:
    ego = on_approach("ego", 0, 0, 55.0, 10.0, exit_arm=2)
    ev = on_approach("ev", 0, 0, 55.0 + VEHICLE_LENGTH + 10.0, 18.0, emergency=True)
    threat = emergency_threat(ego, [ev], G, CFG)
    assert (
        threat is not None
        and threat.where == "lane"
        and threat.gap_m == pytest.approx(10.0, abs=0.2)
    )
    dec = decide(ego, [ev], FASTER, 10.0)
    assert dec.action == LL and dec.overridden
    assert same(decide(ego, [ev], FASTER, 10.0, OFF), decide(ego, as_hdv([ev]), FASTER, 10.0))
    # the other entry lane taken beside it: it waits at its line (IDM following up to it)
    beside = on_approach("hdv", 0, 1, 55.0, 10.0)
    held = decide(ego, [ev, beside], FASTER, 10.0)
    assert held.follow_idm and held.action == IDLE


def test_coming_round_the_ring_to_the_egos_entry_the_ego_waits_at_its_line() -> None:
    ego = on_approach("ego", 0, 0, 45.0, 10.0, exit_arm=2)
    merge = math.degrees(G.merge_angle(0))
    ev = on_ring("ev", merge - math.degrees(30.0 / G.centre_radius), 0, 20.0, emergency=True)
    threat = emergency_threat(ego, [ev], G, CFG)
    assert threat is not None and threat.where == "entry"
    dec = decide(ego, [ev], FASTER, 10.0)
    assert dec.follow_idm and dec.overridden and "emergency vehicle ev" in dec.reason
    assert same(decide(ego, [ev], FASTER, 10.0, OFF), decide(ego, as_hdv([ev]), FASTER, 10.0))


@pytest.mark.parametrize("lane", [0, 1])
def test_ahead_of_the_ego_no_response(lane: int) -> None:
    ego = on_ring("ego", 100.0, lane, 15.0, exit_arm=0)
    ev = on_ring("ev", 100.0 + math.degrees(20.0 / G.lane_radius(lane)), lane, 20.0, emergency=True)
    assert emergency_threat(ego, [ev], G, CFG) is None
    for action in Action:
        a = int(action)
        assert same(decide(ego, [ev], a, 15.0), decide(ego, as_hdv([ev]), a, 15.0))


def test_beyond_reach_no_response_and_closing_in_counts_by_time() -> None:
    ego = on_ring("ego", 130.0, 1, 10.0, exit_arm=0)
    slow = behind_on_ring("ev", 130.0, 1, 30.0, 10.0, emergency=True)  # 30 m, not closing
    assert emergency_threat(ego, [slow], G, CFG) is None
    fast = replace(slow, speed=20.0)  # 30 m at 10 m/s closing: 3 s < 4 s
    assert emergency_threat(ego, [fast], G, CFG).time_s == pytest.approx(3.0)
    assert emergency_threat(ego, [fast], G, OFF) is None


def test_an_emergency_vehicle_about_to_exit_is_on_its_way_to_the_outer_lane() -> None:
    # behind the ego on the inner lane, but its outlet (arm 3) is next: it will move to the
    # outer lane to leave, so the ego changing there would be in its way
    ego = on_ring("ego", 130.0, 1, 15.0, exit_arm=0)
    ev = behind_on_ring("ev", 130.0, 1, 15.0, 18.0, emergency=True, exit_arm=3)
    threat = emergency_threat(ego, [ev], G, CFG)
    assert threat is not None and threat.where == "other_lane"
    dec = decide(ego, [ev], LR, 15.0)
    assert dec.action != LR and dec.assessments[0].kind == "emergency"
    # its outlet a lap away (None: not yet known) or beyond the reach: its own lane
    far = replace(ev, exit_arm=None)
    assert emergency_threat(ego, [far], G, CFG).where == "lane"


def test_one_leaving_by_the_egos_arm_is_out_before_the_egos_entry() -> None:
    ego = on_approach("ego", 0, 0, 45.0, 10.0, exit_arm=2)
    merge = math.degrees(G.merge_angle(0))
    ev = on_ring(
        "ev", merge - math.degrees(30.0 / G.centre_radius), 0, 20.0, emergency=True, exit_arm=0
    )
    assert emergency_threat(ego, [ev], G, CFG) is None
    assert emergency_threat(ego, [replace(ev, exit_arm=1)], G, CFG).where == "entry"
