"""The pieces the environment is made of, without SUMO: the trip draw of reset, the HDVs'
inner-lane rule as applied, the observation, the physical world's lane limit, the meta-action
recorded while following."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenes import on_ring

from kdqn_sumo.env import EnvConfig
from kdqn_sumo.safety.layer import FASTER, IDLE, SLOWER, Decision, OverrideMark
from kdqn_sumo.world.episode_start import draw_trip
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.hdv_rules import InnerLaneRule
from kdqn_sumo.world.lanes import LaneInfo, lane_limited_speed
from kdqn_sumo.world.observation import EGO_FEATURES, Observer
from kdqn_sumo.world.records import Road

GEO = RoundaboutGeometry()


def test_draw_trip_draws_all_three_whatever_is_given() -> None:
    drawn = draw_trip(np.random.default_rng(3), 4, None, None, None)
    assert drawn[0] != drawn[1] and drawn[2] in (0, 1)
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    assert draw_trip(rng_a, 4, 2, 3, 1) == (2, 3, 1)
    draw_trip(rng_b, 4, None, None, None)
    assert rng_a.integers(1 << 30) == rng_b.integers(1 << 30)  # the same draws consumed
    with pytest.raises(ValueError, match="exit_arm must differ"):
        draw_trip(np.random.default_rng(0), 4, 1, 5, None)


def test_inner_lane_rule_sets_the_binding_caps_and_lifts_those_no_longer_needed() -> None:
    rule = InnerLaneRule(GEO, lookahead=25.0)
    calls: list[tuple[str, float]] = []
    follower = on_ring("h_in", 0.0, 1, 18.0)
    rule.apply([follower, on_ring("h_out", 30.0, 0, 9.0)], lambda v, s: calls.append((v, s)))
    assert calls == [("h_in", 9.0)]
    calls.clear()
    rule.apply([follower, on_ring("h_out", 120.0, 0, 9.0)], lambda v, s: calls.append((v, s)))
    assert calls == [("h_in", -1.0)]  # SUMO's own speed again
    calls.clear()
    rule.reset()
    rule.apply([follower], lambda v, s: calls.append((v, s)))
    assert calls == []


def test_observation_is_zero_without_an_ego_and_lists_the_nearest_first() -> None:
    cfg = EnvConfig(n_neighbours=2)
    obs = Observer(cfg)
    assert obs.shape == (EGO_FEATURES + 10,)
    assert not obs.observe(None, [], exit_arm=1).any()
    ego = on_ring("ego", 0.0, 0, 10.0)
    near, far = on_ring("a", 20.0, 0, 12.0), on_ring("b", 60.0, 1, 8.0)
    out = obs.observe(ego, [far, near], exit_arm=1)
    assert out.dtype == np.float32 and np.all(np.abs(out) <= 1.0)
    assert out[EGO_FEATURES] == 1.0 and out[EGO_FEATURES + 5] == 1.0
    assert out[EGO_FEATURES + 3] == pytest.approx(2.0 / cfg.v_max)  # the nearer one first


def test_lane_limited_speed_anticipates_the_lanes_ahead_and_brakes_within_the_limit() -> None:
    lane = LaneInfo(Road.RING, None, 0, 0, False, max_speed=10.0)
    assert lane_limited_speed(8.0, lane, [], 6.0, 0.1) == 8.0
    assert lane_limited_speed(12.0, lane, [], 6.0, 0.1) == pytest.approx(11.4)  # 6 m/s^2
    # 5 m/s in 4 m: cap sqrt(25 + 2 * 3 * 4) = 7 m/s
    assert lane_limited_speed(7.2, None, [(4.0, 5.0)], 6.0, 0.1) == pytest.approx(7.0)
    assert lane_limited_speed(30.0, None, [], 6.0, 0.1) == 30.0 and math.isinf(
        LaneInfo(Road.RING, None, 0, 0, False).max_ground_speed
    )


def test_the_meta_action_of_a_following_decision() -> None:
    follow = Decision(chosen=3, applied=IDLE, follow_idm=True, overridden=True)
    assert follow.executed(-1.5, 1.0) == SLOWER
    assert follow.executed(1.0, 1.0) == FASTER
    assert follow.executed(0.5, 1.0) == IDLE
    assert Decision(chosen=3, applied=4).executed(5.0, 1.0) == 4  # not following: as applied
    assert OverrideMark(1.0, 0.0, 0.0, 0, 1, False).label == "LANE_LEFT -> IDLE"
