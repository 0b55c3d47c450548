"""What a high-level action does to the ego's plan (Alg. 1), as the inspector predicts it: the
lane it ends in (:func:`lane_after`), the target speed it sets (:func:`target_speed_after`) and
the path the prediction follows (:func:`ego_path`). Pure, no SUMO; below the min-TTC metric,
the following command and the inspector, which all predict the ego with it.
"""

from __future__ import annotations

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.prediction import current_lane, path_of
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.records import Action, VehicleState

LANE_SHIFT = {Action.LANE_LEFT: 1, Action.LANE_RIGHT: -1}  # change of the lane index
_LANE_SHIFT = LANE_SHIFT  # (the name this module's functions read)


def lane_after(ego: VehicleState, action: int, geometry: RoundaboutGeometry) -> int:
    """The lane index after ``action`` (an impossible lane change keeps the lane)."""
    lane = current_lane(ego, geometry)
    target = lane + _LANE_SHIFT.get(Action(action), 0)
    return target if target in (0, 1) else lane


def target_speed_after(target_speed: float, action: int, cfg: InspectorConfig) -> float:
    """The target speed [m/s] after ``action``: FASTER / SLOWER move one step along
    ``cfg.target_speeds`` from the grid value nearest ``target_speed``; other actions keep it."""
    shift = {Action.FASTER: 1, Action.SLOWER: -1}.get(Action(action), 0)
    if not shift:
        return float(target_speed)
    grid = cfg.target_speeds
    i = min(range(len(grid)), key=lambda k: (abs(grid[k] - target_speed), k))
    return grid[min(max(i + shift, 0), len(grid) - 1)]


def ego_path(
    ego: VehicleState, action: int, geometry: RoundaboutGeometry, cfg: InspectorConfig
) -> tuple[float, ...]:
    shift = lane_after(ego, action, geometry) - current_lane(ego, geometry)
    return path_of(ego, geometry, cfg, lane_shift=shift, exit_arm=ego.exit_arm)


__all__ = ["LANE_SHIFT", "ego_path", "lane_after", "target_speed_after"]
