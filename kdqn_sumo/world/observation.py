"""The environment's observation (``kdqn_sumo.env``'s module docstring, "Observation Space"): the
ego's own features, then the K nearest vehicles within ``obs_range`` in the ego's frame, every
value scaled into [-1, 1]. Pure: built from the vehicle records, no SUMO.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from kdqn_sumo.world.geometry import RoundaboutGeometry, wrap_angle
from kdqn_sumo.world.records import Road, VehicleState

EGO_FEATURES = 8  # x, y, speed, cos/sin heading, remaining route, cos/sin of the target arm
NEIGHBOUR_FEATURES = 5  # presence, forward, left, relative speed, relative heading


class ObservationConfig(Protocol):
    """What the observation reads of the environment's configuration (``EnvConfig``)."""

    geometry: RoundaboutGeometry
    v_max: float  # [m/s] speed normalization
    route_scale: float  # [m] remaining-route normaliser
    n_neighbours: int  # K
    obs_range: float  # [m]
    observe_lane: bool  # the ego's lane as one more ego feature (not the paper's state)
    observe_emergency: bool  # one more feature per neighbour: 1 for an emergency vehicle


def lane_feature(ego: VehicleState) -> float:
    """``observe_lane``: 0 on the right entrance / outlet lane or the outer ring lane, 1 on the
    left / inner one (SUMO's lane index on the ring's junction lanes, where ``ring_lane`` is not
    known)."""
    if ego.road is Road.RING and ego.ring_lane is not None:
        return float(ego.ring_lane)
    return float(min(max(ego.lane_index, 0), 1))


class Observer:
    """The observation of one environment's configuration: :attr:`shape`, :meth:`observe`."""

    def __init__(self, cfg: ObservationConfig) -> None:
        self.cfg = cfg
        self.geo = cfg.geometry
        self._position_scale = self.geo.outer_radius + self.geo.arm_length  # [m]
        self._ego_features = EGO_FEATURES + int(cfg.observe_lane)
        self._slot = NEIGHBOUR_FEATURES + int(cfg.observe_emergency)  # features per neighbour
        self.shape = (self._ego_features + self._slot * cfg.n_neighbours,)

    def observe(
        self, ego: VehicleState | None, neighbours: Sequence[VehicleState], exit_arm: int
    ) -> np.ndarray:
        """The observation of ``ego`` among ``neighbours``, going to arm ``exit_arm`` (zeros
        without an ego)."""
        cfg = self.cfg
        obs = np.zeros(self.shape, dtype=np.float32)
        if ego is None:
            return obs
        s = self._position_scale
        target = self.geo.arm_angle(exit_arm)
        remaining = self.geo.remaining_route(ego.x, ego.y, ego.road, ego.arm, exit_arm)
        obs[0:EGO_FEATURES] = (
            ego.x / s,
            ego.y / s,
            ego.speed / cfg.v_max,
            math.cos(ego.heading),
            math.sin(ego.heading),
            remaining / cfg.route_scale,
            math.cos(target),
            math.sin(target),
        )
        ch, sh = math.cos(ego.heading), math.sin(ego.heading)
        near = sorted(
            ((ego.distance_to(n), n) for n in neighbours),
            key=lambda t: t[0],
        )
        if cfg.observe_lane:
            obs[EGO_FEATURES] = lane_feature(ego)
        row = self._ego_features
        for d, n in near[: cfg.n_neighbours]:
            if d > cfg.obs_range:
                break
            dx, dy = n.x - ego.x, n.y - ego.y
            obs[row : row + 5] = (
                1.0,
                (dx * ch + dy * sh) / cfg.obs_range,
                (-dx * sh + dy * ch) / cfg.obs_range,
                (n.speed - ego.speed) / cfg.v_max,
                wrap_angle(n.heading - ego.heading) / math.pi,
            )
            if cfg.observe_emergency:
                obs[row + 5] = float(n.emergency)
            row += self._slot
        np.clip(obs, -1.0, 1.0, out=obs)
        return obs


__all__ = ["EGO_FEATURES", "NEIGHBOUR_FEATURES", "ObservationConfig", "Observer", "lane_feature"]
