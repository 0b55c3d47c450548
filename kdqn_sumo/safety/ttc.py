"""The min-TTC metric (``min_ttc_s`` of the per-episode CSV): the inspector's prediction model
(:mod:`kdqn_sumo.safety.prediction`) at constant speeds, bare rectangles.

:func:`kdqn_sumo.safety.inspector.inspect` reports it with its decision; without the inspector
the environment calls :func:`time_to_collision` itself. It samples every SUMO step, finer than
the inspector's prediction (whose expanded rectangles cover the gaps between its samples).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.prediction import Forecast, Paths, evaluate_paths, overlaps
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.records import VehicleState


def time_to_collision(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig | None = None,
    *,
    forecast: Forecast | None = None,
) -> float:
    """The scene's time to collision [s]: when the ego and a neighbour would first touch.

    Every vehicle within ``d_safe`` keeps its current speed along its path (the ego along its
    route to ``exit_arm``, keeping its lane); plain 4.7 m x 2.1 m rectangles (no margin);
    sampled every ``ttc_step_s`` up to ``ttc_horizon_s``. ``inf`` when no contact
    within the horizon, 0 when they already touch. It does not depend on T_n, so it is
    comparable across the sweep and with the inspector switched off;
    :func:`kdqn_sumo.safety.inspector.inspect` reports the same number as ``min_ttc_s``, and
    passes its ``forecast`` of the scene (:class:`~kdqn_sumo.safety.prediction.Forecast`), whose
    paths it reads: the ego's keeping its lane, the neighbours' in theirs.
    """
    cfg = cfg or InspectorConfig()
    fc = forecast if forecast is not None else Forecast(ego, neighbours, geometry, cfg)
    nbs = fc.nbs
    if not nbs:
        return math.inf
    # The constant-speed case of predict, without its speed profiles, tail check and expanded
    # boundary, every ttc_step_s.
    n = math.ceil(cfg.ttc_horizon_s / cfg.ttc_step_s - 1e-9)
    t = np.arange(n + 1, dtype=float) * cfg.ttc_step_s
    paths = Paths.of([fc.ego_path(0), *(fc.path(n) for n in nbs)])
    v = np.array([max(ego.speed, 0.0), *(max(n.speed, 0.0) for n in nbs)], dtype=float)
    z, u, _ = evaluate_paths(paths, v[:, None] * t[None, :])
    n_half = (
        np.array([0.5 * n.length for n in nbs], dtype=float).reshape(-1, 1),
        np.array([0.5 * n.width for n in nbs], dtype=float).reshape(-1, 1),
    )
    touch = overlaps(z[:1], u[:1], (0.5 * ego.length, 0.5 * ego.width), z[1:], u[1:], n_half)[0]
    hit = touch[0].any(axis=0)
    return float(t[np.argmax(hit)]) if hit.any() else math.inf
