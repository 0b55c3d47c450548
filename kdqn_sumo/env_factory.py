"""The environment factory shared by training, evaluation and the benchmarks (CleanRL's
``make_env``): one way to build the roundabout, or any registered gymnasium id with a Box
observation and Discrete actions (``train --env CartPole-v1``)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from kdqn_sumo.errors import UserError


def make_env(env_id: str, seed: int, **kwargs: Any) -> gym.Env:
    """Build ``env_id`` as training and evaluation both do.

    The observation is flattened to 1-D if needed; ``seed`` seeds the spaces' own samplers (the
    episodes themselves are seeded by ``reset(seed=...)``).

    Raises:
        UserError: unknown id, environment that cannot be built, or unsupported spaces.
    """
    try:
        env = gym.make(env_id, **kwargs)
    except gym.error.Error as exc:
        raise UserError(f"cannot make environment {env_id!r}: {exc}") from None
    except ModuleNotFoundError as exc:
        raise UserError(f"cannot make environment {env_id!r}: missing module {exc.name}") from None
    if not isinstance(env.action_space, gym.spaces.Discrete):
        env.close()
        raise UserError(f"{env_id}: the action space must be Discrete, got {env.action_space}")
    if not isinstance(env.observation_space, gym.spaces.Box):
        env.close()
        raise UserError(
            f"{env_id}: the observation space must be a Box, got {env.observation_space}"
        )
    if len(env.observation_space.shape) != 1:
        env = gym.wrappers.FlattenObservation(env)
    env.action_space.seed(seed)
    env.observation_space.seed(seed)
    return env


def space_dims(env: gym.Env) -> tuple[int, int]:
    """(observation size, number of actions)."""
    return int(np.prod(env.observation_space.shape)), int(env.action_space.n)
