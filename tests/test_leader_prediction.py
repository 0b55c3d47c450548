"""HDV hypotheses that see their leader (issue 30, item 2): a queue ahead is foreseen."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scenes import G, on_approach, on_ring

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.leaders import behind_leaders, can_bind, leaders
from kdqn_sumo.safety.prediction import Forecast, speed_profile
from kdqn_sumo.world.idm import IdmConfig

CFG = InspectorConfig(leader_reach=50.0)  # on (the default is off until issue 30 is measured)
EGO = on_approach("ego", 2, 0, 60.0, 0.0)  # far off, standing: it only anchors the forecast


def _rows(fc: Forecast, vid: str) -> np.ndarray:
    return np.array([i for i, h in enumerate(fc.hyps) if h.vehicle.id == vid])


def test_the_leader_is_the_nearest_vehicle_ahead_in_the_same_lane():
    a = on_ring("a", 0.0, 0, 15.0)
    b = on_ring("b", 40.0, 0, 0.0)  # 40 deg ahead on the outer lane: 18.2 m of arc
    c = on_ring("c", 20.0, 1, 10.0)  # ahead, but on the inner lane
    d = on_ring("d", -30.0, 0, 15.0)  # behind a
    q1 = on_approach("q1", 0, 0, 40.0, 0.0)  # a queue on an entrance: q1 nearest the ring
    q2 = on_approach("q2", 0, 0, 50.0, 5.0)
    q3 = on_approach("q3", 0, 1, 45.0, 5.0)  # the other lane of the same entrance
    found = leaders([a, b, c, d, q1, q2, q3], G, reach=50.0)
    r = G.lane_radius(0)
    assert found[0][0] == 1 and found[0][1] == pytest.approx(np.radians(40) * r - 4.7)
    assert found[3] == (0, pytest.approx(np.radians(30) * r - 4.7))
    assert found[5] == (4, pytest.approx(10.0 - 4.7))
    assert 1 not in found and 2 not in found and 4 not in found and 6 not in found
    assert leaders([a, b], G, reach=13.0) == {}  # 13.5 m: beyond the reach
    assert leaders([a, b], G, reach=0.0) == {}


def test_an_hdv_closing_on_a_standing_queue_is_predicted_to_stop_behind_it():
    follower = on_ring("f", 0.0, 0, 15.0)
    queue = on_ring("q", 50.0, 0, 0.0)  # 50 deg: 22 m of bumper gap at 15 m/s
    gap = leaders([follower, queue], G, reach=50.0)[0][1]
    fc = Forecast(EGO, [follower, queue], G, CFG)
    nb = fc.samples()
    rows = _rows(fc, "f")
    behind = [r for r in rows if fc.hyps[r].profile is not None]
    # its constant-speed hypothesis capped behind it (the speeding-up one is not: a queue ahead
    # means braking)
    assert len(behind) == 1 and fc.hyps[behind[0]].accel == 0.0
    for r in behind:
        s, v = nb.s[r], nb.v[r]
        assert gap - 15.0 < s[-1] < gap  # it stops short of the queue, and not absurdly early
        assert v[-1] < 0.5
    # the constant-speed hypothesis stays beside it (both must be clear): 60 m on
    free = [r for r in rows if fc.hyps[r].profile is None and fc.hyps[r].accel == 0.0]
    assert nb.s[free[0], -1] == pytest.approx(15.0 * fc.t[-1])
    off = Forecast(EGO, [follower, queue], G, InspectorConfig())  # the default: off
    assert len(off.hyps) == len(fc.hyps) - 1


def test_a_free_hdv_and_a_far_leader_add_no_hypothesis():
    lone = on_ring("f", 0.0, 0, 15.0)
    far = on_ring("q", 170.0, 0, 15.0)  # 70 m ahead: beyond the reach
    for nbs in ([lone], [lone, far]):
        on = Forecast(EGO, nbs, G, CFG).samples()
        off = Forecast(EGO, nbs, G, dataclasses.replace(CFG, leader_reach=0.0)).samples()
        assert np.array_equal(on.s, off.s) and np.array_equal(on.v, off.v)


def test_a_comfortable_follower_is_not_braked_by_its_leader():
    """At the same speed 30 m behind (beyond IDM's desired gap h* = 2 + 15 x 1.2 = 20 m), no
    hypothesis is added; a slower leader 30 m ahead, closing at 7 m/s, gets one."""
    f = on_ring("f", 0.0, 0, 15.0)
    ahead = np.degrees((30.0 + 4.7) / G.lane_radius(0))
    fc = Forecast(EGO, [f, on_ring("l", ahead, 0, 15.0)], G, CFG)
    assert all(h.profile is None for h in fc.hyps)
    fc = Forecast(EGO, [f, on_ring("l", ahead, 0, 8.0)], G, CFG)
    assert [h.vehicle.id for h in fc.hyps if h.profile is not None] == ["f"]
    assert can_bind(15.0, 0.0, 15.0, 30.0, 8.0, 4.0, CFG.idm)
    assert not can_bind(15.0, 0.0, 15.0, 30.0, 15.0, 4.0, CFG.idm)


def test_behind_leaders_is_the_hypothesis_where_idm_does_not_bind():
    t = np.arange(17) * 0.25
    v0 = np.array([10.0, 10.0])
    acc = np.array([0.0, 2.0])
    v_end = np.array([10.0, 16.0])
    s, v = speed_profile(v0, v_end, np.maximum(np.abs(acc), 1e-6), np.maximum(np.abs(acc), 1e-6), t)
    s2, v2, bound = behind_leaders(s, v, acc, v_end, np.array([500.0, 500.0]), np.array([10.0, 10.0]),
                            t, IdmConfig())  # fmt: skip
    assert not bound.any() and np.array_equal(s2, s) and np.array_equal(v2, v)
    # a standing leader 10 m ahead: brakes (within emergency braking) to a creep towards IDM's
    # standstill gap, never goes backwards
    s3, v3, bound = behind_leaders(s, v, acc, v_end, np.array([10.0, 10.0]), np.array([0.0, 0.0]),
                            t, IdmConfig())  # fmt: skip
    assert bound.all() and (v3[:, -1] < 0.5).all() and (np.diff(s3, axis=1) >= 0.0).all()
    assert (s3[:, -1] < 10.0 - IdmConfig().min_gap + 0.2).all()
    assert (np.diff(v3, axis=1) >= -IdmConfig().emergency_decel * 0.25 - 1e-9).all()
