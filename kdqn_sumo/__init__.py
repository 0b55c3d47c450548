"""kdqn_sumo: K-DQN roundabout driving on Eclipse SUMO.

Importing the package registers the gymnasium id ``kdqn_sumo/Roundabout-v0``.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"
ENV_ID = "kdqn_sumo/Roundabout-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="kdqn_sumo.env:RoundaboutEnv")
