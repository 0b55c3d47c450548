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

from kdqn_sumo.safety.actions import ego_path
from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.prediction import Paths, evaluate_paths, near, overlaps, path_of
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.records import Action, VehicleState


def time_to_collision(
    ego: VehicleState,
    neighbours: Iterable[VehicleState],
    geometry: RoundaboutGeometry,
    cfg: InspectorConfig | None = None,
    *,
    ego_row: tuple[float, ...] | None = None,
    rows: dict[tuple[str, int], tuple[float, ...]] | None = None,
) -> float:
    """The scene's time to collision [s]: when the ego and a neighbour would first touch.

    Every vehicle within ``d_safe`` keeps its current speed along its path (the ego along its
    route to ``exit_arm``, keeping its lane); plain 4.7 m x 2.1 m rectangles (no margin);
    sampled every ``ttc_step_s`` up to ``ttc_horizon_s``. ``inf`` when no contact
    within the horizon, 0 when they already touch. It does not depend on T_n, so it is
    comparable across the sweep and with the inspector switched off;
    :func:`kdqn_sumo.safety.inspector.inspect` reports the same number as ``min_ttc_s``, and
    passes the paths its prediction has built for this scene: ``ego_row`` (the ego's path
    keeping its lane) and ``rows`` (the neighbours' by (id, lane shift), as
    :func:`kdqn_sumo.safety.prediction.predict` caches them); those missing are built here.
    """
    cfg = cfg or InspectorConfig()
    nbs = near(ego, neighbours, cfg.d_safe)
    if not nbs:
        return math.inf
    # The constant-speed case of predict, without its speed profiles, tail check and expanded
    # boundary, every ttc_step_s.
    n = math.ceil(cfg.ttc_horizon_s / cfg.ttc_step_s - 1e-9)
    t = np.arange(n + 1, dtype=float) * cfg.ttc_step_s
    rows = {} if rows is None else rows
    for n in nbs:
        if (n.id, 0) not in rows:
            rows[(n.id, 0)] = path_of(n, geometry, cfg, exit_arm=n.exit_arm)
    if ego_row is None:
        ego_row = ego_path(ego, int(Action.IDLE), geometry, cfg)
    paths = Paths.of([ego_row, *(rows[(n.id, 0)] for n in nbs)])
    v = np.array([max(ego.speed, 0.0), *(max(n.speed, 0.0) for n in nbs)], dtype=float)
    z, u, _ = evaluate_paths(paths, v[:, None] * t[None, :])
    n_half = (
        np.array([0.5 * n.length for n in nbs], dtype=float).reshape(-1, 1),
        np.array([0.5 * n.width for n in nbs], dtype=float).reshape(-1, 1),
    )
    touch = overlaps(z[:1], u[:1], (0.5 * ego.length, 0.5 * ego.width), z[1:], u[1:], n_half)[0]
    hit = touch[0].any(axis=0)
    return float(t[np.argmax(hit)]) if hit.any() else math.inf
