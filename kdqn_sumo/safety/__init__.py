"""The safety layer and the low-level control: what stands between the policy and the car.

The route planner (Alg. 1), the one prediction model of where everyone will be, the action
inspector on it (Alg. 2), the min-TTC metric, the MPC (Alg. 3) with its recorded and synthetic
scenes, and the IDM-following, PID and target-speed commands. Pure functions over the world's
records: nothing here talks to SUMO, except :class:`kdqn_sumo.safety.layer.SafetyLayer`, which
puts them together for the environment and reads (the ego's road and lane, the edges' vehicle
counts) and sets (the ego's route) through the adapter it is given.

Modules in the order they build on each other (no import cycle): ``config`` (the inspector's
configuration) -> ``prediction`` -> ``actions`` -> ``conflicts``, ``ttc`` -> ``control`` ->
``inspector`` -> ``layer``; ``planner`` below them all; ``mpc_problem`` -> ``speed_control``,
``mpc_casadi`` (with ``jit_cc``) -> ``mpc`` on ``config`` and ``prediction``.

Imports: the top-level helpers (``kdqn_sumo.errors``, ``kdqn_sumo.io``, ``kdqn_sumo.config``),
``kdqn_sumo.world`` and itself; nothing of ``learning``, ``cli`` or the environment
(``tests/test_layers.py`` checks it).
"""
