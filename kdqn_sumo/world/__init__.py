"""The world: the roundabout as SUMO simulates it, and what is measured in it.

The SUMO adapter (the only module that talks to libsumo / traci), the geometry of the ring, the
demand of each mode, the HDVs' rules and their IDM, the vehicle records every layer reads, SUMO's
traffic measures, the per-episode metrics and CSV, and the pictures of the network and vehicles;
for the environment: the start of each episode (``episode_start``: where the HDVs and the ego are
put, through the adapter), its files (``episode_files``) and the observation (``observation``).

Imports: only the top-level helpers (``kdqn_sumo.errors``, ``kdqn_sumo.io``, ``kdqn_sumo.config``)
and itself; nothing of ``safety``, ``learning``, ``cli`` or the environment
(``tests/test_layers.py`` checks it).
"""
