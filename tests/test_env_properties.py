"""Properties of the roundabout environment over many seeds and random action sequences
(Hypothesis), and its refusals of bad calls.

For every seed and action sequence: each observation is finite and inside its Box, the reward
is the sum of its named terms, ``info`` carries every key of INTERFACE.md, an episode always ends
(within its time limit), and the same seed with the same actions gives the same episode.
Episodes are held to 20 s of simulated time so that each example costs well under a second.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kdqn_sumo.env import EnvConfig, RoundaboutEnv
from kdqn_sumo.errors import UserError

INFO_KEYS = {"rewards", "collision", "arrived", "speed", "inspector_override", "mpc_fallback"}
REWARD_TERMS = {"collision", "speed", "lane_change", "headway", "arrival", "low_speed", "time"}
END_REASONS = {"collision", "arrived", "time_limit", "ego_removed"}
EPISODE_S = 20.0  # [s] max_episode_time_s of these tests
MAX_DECISIONS = int(EPISODE_S / (EnvConfig().decision_period * EnvConfig().step_length))

_envs: dict[tuple[str, bool], RoundaboutEnv] = {}


def _env(mode: str, stack: bool) -> RoundaboutEnv:
    """One environment per configuration, reused by every example (SUMO starts once)."""
    key = (mode, stack)
    if key not in _envs:
        _envs[key] = RoundaboutEnv(
            mode=mode, inspector=stack, mpc=stack, max_episode_time_s=EPISODE_S
        )
    return _envs[key]


@pytest.fixture(scope="module", autouse=True)
def _close_envs():
    yield
    for e in _envs.values():
        e.close()
    _envs.clear()


def _episode(env: RoundaboutEnv, seed: int, actions: list[int]) -> list[tuple]:
    """Play ``actions`` (cycled) from ``reset(seed)`` to the end, checking every step."""
    obs, info = env.reset(seed=seed)
    assert env.observation_space.contains(obs) and np.all(np.isfinite(obs))
    trace: list[tuple] = [tuple(obs)]
    for k in range(MAX_DECISIONS + 1):
        obs, reward, terminated, truncated, info = env.step(actions[k % len(actions)])
        assert obs.dtype == np.float32 and np.all(np.isfinite(obs))
        assert env.observation_space.contains(obs), obs
        assert INFO_KEYS <= set(info)
        assert set(info["rewards"]) == REWARD_TERMS
        assert math.isfinite(reward)
        assert reward == pytest.approx(sum(info["rewards"].values()), abs=1e-9)
        assert isinstance(info["collision"], bool) and isinstance(info["arrived"], bool)
        assert info["speed"] >= 0.0
        assert not (terminated and truncated)
        trace.append((tuple(obs), reward, terminated, truncated, info["end_reason"]))
        if terminated or truncated:
            assert info["end_reason"] in END_REASONS, info["end_reason"]
            assert terminated == (info["collision"] or info["arrived"])
            return trace
    raise AssertionError(f"no end after {MAX_DECISIONS + 1} decisions of {EPISODE_S} s")


SEEDS = st.integers(min_value=0, max_value=2**31 - 1)
ACTIONS = st.lists(st.integers(min_value=0, max_value=4), min_size=1, max_size=30)
BOUNDED = settings(
    max_examples=30,
    deadline=None,
    derandomize=True,  # the same examples in every run: CI stays reproducible
    suppress_health_check=[HealthCheck.too_slow],
)


@pytest.mark.parametrize("mode", ["normal", "hard"])
@BOUNDED
@given(seed=SEEDS, actions=ACTIONS)
def test_every_episode_is_well_formed_and_ends_bare(mode: str, seed: int, actions: list[int]):
    _episode(_env(mode, stack=False), seed, actions)


@settings(BOUNDED, max_examples=15)
@given(seed=SEEDS, actions=ACTIONS)
def test_every_episode_is_well_formed_and_ends_with_the_full_stack(seed: int, actions: list[int]):
    _episode(_env("normal", stack=True), seed, actions)


@settings(BOUNDED, max_examples=10)
@given(seed=SEEDS, actions=ACTIONS)
def test_the_same_seed_gives_the_same_episode(seed: int, actions: list[int]):
    env = _env("hard", stack=False)
    assert _episode(env, seed, actions) == _episode(env, seed, actions)


@pytest.mark.slow
@settings(BOUNDED, max_examples=200)
@given(seed=SEEDS, actions=ACTIONS, mode=st.sampled_from(["normal", "hard"]))
def test_many_more_episodes_with_the_full_stack(seed: int, actions: list[int], mode: str):
    _episode(_env(mode, stack=True), seed, actions)


# --- bad calls: a clear exception type and message ------------------------------------------


def test_step_before_reset_and_after_the_end_is_refused():
    env = _env("normal", stack=False)
    fresh = RoundaboutEnv(mode="normal", inspector=False, mpc=False)
    try:
        with pytest.raises(RuntimeError, match=r"call reset\(\) first"):
            fresh.step(1)
    finally:
        fresh.close()
    _episode(env, 5, [3])
    with pytest.raises(RuntimeError, match=r"finished episode: call reset\(\) first"):
        env.step(1)


@pytest.mark.parametrize("action", [-1, 5, 99])
def test_an_out_of_range_action_is_refused(action: int):
    env = _env("normal", stack=False)
    env.reset(seed=1)
    with pytest.raises(ValueError, match=rf"action must be in 0..4, got {action}"):
        env.step(action)
    env.step(1)  # the episode is intact: the bad call changed nothing


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"warp": 1}, "unknown reset option"),
        ({"entry_arm": 1, "exit_arm": 1}, "exit_arm must differ from entry_arm"),
    ],
)
def test_bad_reset_options_are_refused(options: dict, message: str):
    with pytest.raises(ValueError, match=message):
        _env("normal", stack=False).reset(seed=0, options=options)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mode": "extreme"}, "unknown mode"),
        ({"warp_speed": True}, "unknown environment option"),
        ({"horizon": -1}, "horizon must be >= 0"),
        ({"decision_period": 0}, "decision_period"),
        ({"step_length": 0.0}, "step_length"),
        ({"max_episode_time_s": -5.0}, "max_episode_time_s"),
        ({"n_neighbours": -1}, "n_neighbours"),
        ({"obs_range": 0.0}, "obs_range"),
        ({"ego_driver": "robot"}, "ego_driver"),
        ({"target_speeds": (10.0, 5.0)}, "target_speeds"),
        ({"ego_start_distance": 1e6}, "ego_start_distance"),
        ({"gui_delay_ms": -1.0}, "gui_delay_ms"),
        ({"route_file": "/no/such.rou.xml"}, "route file not found"),
        ({"net_file": "/no/such.net.xml"}, "/no/such.net.xml"),
        ({"render_mode": "hologram"}, "render_mode"),
    ],
)
def test_the_constructor_refuses_bad_values_with_a_user_error(kwargs: dict, message: str):
    with pytest.raises(UserError, match=message):
        RoundaboutEnv(**kwargs)
