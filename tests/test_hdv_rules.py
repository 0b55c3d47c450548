"""HDV rules (Sec. IV-A): IDM (eqs. 26-27) and the inner-lane following rule, without SUMO."""

from __future__ import annotations

import pytest
from scenes import on_ring

from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.hdv_rules import inner_lane_speed_caps
from kdqn_sumo.world.idm import IdmConfig, desired_gap, idm_acceleration

GEO = RoundaboutGeometry()


def test_idm_free_road_and_following():
    cfg = IdmConfig()
    assert idm_acceleration(0.0, 20.0, cfg=cfg) == pytest.approx(cfg.a_max)
    assert idm_acceleration(20.0, 20.0, cfg=cfg) == pytest.approx(0.0)
    # equilibrium gap: no acceleration at the desired gap behind an equal-speed leader at v0/2
    v = 10.0
    s_star = desired_gap(v, v, cfg)
    assert s_star == pytest.approx(cfg.min_gap + v * cfg.time_gap)
    acc = idm_acceleration(v, 20.0, gap=s_star, leader_speed=v, cfg=cfg)
    assert acc == pytest.approx(cfg.a_max * (1 - 0.5**4 - 1.0))
    # closing fast on a stopped leader: braking, bounded by the emergency deceleration
    assert idm_acceleration(20.0, 20.0, gap=5.0, leader_speed=0.0, cfg=cfg) == -cfg.emergency_decel
    with pytest.raises(ValueError):
        idm_acceleration(10.0, 20.0, gap=5.0)


def test_inner_lane_hdv_matches_a_slower_vehicle_ahead_on_the_outer_lane():
    follower = on_ring("h_in", 0.0, 1, 18.0)
    leader_outer = on_ring("h_out", 30.0, 0, 9.0)  # 11.5 m ahead along the inner lane
    caps = inner_lane_speed_caps([follower, leader_outer], GEO, lookahead=25.0)
    assert caps == {"h_in": 9.0}


def test_no_cap_when_the_nearest_leader_is_on_the_same_lane_or_far():
    follower = on_ring("h_in", 0.0, 1, 18.0)
    same_lane = on_ring("h_in2", 20.0, 1, 12.0)
    outer_further = on_ring("h_out", 40.0, 0, 5.0)
    # h_in follows h_in2 on its own lane (IDM's job); h_in2 has h_out ahead on the outer lane.
    assert inner_lane_speed_caps([follower, same_lane, outer_further], GEO, 25.0) == {"h_in2": 5.0}
    far = on_ring("h_far", 120.0, 0, 5.0)
    assert inner_lane_speed_caps([follower, far], GEO, 25.0) == {}


def test_outer_lane_hdvs_and_the_ego_get_no_cap():
    outer = on_ring("h_out", 0.0, 0, 18.0)
    ego = on_ring("ego", 0.0, 1, 18.0)
    ahead = on_ring("h_a", 20.0, 0, 5.0)
    assert inner_lane_speed_caps([outer, ego, ahead], GEO, 25.0) == {}
