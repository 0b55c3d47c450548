"""Learning: the agents, on any gymnasium environment with a Box observation and Discrete actions.

The KAN (Sec. III-B), the K-DQN / DQN learner with its training loop and checkpoints, the
on-policy benchmarks PPO, A2C and ACKTR, and K-FAC for ACKTR. They see the roundabout only
through gymnasium's interface (``train --env CartPole-v1`` trains the same code).

Imports: the top-level helpers (``kdqn_sumo.errors``, ``kdqn_sumo.io``, ``kdqn_sumo.config``),
the world's per-episode metrics (``kdqn_sumo.world.metrics``: every episode is one CSV row) and
itself; nothing of ``safety``, ``cli`` or the environment (``tests/test_layers.py`` checks it).
"""
