"""Replay memories (kdqn_sumo/learning/replay.py)."""

from __future__ import annotations

from kdqn_sumo.learning import learner
from kdqn_sumo.learning.replay import ReplayMemory


def test_the_learner_still_exports_the_replay_memory() -> None:
    assert learner.ReplayMemory is ReplayMemory
