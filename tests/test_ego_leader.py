"""The ego's own predicted profile respects its leader (issue 30, item 3): the inspector does
not pass an action on a speed the controller cannot drive behind a slower vehicle ahead."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import G, on_approach, on_ring

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.control import idm_follow_command, path_leader
from kdqn_sumo.safety.inspector import inspect
from kdqn_sumo.safety.prediction import Forecast
from kdqn_sumo.world.records import Action

ON = InspectorConfig(ego_leader_reach=50.0)  # the default is off until issue 30 is measured
OFF = InspectorConfig()
FASTER = int(Action.FASTER)
# The class of density L1, seed 2, episode 19 (old world): the ego on the inner ring lane at
# 19 m/s, 42 deg before its exit's split, asks for FASTER (to 25 m/s); a leader 10 m ahead on
# the inner lane drives on at 12 m/s; an HDV on the outer lane, 24 deg behind the ego at 20 m/s.
EGO = on_ring("ego", -60.0, 1, 19.0, exit_arm=1)
LEADER = on_ring("lead", -21.0, 1, 12.0, exit_arm=3)
OUTER = on_ring("h", -84.0, 0, 20.0, exit_arm=3)


def _decide(cfg: InspectorConfig, nbs, ego=EGO, action=FASTER):
    return inspect(ego, nbs, G, cfg, policy_action=action, target_speed=20.0)


def test_the_leader_on_the_path_is_the_inner_lane_vehicle_ahead():
    fc = Forecast(EGO, [LEADER, OUTER], G, ON)
    lead, gap = path_leader(fc, fc.ego_path(0))
    assert lead.id == "lead" and 5.0 < gap < 15.0
    # the HDV on the outer lane behind is on nobody's path ahead
    fc = Forecast(EGO, [OUTER], G, ON)
    assert path_leader(fc, fc.ego_path(0)) is None


def test_faster_behind_a_slow_leader_towards_a_crossing_is_not_passed():
    """Free, FASTER crosses the outer lane ahead of the HDV; held behind its leader (what the
    MPC will drive), the ego reaches the crossing as the HDV does."""
    assert _decide(OFF, [LEADER, OUTER]).reason == "pass"
    held = _decide(ON, [LEADER, OUTER])
    assert held.reason != "pass" and held.overridden
    first = held.assessments[0]
    assert first.action == FASTER and first.kind == "crossing" and first.conflicts == ("h",)


def test_the_leader_alone_holds_nothing_up():
    """The held profile is judged against everybody but the leader it is held behind: with
    nobody else about, FASTER behind the leader passes as before."""
    assert _decide(ON, [LEADER]) == _decide(OFF, [LEADER])
    assert _decide(ON, [LEADER]).reason == "pass"


@pytest.mark.parametrize(
    "nbs",
    [
        [OUTER],  # no leader
        [on_ring("lead", -21.0, 1, 25.0, exit_arm=3), OUTER],  # a leader pulling away
        [on_ring("lead", 60.0, 1, 12.0, exit_arm=3), OUTER],  # beyond the reach
    ],
)
def test_without_a_leader_that_binds_the_decision_is_todays(nbs):
    assert _decide(ON, nbs) == _decide(OFF, nbs)


def test_the_option_changes_some_random_scenes_and_not_the_following():
    """On 200 random ring and approach scenes the option changes some decisions and not all;
    the following command (which finds its leader through path_leader, as before) does not
    read it. (That the default changes nothing is scripts/fixed_seed.py's check.)"""
    rng = np.random.default_rng(7)
    changed = 0
    for _ in range(200):
        if rng.random() < 0.5:
            ego = on_ring("ego", rng.uniform(-180, 180), int(rng.integers(2)), rng.uniform(0, 25),
                          exit_arm=int(rng.integers(4)))  # fmt: skip
        else:
            ego = on_approach("ego", int(rng.integers(4)), int(rng.integers(2)),
                              rng.uniform(30, 70), rng.uniform(0, 15), exit_arm=int(rng.integers(4)))  # fmt: skip
        nbs = [
            on_ring(
                f"n{k}",
                rng.uniform(-180, 180),
                int(rng.integers(2)),
                rng.uniform(0, 25),
                exit_arm=int(rng.integers(4)),
            )  # fmt: skip
            for k in range(int(rng.integers(1, 6)))
        ]
        a = int(rng.integers(5))
        changed += _decide(OFF, nbs, ego, a) != _decide(ON, nbs, ego, a)
        assert idm_follow_command(ego, nbs, G, OFF) == idm_follow_command(ego, nbs, G, ON)
    assert 0 < changed < 200  # the option does change some decisions, and not all


def test_a_negative_reach_is_refused():
    with pytest.raises(ValueError, match="ego_leader_reach must be non-negative"):
        InspectorConfig(ego_leader_reach=-1.0)
