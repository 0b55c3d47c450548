"""One prediction per scene (issue 28, item 4): a Forecast computes each path, the hypotheses and
their samples once, and the inspector, the min-TTC metric, IDM following and the MPC reading it
decide exactly as each would on its own prediction. Hand-built scenes, no SUMO."""

from __future__ import annotations

import pytest

import kdqn_sumo.safety.prediction as prediction
from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.control import idm_follow_command
from kdqn_sumo.safety.inspector import inspect
from kdqn_sumo.safety.prediction import Forecast
from kdqn_sumo.safety.ttc import time_to_collision
from kdqn_sumo.world.records import Action
from tests.scenes import G, on_approach, on_ring

CFG = InspectorConfig()


def _scene():
    """The ego on an approach about to enter, HDVs circulating past its entry on both lanes,
    one braking (two hypotheses), one on the inner lane before its exit (a lane-change one)."""
    ego = on_approach("ego", 0, 0, 40.0, 10.0, exit_arm=2)
    nbs = [
        on_ring("a", -40.0, 0, 12.0),
        on_ring("b", -60.0, 1, 18.0, accel=-2.0),
        on_ring("c", 20.0, 1, 15.0, exit_arm=1),
        on_approach("d", 0, 0, 52.0, 9.0),
        on_approach("far", 2, 0, 90.0, 10.0),  # about 130 m away: beyond D_safe (80 m)
    ]
    return ego, nbs


@pytest.fixture
def path_calls(monkeypatch):
    """Every path_of call the forecast makes, as (vehicle id, lane shift, exit arm)."""
    calls: list[tuple[str, int, int | None]] = []
    real = prediction.path_of

    def counting(v, geometry, cfg, *, lane_shift=0, exit_arm=None, ports=None):
        calls.append((v.id, lane_shift, exit_arm))
        return real(v, geometry, cfg, lane_shift=lane_shift, exit_arm=exit_arm, ports=ports)

    monkeypatch.setattr(prediction, "path_of", counting)
    return calls


def test_a_shared_forecast_makes_every_path_once(path_calls) -> None:
    ego, nbs = _scene()
    fc = Forecast(ego, nbs, G, CFG)
    for action in range(len(Action)):
        inspect(ego, nbs, G, CFG, policy_action=action, target_speed=10.0, forecast=fc)
    idm_follow_command(ego, nbs, G, CFG, forecast=fc)
    time_to_collision(ego, nbs, G, CFG, forecast=fc)
    assert path_calls, "the scene has neighbours to predict"
    assert len(path_calls) == len(set(path_calls))  # none twice
    assert "far" not in {vid for vid, _, _ in path_calls}  # beyond D_safe: not predicted
    assert fc.samples() is fc.samples()  # the hypotheses sampled once


def test_without_a_shared_forecast_each_reader_predicts_again(path_calls) -> None:
    ego, nbs = _scene()
    inspect(ego, nbs, G, CFG, policy_action=int(Action.FASTER), target_speed=10.0)
    idm_follow_command(ego, nbs, G, CFG)
    assert len(path_calls) > len(set(path_calls))  # what sharing saves


@pytest.mark.parametrize("action", range(len(Action)))
def test_readers_of_a_shared_forecast_decide_as_on_their_own(action: int) -> None:
    ego, nbs = _scene()
    alone = inspect(ego, nbs, G, CFG, policy_action=action, target_speed=10.0)
    follow_alone = idm_follow_command(ego, nbs, G, CFG)
    ttc_alone = time_to_collision(ego, nbs, G, CFG)
    fc = Forecast(ego, nbs, G, CFG)
    follow = idm_follow_command(ego, nbs, G, CFG, forecast=fc)  # (the samples made here)
    shared = inspect(ego, nbs, G, CFG, policy_action=action, target_speed=10.0, forecast=fc)
    assert shared == alone
    assert follow == follow_alone
    assert time_to_collision(ego, nbs, G, CFG, forecast=fc) == ttc_alone
    assert len(fc.hyps) > len(fc.nbs)  # the braking HDV and the inner-lane one: extra futures


def test_a_forecast_path_is_path_of() -> None:
    ego, nbs = _scene()
    fc = Forecast(ego, nbs, G, CFG)
    for v in nbs:
        assert fc.path(v) == prediction.path_of(v, G, CFG, exit_arm=v.exit_arm)
        assert fc.path(v, 0, None) == prediction.path_of(v, G, CFG, exit_arm=None)
    assert fc.ego_path(1) == prediction.path_of(ego, G, CFG, lane_shift=1, exit_arm=2)
