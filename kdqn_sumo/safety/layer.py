"""The safety-efficiency layer (paper Sec. IV-V) as one object: what stands between the policy's
action and the ego's speed command.

Once per decision, :meth:`SafetyLayer.decide` re-plans the route (the modified BFS of eqs. 32-35,
on live vehicle counts), asks the planner for its lane (Sec. IV-B) and the action inspector for
its verdict on the policy's action (Alg. 1 and 2); the policy's Q-values come in as an argument.
Every SUMO step, :meth:`SafetyLayer.command` gives the ego's longitudinal acceleration: the
inspector's IDM following (Alg. 2), the MPC (Alg. 3) on the lane it predicts the ego on, or,
without the MPC, the target speed within the ego's limits.

The decision logic is the pure functions of the modules below; the layer keeps their state
between calls (the route, the planner's lane, the held following command and MPC path) and reads
and commands the simulation only through the adapter it is given: the ego's road and the edges'
vehicle counts for the planner, the ego's lane for the inspector, the ego's route.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.control import idm_follow_command
from kdqn_sumo.safety.inspector import InspectorDecision, inspect
from kdqn_sumo.safety.mpc import MpcConfig, MpcController, PathSpec
from kdqn_sumo.safety.planner import PlannerConfig, RoadGraph, plan_route, preferred_lane
from kdqn_sumo.safety.prediction import Forecast, port_geometry
from kdqn_sumo.safety.ttc import time_to_collision
from kdqn_sumo.world.geometry import RoundaboutGeometry, ccw_delta
from kdqn_sumo.world.idm import IdmConfig
from kdqn_sumo.world.records import Action, Road, VehicleState
from kdqn_sumo.world.scenario import ring_path
from kdqn_sumo.world.sumo_adapter import VAR_LANE as _LANE

if TYPE_CHECKING:
    from kdqn_sumo.world.sumo_adapter import SumoAdapter

ACTION_NAMES = tuple(a.name for a in Action)
LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = (int(a) for a in Action)

# What the layer calls when it needs the scene of this SUMO step: the ego's state and its
# neighbours, read afresh (the env's, which also keeps them for its observation).
SceneReader = Callable[[], tuple[VehicleState, Sequence[VehicleState]]]


@dataclass(slots=True)
class Decision:
    """What :meth:`SafetyLayer.decide` settled for one decision."""

    chosen: int  # the policy's action
    applied: int  # the action executed (the inspector's replacement; IDLE while following)
    follow_idm: bool = False  # the inspector's IDM following for this decision (Alg. 2)
    overridden: bool = False  # the inspector changed the policy's action
    min_ttc: float = math.inf  # [s] the scene's time to collision

    def executed(self, dv: float, meta_action_dv: float) -> int:
        """The action the learners record: the one applied (the inspector may have replaced
        the policy's), or while following IDM the meta-action the decision amounts to: SLOWER
        if the ego's speed changed by ``dv`` [m/s] <= -``meta_action_dv`` over the decision,
        FASTER if by >= ``meta_action_dv``, else IDLE."""
        if not self.follow_idm:
            return self.applied
        if dv <= -meta_action_dv:
            return SLOWER
        return FASTER if dv >= meta_action_dv else IDLE


@dataclass(frozen=True, slots=True)
class OverrideMark:
    """Where and how the action inspector last replaced the policy's action (for drawing)."""

    time_s: float  # [s] episode time of the decision
    x: float  # [m] the ego's position when the inspector decided
    y: float  # [m]
    chosen: int  # the policy's action
    applied: int  # the action executed instead (IDLE when following)
    follow_idm: bool  # the replacement was IDM following (Alg. 2)

    @property
    def label(self) -> str:
        applied = "IDM follow" if self.follow_idm else ACTION_NAMES[self.applied]
        return f"{ACTION_NAMES[self.chosen]} -> {applied}"


class SafetyLayer:
    """The route planner, the action inspector and the low-level controller of one env.

    Args:
        adapter: the simulation (read for the planner and the inspector; the ego's route set).
        geometry: the roundabout.
        graph: the road graph the planner searches (from the network file).
        inspector_config: the inspector's parameters, aligned with the env's (T_n, target
            speeds, the ego's braking).
        planner_config: the planner's.
        mpc_config: the MPC's, its limits aligned with the ego's; None: no MPC (the target speed
            is applied directly within the limits).
        planner: re-plan the route and give the inspector the planner's lane.
        inspector: inspect the policy's actions (off: only the scene's min TTC is measured).
        follow_period: [steps] the IDM following re-evaluated every this many SUMO steps.
        accel_max, decel_max: [m/s^2] the ego's acceleration and braking limits.
        step_length: [s] one SUMO step.
    """

    def __init__(
        self,
        adapter: SumoAdapter,
        geometry: RoundaboutGeometry,
        graph: RoadGraph,
        inspector_config: InspectorConfig,
        planner_config: PlannerConfig,
        mpc_config: MpcConfig | None,
        *,
        planner: bool,
        inspector: bool,
        follow_period: int,
        accel_max: float,
        decel_max: float,
        step_length: float,
    ) -> None:
        self.adapter = adapter
        self.geo = geometry
        self.graph = graph
        self.inspector_config = inspector_config
        self.planner_config = planner_config
        self.mpc_config = mpc_config
        self.planner = planner
        self.inspector = inspector
        self.follow_period = follow_period
        self.accel_max = accel_max  # [m/s^2]
        self.decel_max = decel_max  # [m/s^2]
        self.dt = step_length  # [s]
        # (its neighbour prediction is the inspector's path model, on this roundabout)
        self.mpc = (
            MpcController(mpc_config, geometry, inspector_config)
            if mpc_config is not None
            else None
        )
        self._route: list[str] | None = None  # the ego's planned edges
        self._target_outlet = ""
        self.planned_lane: int | None = None  # the planner's lane at the last decision
        self.last_override: OverrideMark | None = None  # the inspector's last override (drawn)
        self.mpc_solves = 0  # the MPC's solves in this decision (held results not counted)
        self._follow_acc: float | None = None  # [m/s^2] the IDM following's held command
        self._mpc_held_path: PathSpec | None = None  # the lane of the MPC's last solve
        # The prediction of the scene last read (ego, neighbours, its Forecast): made once and
        # read by the inspector, the min-TTC metric, the IDM following and the MPC alike.
        self._forecast: tuple[VehicleState, Sequence[VehicleState], Forecast] | None = None

    @classmethod
    def for_ego(
        cls,
        adapter: SumoAdapter,
        geometry: RoundaboutGeometry,
        graph: RoadGraph,
        inspector_config: InspectorConfig,
        planner_config: PlannerConfig,
        mpc_config: MpcConfig | None,
        *,
        planner: bool,
        inspector: bool,
        horizon: int,
        target_speeds: Sequence[float],
        idm: IdmConfig,
        v_max: float,
        accel_max: float,
        decel_max: float,
        step_length: float,
        follow_period: int,
    ) -> SafetyLayer:
        """The layer for an ego with these limits: the inspector's T_n (``horizon``), target
        speeds, IDM and braking (``decel_max`` [m/s^2]), the MPC's step and limits (``v_max``
        [m/s] at most, ``accel_max``, ``decel_max``), aligned with them; the rest as in
        :class:`SafetyLayer`."""
        inspector_config = replace(
            inspector_config,
            horizon_steps=horizon,
            target_speeds=tuple(target_speeds),
            idm=idm,
            ego_brake_max=decel_max,
        )
        if mpc_config is not None:
            mpc_config = replace(
                mpc_config,
                sim_step=step_length,
                v_max=min(mpc_config.v_max, v_max),
                a_min=-decel_max,
                a_max=accel_max,
            )
        return cls(
            adapter, geometry, graph, inspector_config, planner_config, mpc_config,
            planner=planner, inspector=inspector, follow_period=follow_period,
            accel_max=accel_max, decel_max=decel_max, step_length=step_length,
        )  # fmt: skip

    @property
    def route(self) -> list[str] | None:
        """The ego's route as planned (edge ids), None before the first episode."""
        return self._route

    def reset(self, entry: int, exit_: int) -> None:
        """A new episode: the ego from arm ``entry`` to arm ``exit_`` on the shortest route."""
        self._target_outlet = f"out{exit_}"
        self._follow_acc = None
        self._route = ring_path(self.geo, entry, exit_, start_on_ring=False)
        if self.mpc is not None:
            self.mpc.reset()
        self._mpc_held_path = None
        self._forecast = None
        self.planned_lane = None
        self.last_override = None

    def forecast(self, ego: VehicleState, neighbours: Sequence[VehicleState]) -> Forecast:
        """The prediction of this scene (:class:`~kdqn_sumo.safety.prediction.Forecast`),
        made once per scene read: the same ``ego`` and ``neighbours`` objects (the adapter's
        of one SUMO step) get the same forecast, e.g. the inspector's at the decision and the
        IDM following's or the MPC's first command after it."""
        held = self._forecast
        if held is not None and held[0] is ego and held[1] is neighbours:
            return held[2]
        fc = Forecast(ego, neighbours, self.geo, self.inspector_config)
        self._forecast = (ego, neighbours, fc)
        return fc

    # --- once per decision ------------------------------------------------------------------

    def decide(
        self,
        action: int,
        ego: VehicleState | None,
        neighbours: Sequence[VehicleState],
        *,
        preferences: np.ndarray | None,
        target_speed: float,
        entry_arm: int,
        time_s: float = 0.0,
    ) -> Decision:
        """The route plan (eqs. 32-35) and the inspector's verdict on the policy's ``action``
        (Alg. 2), or, without the inspector, only the scene's time to collision.

        Args:
            action: the policy's action (0..4, highway-env order).
            ego: the ego's state (its ``exit_arm`` set); None without an ego.
            neighbours: the other vehicles now.
            preferences: the policy's Q-values for this decision (P_t's order), or None.
            target_speed: [m/s] the target speed before the action.
            entry_arm: the arm the ego entered by (the planner's initial lane).
            time_s: [s] the episode's time (recorded with an override, for drawing).
        """
        out = Decision(chosen=action, applied=action)
        if self.planner:
            self._replan()
        decision = self._inspect(action, ego, neighbours, preferences, target_speed, entry_arm)
        if decision is not None:
            out.applied, out.follow_idm, out.overridden = (
                decision.action,
                decision.follow_idm,
                decision.overridden,
            )
            out.min_ttc = decision.min_ttc_s
            if out.overridden:
                self.last_override = OverrideMark(
                    time_s, ego.x, ego.y, action, out.applied, out.follow_idm
                )
        elif ego is not None:
            out.min_ttc = time_to_collision(
                ego, neighbours, self.geo, self.inspector_config,
                forecast=self.forecast(ego, neighbours),
            )  # fmt: skip
        self._follow_acc = None
        self.mpc_solves = 0
        return out

    def _inspect(
        self,
        action: int,
        ego: VehicleState,
        neighbours: Sequence[VehicleState],
        preferences: np.ndarray | None,
        target_speed: float,
        entry_arm: int,
    ) -> InspectorDecision | None:
        """The planner's lane and the inspector once per decision (Alg. 1 and 2), or None when
        the inspector is off."""
        if not self.inspector:
            return None
        lane = (
            preferred_lane(ego, neighbours, self.geo, self.planner_config, entry_arm=entry_arm)
            if self.planner
            else None
        )
        self.planned_lane = lane
        here = self.adapter.lane_info(self._ego_lane_id())
        return inspect(
            ego,
            neighbours,
            self.geo,
            self.inspector_config,
            policy_action=action,
            target_speed=target_speed,
            q_values=preferences,
            planner_lane=lane,
            lane_changes=here is not None and not here.internal,
            forecast=self.forecast(ego, neighbours),
        )

    def _replan(self) -> None:
        """The modified BFS (eqs. 32-35) on live vehicle counts; SUMO's route follows the plan."""
        current = self.adapter.ego_road()
        if current.startswith(":") or current == self._target_outlet:
            return
        counts = self.adapter.edge_vehicle_counts([e.id for e in self.graph.edges])
        plan = plan_route(self.graph, current, self._target_outlet, counts, self.planner_config)
        if plan != self._route:
            self.adapter.set_ego_route(plan)
            self._route = plan

    def _ego_lane_id(self) -> str:
        raw = self.adapter.ego_raw()
        return raw[_LANE] if raw else ""

    # --- every SUMO step --------------------------------------------------------------------

    def command(
        self,
        v_target: float,
        follow_idm: bool,
        *,
        step: int,
        ego: VehicleState,
        neighbours: Sequence[VehicleState],
        v_ground: float,
        read_scene: SceneReader,
    ) -> tuple[float, int]:
        """Longitudinal acceleration [m/s^2] for this SUMO step, and whether the MPC fell back
        (once per solve).

        Args:
            v_target: [m/s] the target speed.
            follow_idm: the inspector's IDM following mode (Alg. 2) for this decision.
            step: the episode's SUMO step count (the following's period).
            ego, neighbours: the scene as last read (the MPC's, between its solves).
            v_ground: [m/s] the ego's speed over the ground (the controller's own state).
            read_scene: reads the scene afresh, when a new command is computed.
        """
        fell_back = 0
        if follow_idm:  # the inspector's IDM following mode (Alg. 2)
            if self._follow_acc is None or step % self.follow_period == 0:
                ego, neighbours = read_scene()
                self._follow_acc = idm_follow_command(
                    ego, neighbours, self.geo, self.inspector_config,
                    forecast=self.forecast(ego, neighbours),
                )  # fmt: skip
            a = self._follow_acc
        elif self.mpc is not None:
            forecast = None
            if self.mpc.will_solve(v_target):
                ego, neighbours = read_scene()
                self._mpc_held_path = self._mpc_path(ego)
                forecast = self.forecast(ego, neighbours)
            res = self.mpc.control(ego, v_target, neighbours, self._mpc_held_path, forecast)
            a = res.u
            fell_back = int(res.fallback and not res.held)
            self.mpc_solves += int(not res.held)
        else:
            a = (v_target - v_ground) / self.dt
        return min(self.accel_max, max(-self.decel_max, float(a))), fell_back

    def _mpc_path(self, ego: VehicleState):
        """The lane the MPC's prediction follows: the ring lane, or the straight arm; on an
        approach, the ring lane it feeds once the ego is within the MPC's look-ahead of it."""
        if ego.road is Road.RING and ego.ring_lane is not None:
            return PathSpec.ring(
                self.geo.lane_radius(ego.ring_lane), leave_s=self._ring_left_in(ego)
            )
        if ego.road is Road.APPROACH:
            lane = min(max(ego.lane_index, 0), 1)
            reach = ego.speed * self.mpc_config.n_p * self.mpc_config.dt
            if ego.radius - self.geo.lane_radius(lane) < reach:
                return PathSpec.ring(self.geo.lane_radius(lane))
        return PathSpec.straight(ego.x, ego.y, ego.heading)

    def _ring_left_in(self, ego: VehicleState) -> float:
        """How far [m] along its ring lane the ego drives before its exit leaves that lane
        (where the inspector's prediction starts its exit connection)."""
        if ego.exit_arm is None or ego.ring_lane is None:
            return math.inf
        icfg = self.inspector_config
        ports = port_geometry(
            self.geo, icfg.port_end_distance, icfg.entry_join_deg, icfg.exit_split_deg
        )
        d = ccw_delta(math.atan2(ego.y, ego.x), ports.split[ego.exit_arm][ego.ring_lane])
        return 0.0 if d > 1.5 * math.pi else self.geo.lane_radius(ego.ring_lane) * d


__all__ = ["ACTION_NAMES", "Decision", "OverrideMark", "SafetyLayer", "SceneReader"]
