"""The roundabout environment on SUMO (paper Sec. III-C), registered as ``kdqn_sumo/Roundabout-v0``.

Description:
    An ego vehicle, driven by our controller through libsumo, crosses a two-lane, four-arm
    roundabout with circulating and merging HDVs (SUMO's IDM, entry yield, the paper's inner-lane
    rule). It starts on an entrance approach and must leave by its target outlet.

Action Space:
    ``Discrete(5)`` in highway-env's order: ``0 LANE_LEFT`` (towards the inner lane),
    ``1 IDLE``, ``2 LANE_RIGHT`` (towards the outer lane), ``3 FASTER``, ``4 SLOWER``. FASTER and
    SLOWER move the target speed one step along ``EnvConfig.target_speeds``; a lane change that
    is impossible (no lane on that side, or inside a junction) does nothing. One action lasts
    ``decision_period`` SUMO steps; the low-level controller (the MPC, or with ``mpc=False``
    direct target-speed tracking within the ego's acceleration limits) runs every step.

Observation Space:
    ``Box(-1, 1, (8 + 5 K,), float32)``: the ego's position (x, y) / ``position_scale``, speed /
    ``v_max``, cos and sin of its heading; where it is going: the route still to drive to its
    target outlet / ``route_scale`` (:meth:`RoundaboutGeometry.remaining_route`: along the
    approach, then around the ring to the exit's diverge point; 0 on the outlet) and the cos and
    sin of the target arm's polar angle; then for the K nearest vehicles within ``obs_range``,
    nearest first: presence flag, relative position in the ego's frame (forward, left) /
    ``obs_range``, relative speed / ``v_max``, relative heading / pi. Absent rows are zero.
    With ``observe_lane`` (not the paper's state), ``(9 + 5 K,)``: the ego's lane (0 right /
    outer, 1 left / inner) follows the eight ego features. With ``observe_emergency``, six
    features per neighbour: the sixth is 1 for an emergency vehicle (``(8 + 6 K,)``).

Rewards:
    Eq. 11, r = w1 r_c + w2 r_s + w3 r_lc + w4 r_h + w5 r_a, plus the low-speed penalty of
    Sec. IV-C; ``info["rewards"]`` holds each weighted term by name and the reward is their sum.
    ``time`` is not the paper's: ``-RewardConfig.time_cost`` per second (0 by default).

Starting State:
    ``n_circulating`` HDVs (normal 6, hard 10) placed at random on the ring and spread by a
    random warm-up, merging flows from every entrance, the ego ``ego_start_distance`` before its
    entrance on a random lane; entry and exit arms random (or set by ``options``/config); all
    drawn from the episode's seed.

Episode End:
    ``terminated`` on a collision of the ego or on reaching the target outlet; ``truncated`` at
    ``max_episode_time_s`` or when SUMO removes the ego or fails (``info["end_reason"]``).

Rendering:
    ``render_mode="rgb_array"``: :meth:`render` returns an (H, W, 3) uint8 drawing of the scene
    (the network's lanes, every vehicle as an oriented box, the ego's planned route and lane, the
    inspector's last override); ``"human"`` shows the same drawing in a matplotlib window after
    every step. Rendering only reads the simulation: an episode is the same with or without it.
    ``gui=True`` runs the simulation in sumo-gui instead of headless libsumo (the same episode).

Parts: this module is the gymnasium shell (the config, the spaces, reset / step / render /
close, the reward, the episode's end, ``info``). The safety layer (the planner, the inspector,
the MPC and the IDM following) is :class:`kdqn_sumo.safety.layer.SafetyLayer`; the start of an
episode :mod:`kdqn_sumo.world.episode_start`; the observation :mod:`kdqn_sumo.world.observation`;
the route file and SUMO's outputs :mod:`kdqn_sumo.world.episode_files`; the simulator itself
:class:`kdqn_sumo.world.sumo_adapter.SumoAdapter`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from kdqn_sumo.config import HORIZON_STEPS
from kdqn_sumo.errors import SimulationError, UserError
from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.layer import ACTION_NAMES, Decision, OverrideMark, SafetyLayer  # noqa: F401
from kdqn_sumo.safety.mpc import MpcConfig, MpcController
from kdqn_sumo.safety.planner import PlannerConfig, RoadGraph
from kdqn_sumo.world.episode_files import (  # noqa: F401  (importable from here, as before)
    DEFAULT_NET,
    SUMO_LOG_SUFFIX,
    SUMO_OUTPUT_KINDS,
    EpisodeFiles,
    default_route_file,
    episode_output_prefix,
)
from kdqn_sumo.world.episode_start import EGO_FOLLOWER_CHECK_M, EpisodeStart, draw_trip  # noqa: F401
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.hdv_rules import InnerLaneRule
from kdqn_sumo.world.idm import IdmConfig
from kdqn_sumo.world.lanes import lane_limited_speed
from kdqn_sumo.world.observation import EGO_FEATURES, Observer  # noqa: F401
from kdqn_sumo.world.records import Action, Road, VehicleState
from kdqn_sumo.world.scenario import ScenarioConfig, check_demand, demand, scenario_for
from kdqn_sumo.world.sumo_adapter import EGO_ID, CommandError, SumoAdapter
from kdqn_sumo.world.sumo_adapter import VAR_LANE as _LANE
from kdqn_sumo.world.sumo_adapter import VAR_ROAD as _ROAD

if TYPE_CHECKING:
    from kdqn_sumo.world.drawing import Scene

LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = (int(a) for a in Action)


@dataclass(frozen=True, slots=True)
class RewardConfig:
    """Eq. 11 and the low-speed penalty of Sec. IV-C."""

    w_collision: float = 1.0  # w1 (paper)
    w_speed: float = 0.3  # w2 (paper)
    w_lane_change: float = 0.2  # w3 (paper)
    w_headway: float = 0.3  # w4 (paper)
    w_arrival: float = 0.2  # w5 (paper)
    collision: float = -100.0  # r_c on a collision (paper)
    lane_change: float = -10.0  # r_lc per lane change (paper)
    arrival: float = 200.0  # r_a on reaching the target exit (paper)
    headway_ref: float = 1.0  # [s] r_h = -min(1, headway_ref / time headway): 0 at ample headway
    low_speed_threshold: float = 5.0  # [m/s] the "expected speed" of Sec. IV-C (not given)
    low_speed_time: float = 3.0  # [s] below it for longer than this is penalized (paper)
    low_speed_penalty: float = -1.0  # per decision while the condition holds
    # Not the paper's: a cost per second on the road (0 = eq. 11 as published). Eq. 11's speed
    # term summed over a trip is w2 * distance / v_max, fixed by the route, so the paper's reward
    # values arriving sooner only through the discount; this term makes every second count
    # (`--time-cost`, issue 10's "what would change it").
    time_cost: float = 0.0  # [1/s] reward -time_cost per second of the decision


@dataclass(frozen=True, slots=True)
class EnvConfig:
    """Everything that defines an environment instance. Variants via ``dataclasses.replace``."""

    mode: str = "normal"  # "normal" or "hard" (paper Fig. 5): a named preset of the demand
    # Demand overrides of the mode's preset (traffic-density studies): circulating HDVs at the
    # ego's start, and merging HDVs per entrance [veh/h]; None keeps the preset's.
    hdvs: int | None = None
    merge_rate_veh_h: float | None = None
    # SUMO's emergency vehicles (vClass "emergency", blue-light device) per entrance [veh/h],
    # routed as the merging HDVs (issue 32); 0: none, the route file as before.
    emergency_rate_veh_h: float = 0.0
    # "paper": the paper's ring, no curve-speed cap (HDVs circulate at 20 m/s); "physical": every
    # lane's speed capped at 5.5 m/s^2 of lateral acceleration (sumo_net.generate.WORLDS)
    world: str = "paper"
    # The HDVs' driver: "paper" (SUMO's defaults for the junction model and lane changes) or
    # "calibrated" (kdqn_sumo.world.scenario.HDV_DRIVERS: entry capacity nearer HCM 2010's)
    hdv_driver: str = "paper"
    net_file: str = ""  # "" = the committed network of the world (sumo_net/roundabout*.net.xml)
    route_file: str = ""  # "" = the committed scenarios/<mode>[_<hdv_driver>].rou.xml
    geometry: RoundaboutGeometry = field(default_factory=RoundaboutGeometry)
    idm: IdmConfig = field(default_factory=IdmConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    # Time: SUMO steps of 0.1 s resolve a 20 m/s car to 2 m per step (collision checks need it);
    # the policy acts at 1 Hz like highway-env's roundabout-v0, the controller runs every step.
    step_length: float = 0.1  # [s] SUMO step
    decision_period: int = 10  # [steps] one action lasts 10 steps = 1 s
    max_episode_time_s: float = (
        60.0  # [s] truncation (a crossing takes 10-40 s; waits at busy entries)
    )
    # Ego
    ego_start_distance: float = 60.0  # [m] from the ego's start to the end of its entrance
    ego_initial_speed: float = 10.0  # [m/s]
    ego_accel_max: float = 3.0  # [m/s^2]
    ego_decel_max: float = 6.0  # [m/s^2] braking limit of the controller
    target_speeds: tuple[float, ...] = (
        0.0,
        5.0,
        10.0,
        15.0,
        20.0,
        25.0,
    )  # [m/s] FASTER/SLOWER grid
    v_max: float = 25.0  # [m/s] speed normalization, r_s = v / v_max
    entry_arm: int | None = None  # None = random per episode
    exit_arm: int | None = None  # None = random per episode (1 to 3 arms after the entry)
    # Observation
    n_neighbours: int = 6  # K
    obs_range: float = 100.0  # [m]
    route_scale: float = 250.0  # [m] remaining-route normaliser (longest route: about 210 m)
    # Not the paper's state: the ego's lane (0 the right entrance / outlet lane or the outer ring
    # lane, 1 the left / inner) as one more ego feature after the eight. The position shows it
    # only as 4 m in 128 m, yet the entrance lane decides most of a trip's time (issue 10).
    observe_lane: bool = False
    # Not the paper's state either: one more feature per neighbour slot, 1 for an emergency
    # vehicle (SUMO's vClass "emergency"), 0 else (issue 32).
    observe_emergency: bool = False
    # HDVs
    inner_rule_lookahead: float = 25.0  # [m] reach of the inner-lane following rule
    # Who drives the ego: "agent" (the actions, through our controller, SUMO's checks off) or
    # "sumo" (SUMO's own IDM and right-of-way rules; actions are ignored: the `idm` reference).
    ego_driver: str = "agent"
    # Safety layer and controller (the ablations of Sec. VI)
    inspector: bool = True
    mpc: bool = True
    # The route planner (Sec. IV-B): the modified BFS re-run every decision and the lane choice
    # that leads P_t; off, the route stays the shortest and the inspector has no planner lane.
    planner: bool = True
    # The inspector's response to an emergency vehicle approaching from behind (issue 32;
    # InspectorConfig.emergency_*); off: it is predicted and checked as an HDV.
    emergency_response: bool = True
    mpc_config: MpcConfig = field(default_factory=MpcConfig)  # the env aligns its limits
    horizon: int = HORIZON_STEPS  # T_n, the inspector's prediction steps (paper's best)
    follow_period: int = (
        3  # [steps] the IDM following of Alg. 2 re-evaluated every 0.3 s (as the MPC)
    )
    # A decision spent in the inspector's IDM following (Alg. 2) is recorded for the learners as
    # the meta-action it amounts to: SLOWER if the ego's speed fell by at least this much over
    # the decision, FASTER if it rose by as much, else IDLE (info["action_executed"]).
    meta_action_dv: float = 1.0  # [m/s]
    inspector_config: InspectorConfig = field(default_factory=InspectorConfig)
    planner_config: PlannerConfig = field(default_factory=PlannerConfig)
    # Outputs
    # SUMO's edge data on the ring and the entrances (kdqn_sumo.world.traffic), read at every
    # episode's end into info["traffic"]: density, flow, speed, entry wait.
    traffic_measures: bool = False
    sumo_output_dir: str = (
        ""  # "" = none; else SUMO's tripinfo, fcd and collision files per episode
    )
    # sumo-gui instead of headless libsumo (the same simulation; needs a display)
    gui: bool = False
    gui_delay_ms: float = 100.0  # [ms] between two SUMO steps in the GUI: 100 = real time

    def __post_init__(self) -> None:
        scenario_for(self.mode)  # raises on an unknown mode
        if self.world not in ("paper", "physical"):
            raise ValueError(f"unknown world {self.world!r} (expected one of: paper, physical)")
        check_demand(
            self.mode, self.geometry, self.hdvs, self.merge_rate_veh_h, self.hdv_driver,
            self.route_file, self.emergency_rate_veh_h,
        )  # fmt: skip
        if self.step_length <= 0 or self.decision_period < 1:
            raise ValueError("step_length must be > 0 and decision_period >= 1")
        if self.max_episode_time_s <= 0:
            raise ValueError("max_episode_time_s must be positive")
        if self.route_scale <= 0:
            raise ValueError(f"route_scale must be > 0 m, got {self.route_scale}")
        if self.n_neighbours < 0 or self.obs_range <= 0:
            raise ValueError("n_neighbours must be >= 0 and obs_range > 0")
        if self.ego_driver not in ("agent", "sumo"):
            raise ValueError(f"ego_driver must be 'agent' or 'sumo', got {self.ego_driver!r}")
        if self.horizon < 0:
            raise ValueError(f"horizon must be >= 0, got {self.horizon}")
        if list(self.target_speeds) != sorted(self.target_speeds) or not self.target_speeds:
            raise ValueError("target_speeds must be a non-empty increasing tuple")
        if not 0 < self.ego_start_distance < self.geometry.arm_length:
            raise ValueError("ego_start_distance must lie inside the entrance road")
        if self.gui_delay_ms < 0:
            raise ValueError(f"gui_delay_ms must be >= 0, got {self.gui_delay_ms}")

    @property
    def scenario(self) -> ScenarioConfig:
        return demand(self.mode, self.hdvs, self.merge_rate_veh_h, self.emergency_rate_veh_h)

    @property
    def custom_demand(self) -> bool:
        """Whether the merging rate differs from the mode's route file or emergency vehicles
        are asked for (a route file of the env's own is then written)."""
        scen = self.scenario
        return scen.merge_rate != scenario_for(self.mode).merge_rate or scen.emergency_rate > 0

    @property
    def net_path(self) -> Path:
        from sumo_net.generate import NETS

        return Path(self.net_file) if self.net_file else NETS[self.world]

    @property
    def route_path(self) -> Path:
        if self.route_file:
            return Path(self.route_file)
        return default_route_file(self.mode, self.hdv_driver)


@dataclass(slots=True)
class _Simulated:
    """What the SUMO steps of one decision produced."""

    v_target: float  # [m/s] the target speed after the action
    v_start: float  # [m/s] the ego's ground speed at the decision's start
    speeds: list[float] = field(default_factory=list)  # [m/s] the ego's, per SUMO step
    collision: bool = False
    arrived: bool = False
    end_reason: str = ""
    lane_change: bool = False
    mpc_fallbacks: int = 0
    ego_raw: dict | None = None  # the ego's subscription after the last step (None: gone)


class RoundaboutEnv(gym.Env):
    """See the module docstring."""

    # render_fps: one frame per decision (1 Hz by default; set per instance from the config)
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 1}

    def __init__(
        self,
        mode: str = "normal",
        config: EnvConfig | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise UserError(
                f"unknown render_mode {render_mode!r} (expected one of: "
                f"{', '.join(self.metadata['render_modes'])}, or None)"
            )
        self.render_mode = render_mode
        try:
            base = config or EnvConfig(mode=mode)
            if config is not None and mode != "normal" and mode != config.mode:
                overrides = {"mode": mode, **overrides}
            self.cfg = replace(base, **overrides) if overrides else base
        except TypeError as exc:
            raise UserError(f"unknown environment option: {exc}") from None
        except ValueError as exc:
            raise UserError(str(exc)) from None
        cfg = self.cfg
        self.geo = cfg.geometry
        self.dt = cfg.step_length
        self._observer = Observer(cfg)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=self._observer.shape, dtype=np.float32)
        self.action_space = spaces.Discrete(5)
        self.metadata = {
            **type(self).metadata,
            "render_fps": 1.0 / (cfg.decision_period * cfg.step_length),
        }
        view = self.geo.outer_radius + cfg.ego_start_distance + 10.0  # [m] the ego's start in view
        self.adapter = SumoAdapter(
            cfg.net_path,
            cfg.step_length,
            gui=cfg.gui,
            gui_delay_ms=cfg.gui_delay_ms,
            gui_view=(-view, -view, view, view),
        )
        self.adapter.emergency_demand = cfg.emergency_rate_veh_h > 0
        self._files = EpisodeFiles(cfg)  # the route file, SUMO's outputs, the edge data
        self._route_path = self._files.route_path
        self._episode = -1
        self._needs_restart = False
        self._done = True
        self._preferences: np.ndarray | None = None
        self._build_controllers()
        self._start = EpisodeStart(self.adapter, cfg)
        self._inner_rule = InnerLaneRule(self.geo, cfg.inner_rule_lookahead)  # (Sec. IV-A)
        self._viewer = None  # kdqn_sumo.world.drawing.SceneViewer, built at the first render()

    # --- the safety layer (the planner, the inspector and the MPC) --------------------------

    def _build_controllers(self) -> None:
        """The safety layer: the route planner (Sec. IV-B, when ``planner``), the action
        inspector (Sec. IV-C, when ``inspector``) and the MPC (Sec. V, when ``mpc``; without it
        the target speed is applied directly within the ego's acceleration limits), their
        configurations aligned with this env's. All off when SUMO drives the ego."""
        import sumolib

        cfg = self.cfg
        agent = cfg.ego_driver == "agent"
        icfg = cfg.inspector_config
        if not cfg.emergency_response:
            icfg = replace(icfg, emergency_response=False)
        self.layer = SafetyLayer.for_ego(
            self.adapter, self.geo, RoadGraph.from_sumolib(sumolib.net.readNet(str(cfg.net_path))),
            icfg, cfg.planner_config, cfg.mpc_config if cfg.mpc and agent else None,
            planner=cfg.planner and agent, inspector=cfg.inspector and agent,
            horizon=cfg.horizon, target_speeds=cfg.target_speeds, idm=cfg.idm,
            v_max=cfg.v_max, accel_max=cfg.ego_accel_max, decel_max=cfg.ego_decel_max,
            step_length=cfg.step_length, follow_period=cfg.follow_period,
        )  # fmt: skip

    @property
    def inspector_config(self) -> InspectorConfig:
        """The inspector's configuration as this env aligned it (T_n, target speeds, braking)."""
        return self.layer.inspector_config

    # (what tests and the benchmark read of the layer, by the names they had in the env)
    @property
    def _mpc(self) -> MpcController | None:
        return self.layer.mpc

    @property
    def _route(self) -> list[str] | None:
        return self.layer.route

    @property
    def _planned_lane(self) -> int | None:
        return self.layer.planned_lane

    @property
    def ego_state(self) -> VehicleState | None:
        """The ego's state at the last decision (after ``reset`` or ``step``); None without an
        ego. What a rule-based policy may read besides the observation (``run --policy
        keep-right``)."""
        return self._ego

    @property
    def neighbour_states(self) -> list[VehicleState]:
        """The other vehicles at the last decision, as the safety layer's next ``decide`` gets
        them (read only: for measurements such as ``scripts/prediction_coverage.py``)."""
        return self._neigh

    def set_action_preferences(self, q_values: np.ndarray | None) -> None:
        """The policy's preference over actions for the next step (e.g. K-DQN's Q-values); the
        action inspector orders its priority list P_t by it (Alg. 1)."""
        self._preferences = None if q_values is None else np.asarray(q_values, dtype=np.float64)

    # --- gymnasium API ----------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        rng = np.random.default_rng(episode_seed)
        cfg = self.cfg
        entry = options.pop("entry_arm", cfg.entry_arm)
        exit_ = options.pop("exit_arm", cfg.exit_arm)
        ego_lane = options.pop("ego_lane", None)
        if options:
            raise ValueError(f"unknown reset option(s): {', '.join(sorted(options))}")
        entry, exit_, ego_lane = draw_trip(rng, self.geo.n_arms, entry, exit_, ego_lane)
        self._episode += 1

        if self._needs_restart:
            self.adapter.close()
            self._needs_restart = False
        self.adapter.load(
            self._route_path,
            episode_seed,
            self._files.sumo_outputs(self._episode),
            self._files.measure_files(self._episode),
            log_file=self._files.sumo_log(self._episode),
        )
        self._n_circulating_at_start = self._start.populate(rng, entry, exit_, ego_lane)
        self._measure_begin = self.adapter.time  # [s] SUMO time of the ego's start
        if cfg.emergency_rate_veh_h > 0:
            self.adapter.emergency_episode_start()

        self.entry_arm, self.exit_arm = entry, exit_
        self._target_outlet = f"out{exit_}"
        self._target_idx = int(
            np.argmin([abs(v - cfg.ego_initial_speed) for v in cfg.target_speeds])
        )
        self._sim_time = 0.0
        self._low_speed_time = 0.0
        self._done = False
        self._collision = ("", "", "")  # (role, type, lane) of the ego's collision
        self._inner_rule.reset()
        self._step_count = 0
        self._preferences = None
        self.layer.reset(entry, exit_)
        raw = self.adapter.ego_raw()
        self._pending_raw = None
        self._ego = self.adapter.ego_state(raw, exit_arm=exit_)
        self._ego_lane = raw[_LANE] if raw else ""
        # The ego's speed over the ground is the controller's own state: SUMO's speed differs
        # from it by the lane's length factor (see lanes.lane_table), and reading it back
        # would show jumps of +-20 % at every junction that are not physics.
        self._v_ground = self._ego.speed if self._ego is not None else 0.0
        self._neigh = self.adapter.neighbours()
        obs = self._observe()
        info = {
            "entry_arm": entry,
            "exit_arm": exit_,
            "episode_seed": episode_seed,
            "n_circulating": self._n_circulating_at_start,
            "n_vehicles": len(self._neigh) + 1,
            "hdv_collisions": self.adapter.hdv_collisions,  # in the warm-up and the insertion
            **self._where(),
        }
        if cfg.sumo_output_dir:
            info["output_prefix"] = str(episode_output_prefix(cfg.sumo_output_dir, self._episode))
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action):
        """One decision (``decision_period`` SUMO steps): decide, inspect, apply, simulate,
        reward, end."""
        if self._done:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        action = int(action)
        if not 0 <= action < 5:
            raise ValueError(f"action must be in 0..4, got {action}")
        decided = self._decide(action)  # the planner and the inspector (Alg. 1, 2)
        sim = self._simulate(decided)  # apply the action, control and step SUMO
        self._fresh_ego()
        if sim.ego_raw is not None and not sim.end_reason.startswith("sumo_error"):
            self._neigh = self.adapter.neighbours()
        v = self._ego.speed if self._ego is not None else 0.0
        rewards = self._reward(sim, v)
        reward = float(sum(rewards.values()))
        terminated, truncated = self._end(sim)
        obs = (
            self._observe()
            if sim.ego_raw is not None
            else np.zeros(self.observation_space.shape, np.float32)
        )
        info = self._info(decided, sim, rewards, v)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    # --- the steps of step() ----------------------------------------------------------------

    def _decide(self, action: int) -> Decision:
        """The safety layer's decision (the route plan, the planner's lane and the inspector's
        verdict on the policy's action, with the policy's preferences), or, without the
        inspector, only the scene's time to collision."""
        out = self.layer.decide(
            action, self._ego, self._neigh, preferences=self._preferences,
            target_speed=self.cfg.target_speeds[self._target_idx], entry_arm=self.entry_arm,
            time_s=self._sim_time,
        )  # fmt: skip
        self._preferences = None
        return out

    def _simulate(self, decided: Decision) -> _Simulated:
        """Apply the action, then ``decision_period`` SUMO steps with the low-level controller
        (the MPC, the IDM following or the target speed), until a collision, the arrival, or
        the ego's removal."""
        cfg = self.cfg
        agent = cfg.ego_driver == "agent"
        sim = _Simulated(v_target=cfg.target_speeds[self._target_idx], v_start=self._v_ground)
        speeds = sim.speeds
        try:
            # While following (Alg. 2) the target speed and lane are kept: resuming is the
            # inspector's call at the next decision.
            if agent and not decided.follow_idm:
                sim.lane_change = self._apply_action(decided.applied)
            sim.v_target = v_target = cfg.target_speeds[self._target_idx]
            # the HDVs' inner-lane rule, once per decision, on the states read at its start
            self._inner_rule.apply([*self._neigh, self._ego], self.adapter.set_hdv_speed)
            for _ in range(cfg.decision_period):
                if agent:
                    a, fell_back = self.layer.command(
                        v_target, decided.follow_idm, step=self._step_count, ego=self._ego,
                        neighbours=self._neigh, v_ground=self._v_ground,
                        read_scene=self._read_scene,
                    )  # fmt: skip
                    sim.mpc_fallbacks += fell_back
                    self._v_ground = max(0.0, self._v_ground + a * self.dt)
                    if cfg.world == "physical":
                        self._v_ground = lane_limited_speed(
                            self._v_ground, self.adapter.lanes.get(self._ego_lane),
                            self.adapter.ego_limits_ahead(self._ego_lane),
                            cfg.ego_decel_max, self.dt,
                        )  # fmt: skip
                    self.adapter.set_ego_speed(self._v_ground, self._ego_lane)
                self.adapter.step()
                self._sim_time += self.dt
                self._step_count += 1
                for c, vic, kind, lane in self.adapter.colliding_pairs():
                    if EGO_ID in (c, vic):
                        if not sim.collision:  # the first one the ego is in: who, what, where
                            self._collision = ("collider" if c == EGO_ID else "victim", kind, lane)
                        sim.collision = True
                sim.ego_raw = ego_raw = self.adapter.ego_raw()
                if ego_raw is None:
                    sim.end_reason = "collision" if sim.collision else "ego_removed"
                    break
                self._ego_lane = ego_raw[_LANE]
                if agent:  # its state is built when something needs it (see _fresh_ego)
                    self._pending_raw = ego_raw
                    speeds.append(self._v_ground)
                else:
                    self._ego = self.adapter.ego_state(ego_raw, exit_arm=self.exit_arm)
                    speeds.append(self._ego.speed)
                if sim.collision:
                    sim.end_reason = "collision"
                    break
                if ego_raw[_ROAD] == self._target_outlet:
                    sim.arrived = True
                    sim.end_reason = "arrived"
                    break
        except SimulationError as exc:
            self._needs_restart = True
            sim.end_reason = f"sumo_error: {exc}"
        except CommandError as exc:  # a command to a vehicle that SUMO no longer has
            if EGO_ID in self.adapter.vehicle_ids():
                self._needs_restart = True
                sim.end_reason = f"sumo_error: {' '.join(str(exc).split())}"
            else:
                sim.end_reason = "ego_removed"
            sim.ego_raw = None
        return sim

    def _reward(self, sim: _Simulated, v: float) -> dict[str, float]:
        """Eq. 11, each weighted term by name, and the low-speed penalty of Sec. IV-C."""
        cfg, rw = self.cfg, self.cfg.reward
        leader_gap, _ = self._leader()
        mean_v = float(np.mean(sim.speeds)) if sim.speeds else v
        # Time headway [s] to the leader; r_h = -min(1, headway_ref / headway), 0 without a leader.
        r_h = 0.0
        if leader_gap is not None and v > 0.1:
            r_h = -1.0 if leader_gap <= 0.0 else -min(1.0, rw.headway_ref * v / leader_gap)
        decision_time = len(sim.speeds) * self.dt
        self._low_speed_time = (
            self._low_speed_time + decision_time if mean_v < rw.low_speed_threshold else 0.0
        )
        return {
            "collision": rw.w_collision * (rw.collision if sim.collision else 0.0),
            "speed": rw.w_speed * (mean_v / cfg.v_max),
            "lane_change": rw.w_lane_change * (rw.lane_change if sim.lane_change else 0.0),
            "headway": rw.w_headway * r_h,
            "arrival": rw.w_arrival * (rw.arrival if sim.arrived else 0.0),
            "low_speed": rw.low_speed_penalty if self._low_speed_time > rw.low_speed_time else 0.0,
            "time": -rw.time_cost * decision_time,
        }

    def _end(self, sim: _Simulated) -> tuple[bool, bool]:
        """(terminated, truncated): a collision or the arrival ends the task; the time limit,
        the ego's removal by SUMO or a SUMO failure truncates the episode."""
        terminated = sim.collision or sim.arrived
        truncated = False
        if not terminated:
            if sim.end_reason:  # removed by SUMO, or SUMO failed
                truncated = True
            elif self._sim_time >= self.cfg.max_episode_time_s - 1e-9:
                truncated, sim.end_reason = True, "time_limit"
        self._done = terminated or truncated
        return terminated, truncated

    def _info(
        self, decided: Decision, sim: _Simulated, rewards: dict[str, float], v: float
    ) -> dict[str, Any]:
        agent = self.cfg.ego_driver == "agent"
        speeds = sim.speeds
        info = {
            "rewards": rewards,
            "collision": sim.collision,
            "arrived": sim.arrived,
            "speed": v,
            "speed_samples": speeds,
            "distance_m": float(sum(speeds)) * self.dt,  # [m] over the ground, this step
            "inspector_override": decided.overridden,
            "mpc_fallback": sim.mpc_fallbacks > 0,
            "mpc_fallbacks_step": sim.mpc_fallbacks,
            "mpc_solves_step": self.layer.mpc_solves,
            "lane_change": sim.lane_change,
            "action_chosen": decided.chosen,
            "action_applied": decided.applied,
            "action_executed": (
                decided.executed(self._v_ground - sim.v_start, self.cfg.meta_action_dv)
                if agent
                else decided.chosen
            ),
            "follow_idm": decided.follow_idm,
            "target_speed": sim.v_target,
            "min_ttc_s": decided.min_ttc if math.isfinite(decided.min_ttc) else None,
            # the episode's distinct HDV-HDV collisions so far, warm-up and insertion included
            "hdv_collisions": self.adapter.hdv_collisions,
            # SUMO's record of the ego's collision: "collider" or "victim", its type, its lane
            "collision_role": self._collision[0] if sim.collision else "",
            "collision_type": self._collision[1] if sim.collision else "",
            "collision_lane": self._collision[2] if sim.collision else "",
            "sim_time_s": self._sim_time,
            "end_reason": sim.end_reason,
            "entry_arm": self.entry_arm,
            "exit_arm": self.exit_arm,
            **self._where(),
        }
        if sim.arrived:
            info["travel_time_s"] = self._sim_time
        if self._done and self.cfg.traffic_measures and not sim.end_reason.startswith("sumo_error"):
            # SUMO's edge data of the episode
            info["traffic"] = self._files.traffic(self.adapter, self._measure_begin)
        if self._done and self.cfg.emergency_rate_veh_h > 0:  # SUMO's timeLoss since the start
            n, lost = self.adapter.emergency_time_lost()
            info["emergency"] = {"vehicles": n, "time_lost_s": lost}
        return info

    def render(self) -> np.ndarray | None:
        """The scene now: an (H, W, 3) uint8 image with ``render_mode="rgb_array"``; with
        ``"human"`` the same drawing in a matplotlib window (returns None); nothing without a
        render mode. Only reads the simulation (an episode is the same with or without it)."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode: make the env with "
                'render_mode="rgb_array" or "human"'
            )
            return None
        from kdqn_sumo.world.drawing import SceneViewer

        if self._viewer is None:
            self._viewer = SceneViewer(
                self.cfg.net_path,
                human=self.render_mode == "human",
                fps=self.metadata["render_fps"],
            )
        return self._viewer.show(self._scene())

    def _scene(self) -> Scene:
        """What :meth:`render` draws, gathered from the simulation (read only) and the last
        decision."""
        from kdqn_sumo.world.drawing import Scene

        poses = []
        if self.adapter.running and not self._needs_restart:
            try:
                poses = self.adapter.vehicle_poses()
            except (*CommandError, SimulationError):
                poses = []  # nothing to draw from a failed simulation but the network
        cfg = self.cfg
        return Scene(
            time_s=getattr(self, "_sim_time", 0.0),
            vehicles=tuple(poses),
            ego_id=EGO_ID,
            planned_edges=tuple(self.layer.route or ()),
            planned_lane=self.layer.planned_lane,
            override=self.layer.last_override,
            target_speed=cfg.target_speeds[self._target_idx] if not self._done else None,
            title=f"{cfg.mode} mode, episode {max(self._episode, 0)}",
            view=self.adapter.gui_view,  # the GUI's view: the ring and the ego's start
        )

    def close(self) -> None:
        self.adapter.close()
        self._done = True
        if getattr(self, "_files", None) is not None:
            self._files.cleanup()
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    # --- internals --------------------------------------------------------------------------

    def _where(self) -> dict[str, Any]:
        """``ego_xy``: the ego's position [m] (SUMO's, its front bumper; the last known one once
        it is gone); ``sumo_time_s``: the time [s] of this state in SUMO's outputs, as the fcd
        file lists it (the episode's own clock ``sim_time_s`` starts at 0 after the warm-up)."""
        ego = self._ego  # fresh: both callers have just built it
        return {
            "ego_xy": (ego.x, ego.y) if ego is not None else None,
            "sumo_time_s": round(self.adapter.output_time, 6),
        }

    def _fresh_ego(self) -> VehicleState:
        """The ego's state after the last SUMO step. Within a decision the agent-driven ego's
        state is only built when the controller needs it: its speed is ``_v_ground``, its
        position comes from the last step's subscription (``_pending_raw``)."""
        raw = self._pending_raw
        if raw is not None:
            self._pending_raw = None
            self._ego = self.adapter.ego_state(raw, speed=self._v_ground, exit_arm=self.exit_arm)
        return self._ego

    def _apply_action(self, action: int) -> bool:
        """Apply a high-level action; returns whether a lane change was commanded."""
        cfg = self.cfg
        if action == FASTER:
            self._target_idx = min(self._target_idx + 1, len(cfg.target_speeds) - 1)
        elif action == SLOWER:
            self._target_idx = max(self._target_idx - 1, 0)
        elif action in (LANE_LEFT, LANE_RIGHT):
            ego = self._ego
            lane = self.adapter.lane_info(self._ego_lane_id())
            if lane is None or lane.internal:
                return False
            target = ego.lane_index + (1 if action == LANE_LEFT else -1)
            if not 0 <= target <= 1:
                return False
            self.adapter.change_ego_lane(target)
            return True
        return False

    def _ego_lane_id(self) -> str:
        raw = self.adapter.ego_raw()
        return raw[_LANE] if raw else ""

    def _read_scene(self) -> tuple[VehicleState, list[VehicleState]]:
        """The ego and its neighbours read afresh (for the layer's new command)."""
        self._neigh = self.adapter.neighbours()
        return self._fresh_ego(), self._neigh

    def _leader(self) -> tuple[float | None, float]:
        """(gap [m], speed [m/s]) of the vehicle ahead of the ego on its route, if any."""
        lead = self.adapter.ego_leader(self.cfg.obs_range)
        if lead is None:
            return None, 0.0
        speed = next((n.speed for n in self._neigh if n.id == lead[0]), 0.0)
        return lead[1], speed

    def _observe(self) -> np.ndarray:
        return self._observer.observe(self._ego, self._neigh, self.exit_arm)


__all__ = [
    "ACTION_NAMES",
    "SUMO_OUTPUT_KINDS",
    "EnvConfig",
    "OverrideMark",
    "RewardConfig",
    "RoundaboutEnv",
    "Road",
    "VehicleState",
    "episode_output_prefix",
]
