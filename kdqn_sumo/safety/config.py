"""The action inspector's configuration (paper Sec. IV-C): :class:`InspectorConfig`, the leaf
every module of the safety layer reads (the prediction, the min-TTC metric, the following
command, the inspector, the MPC's neighbour model). Imports only ``kdqn_sumo.world``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from kdqn_sumo.config import HORIZON_STEPS
from kdqn_sumo.world.idm import IdmConfig


@dataclass(frozen=True, slots=True)
class InspectorConfig:
    """Parameters of the action inspector. The paper fixes T_n = 8 and the 1.05 m / 2.35 m
    boundary; every other value is ours, with its reason."""

    # [steps] T_n, the prediction horizon (paper: 8 best; 0, 3, 6 swept). 0 = current positions.
    horizon_steps: int = HORIZON_STEPS
    # [s] length of one prediction step. With T_n = 8 the horizon is 4 s, the usual TTC alarm
    # threshold; steps of one decision period (1 s) would reach 160 m at 20 m/s, a whole lap of
    # the outer lane, and flag every entry.
    prediction_dt: float = 0.5
    # [-] overlap checks per prediction step. 2 (every 0.25 s) keeps a crossing at 20 m/s from
    # passing between two checks (it moves 5 m, the overlap window is ~9 m).
    substeps: int = 2
    # [m] D_safe of Alg. 2: neighbours closer than this are predicted. A circulating HDV at
    # 20 m/s covers 80 m in the 4 s horizon. (Eq. 38 has its own D_safe, PlannerConfig.d_safe.)
    d_safe: float = 80.0
    # [m] expansion of the ego's boundary on each side: half the width (paper, Sec. IV-C).
    margin_lateral: float = 1.05
    # [m] expansion of the ego's boundary at each end: half the length (paper, Sec. IV-C).
    margin_longitudinal: float = 2.35
    # [m/s] the grid FASTER / SLOWER step the target speed along (one step each). Must match
    # EnvConfig.target_speeds; its last value is v_max of the priority score.
    target_speeds: tuple[float, ...] = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0)
    # Where (x, y) of a VehicleState is on the car: "front" (the middle of the front bumper, what
    # SUMO's VAR_POSITION gives and sumo_adapter passes on) or "centre".
    position_reference: str = "front"
    # [m/s^2] the ego's acceleration / braking towards its target speed in the prediction; the
    # IDM's a_max and comfortable deceleration (the controller's bounds should be close).
    ego_accel: float = 3.0
    ego_decel: float = 4.5
    # [s] duration of a commanded lane change in the prediction: SUMO's default lane change is
    # instantaneous; 0.3 s keeps the heading during the change finite.
    lane_change_duration: float = 0.3
    # [s] time over which a predicted vehicle eases onto its lane's centre line (after an entry,
    # or when SUMO's lane shape is off the nominal radius).
    lane_convergence_time: float = 1.0
    # The ports as the generated network has them (measured in sumo_net/roundabout.net.xml;
    # test_inspector checks them against it): arm lanes are straight, 2.25 m and 6.25 m off the
    # axis (port_lane_offset); they end / begin this far from the centre along the axis (the
    # junction's edge, SUMO's stop line: at the ring's outer kerb) [m]:
    port_end_distance: float = 27.99
    # [deg] past the arm's axis where an entry joins ring lane 0 (outer) / 1 (inner)
    entry_join_deg: tuple[float, float] = (17.56, 18.63)
    # [deg] before the arm's axis where an exit leaves ring lane 0 / 1
    exit_split_deg: tuple[float, float] = (17.56, 18.63)
    # Priority score of Alg. 1 (lines 13-17): score(a) = alpha_policy q(a) + alpha_lane lane(a)
    # + alpha_speed v*(a) / v_max - alpha_lane_change lc(a); see priority_scores().
    # [-] alpha_1: the policy's preference (normalised Q-value) dominates.
    alpha_policy: float = 1.0
    # [-] alpha_2: ending in the planner's lane (Sec. IV-B) is worth half of the policy's range.
    alpha_lane: float = 0.5
    # [-] alpha_3: efficiency, the target speed over v_max (as r_s = v / v_max of eq. 11).
    alpha_speed: float = 0.3
    # [-] alpha_4: a lane change costs (as r_lc of eq. 11; its weight w3 is 0.2).
    alpha_lane_change: float = 0.2
    # True: the policy's action leads P_t whatever its score, and the inspector changes it only
    # for safety. False: P_t as Alg. 1 writes it, every feasible action by its score, so that the
    # planner's lane can lead; but with Q-values as the score's first term an epsilon-greedy
    # exploratory action then never leads (the Q-argmax outscores it), which takes exploration
    # away from a learner that passes its Q-values. Which one learns better is for a study.
    policy_leads: bool = True
    # True: short of a yield line it can still stop at (on an approach; on the inner ring lane
    # before its exit, which crosses the outer lane), an unsafe action is not
    # replaced by one that lowers the target speed (SLOWER, or IDLE after a lower target): the
    # ego yields instead, i.e. IDM following up to the line, waiting there for a gap and
    # entering when it is clear (as the HDVs' entry rule, Sec. IV-A). Alg. 2 read literally
    # (False) ratchets the target speed down to 0 m/s metres before the line, where the ego then
    # stands until a gap opens that a start from rest at that distance can use.
    yield_at_line: bool = True
    # [m/s^2] an HDV that would end up behind the ego may brake this hard (IDM, Sec. IV-A) before
    # the ego's action counts as unsafe: MOBIL's b_safe, below the IDM comfortable 4.5 m/s^2.
    follower_max_decel: float = 3.0
    # [m] ...and must keep at least this bumper-to-bumper gap.
    follower_min_gap: float = 1.0
    # [m/s^2] a neighbour accelerating or braking harder than this is predicted twice: at
    # constant speed and with its current acceleration held for accel_hold_time (an HDV braking
    # behind a queue arrives later than its speed says). Both must be clear.
    accel_hypothesis_min: float = 0.5
    # [s] how long the current acceleration is held in that second prediction.
    accel_hold_time: float = 2.0
    # [m/s] desired speed of the HDVs in the prediction (IDM, Sec. IV-A): the paper's mean HDV
    # speed.
    hdv_desired_speed: float = 20.0
    # [m] an HDV's prediction sees the vehicle ahead of it in its lane up to this far (bumper to
    # bumper): its hypotheses that keep the lane and do not speed up get a twin capped by IDM
    # behind that leader (the HDVs' own model, the leader at constant speed), so that a queue
    # ahead is foreseen (issue 30, item 2). 0: off, the default until issue 30's changes are
    # measured together on its test bed; 50 m is the value measured so far (README).
    leader_reach: float = 0.0
    # [m] the ego's own prediction sees its leader (the nearest vehicle ahead on the action's
    # path) up to this far, bumper to bumper: an action whose profile would close on it inside
    # IDM's desired gap is also predicted capped by IDM behind that leader (at constant speed),
    # which is what the controller will drive (the MPC keeps its distance, the following mode is
    # IDM), and both must be clear of everybody else: a FASTER towards a crossing behind a slow
    # leader arrives later than its free profile says (issue 30, item 3). 0: off, the default
    # until issue 30's changes are measured together.
    ego_leader_reach: float = 0.0
    # Gap acceptance at the yield line (issue 30, item 1; kdqn_sumo/safety/gaps.py): short of a
    # line it can still stop at, the ego crosses only into a gap a driver accepts. False: off,
    # the default until issue 30's changes are measured together.
    gap_acceptance: bool = False
    # [s] critical headway t_c by entry lane (0 right, 1 left): the next conflicting HDV
    # reaches the conflict point no sooner than this after the ego reaches its line. HCM 2010
    # (ch. 21, two-lane entry, two conflicting lanes): A = 3600 / t_f, B = (t_c - t_f / 2) /
    # 3600 with world/capacity.py's A = 1130 veh/h, B = 0.00084 / 0.00075 h/veh.
    critical_headway_s: tuple[float, float] = (4.62, 4.29)
    # [s] t_c of the inner ring lane's exit across the outer lane: not a movement HCM gives;
    # ours: about the ~1 s the ego takes to cross a 4 m lane at 10-15 m/s plus gap_pass_s.
    exit_critical_headway_s: float = 2.0
    # [s] follow-up headway t_f: behind a vehicle crossing the same entry line ahead of it, the
    # ego reaches the line no sooner than this after it (HCM 2010: 3600 / A).
    follow_up_headway_s: float = 3.19
    # [s] an HDV the ego goes behind must have cleared the conflict point this long before the
    # ego reaches its line: a post-encroachment time (PET) of 1 s, the usual threshold of a
    # serious conflict in traffic-conflict studies.
    gap_pass_s: float = 1.0
    # [s] a profile is judged on the gap only if, driven this long (the next decision), it
    # could no longer stop short of the line at ego_decel: a driver far from the line does not
    # choose a gap yet, and an HDV's arrival more than a few seconds ahead is a guess.
    gap_commit_s: float = 1.0
    # [deg] an HDV on the inner ring lane whose outlet is this close ahead (around the ring, to
    # where its exit leaves the outer lane) is also predicted changing to the outer lane: SUMO's
    # HDVs leave from the outer lane, and those on the inner lane change to it (a strategic,
    # instantaneous change) on the ring edge before their exit. 90 deg: once the next exit
    # is theirs (the ring's four arms). 0: no such hypothesis.
    exit_change_reach_deg: float = 90.0
    # [m] a yielding ego stops with its front at the end of its approach lane (SUMO's stop line,
    # where HDVs wait); up to this far past it, it still counts as waiting there.
    stop_line_tolerance: float = 1.0
    # [m/s^2] the hardest braking the ego's controller delivers (the env sets it to
    # EnvConfig.ego_decel_max): whether the ego can still stop at a yield line, and the hardest
    # braking the following mode considers. Not the IDM's emergency deceleration: a stop that
    # needs 9 m/s^2 from a controller that brakes at 6 ends in the ring.
    ego_brake_max: float = 6.0
    # [m/s] desired speed of the IDM following mode: the paper's mean HDV speed ("synchronising
    # with traffic flow", Sec. IV-C); capped by the geometry's speed limit.
    follow_desired_speed: float = 20.0
    # [m] neighbours closer than this enter the relative-angle safety margin (eq. 41).
    margin_radius: float = 15.0
    # [s] horizon of the time-to-collision metric (min_ttc_s). Fixed, so that the metric does
    # not change with T_n.
    ttc_horizon_s: float = 5.0
    # [s] its sampling step: SUMO's. At the prediction's 0.25 s a vehicle crossing the ego's path
    # at 20 m/s moves a car length between two samples, and their bare rectangles (no margin)
    # may touch between them unseen.
    ttc_step_s: float = 0.1
    # The response to an emergency vehicle approaching from behind (issue 32, the paper's Sec. III
    # "yielding or changing lanes"; kdqn_sumo.safety.emergency): the actions that would hold it
    # up are unsafe, the lane change that clears its path is preferred, else slowing on the
    # ring or waiting at the yield line. Off (--no-emergency-response): an HDV like the others.
    emergency_response: bool = True
    # [m] "approaching" within this distance behind the ego along the road, bumper to bumper:
    # SUMO's device.bluelight.reactiondist default (25 m, the distance at which its drivers react
    # to the siren), so that the ego reacts where SUMO's HDVs (and the idm ego) do.
    emergency_reach_m: float = 25.0
    # [s] ...or, closing in, reaching the ego within this time: the inspector's own horizon
    # (T_n = 8 steps of 0.5 s), so that one the prediction already meets counts. At 25 m/s on
    # an ego at 15 m/s that is 40 m.
    emergency_reach_s: float = 4.0
    # IDM parameters (eqs. 26-27): the ego's following mode and the HDVs' predicted braking.
    idm: IdmConfig = field(default_factory=IdmConfig)

    def __post_init__(self) -> None:
        if isinstance(self.idm, dict):
            object.__setattr__(self, "idm", IdmConfig(**self.idm))
        if self.horizon_steps < 0 or int(self.horizon_steps) != self.horizon_steps:
            raise ValueError(
                f"horizon_steps must be a non-negative integer, got {self.horizon_steps}"
            )
        if self.substeps < 1 or int(self.substeps) != self.substeps:
            raise ValueError(f"substeps must be a positive integer, got {self.substeps}")
        object.__setattr__(self, "target_speeds", tuple(float(v) for v in self.target_speeds))
        object.__setattr__(self, "entry_join_deg", tuple(float(v) for v in self.entry_join_deg))
        object.__setattr__(self, "exit_split_deg", tuple(float(v) for v in self.exit_split_deg))
        object.__setattr__(
            self, "critical_headway_s", tuple(float(v) for v in self.critical_headway_s)
        )
        ts = self.target_speeds
        if not ts or list(ts) != sorted(ts) or ts[0] < 0.0 or ts[-1] <= 0.0:
            raise ValueError(f"target_speeds must be increasing, >= 0 and end > 0, got {ts}")
        if self.position_reference not in ("front", "centre"):
            raise ValueError(
                f"position_reference must be 'front' or 'centre', got {self.position_reference!r}"
            )
        if len(self.entry_join_deg) != 2 or len(self.exit_split_deg) != 2:
            raise ValueError("entry_join_deg and exit_split_deg need one angle per ring lane")
        if len(self.critical_headway_s) != 2 or min(self.critical_headway_s) < 0.0:
            raise ValueError(
                f"critical_headway_s needs two values >= 0 (right, left entry lane), got "
                f"{self.critical_headway_s}"
            )
        for name in ("prediction_dt", "d_safe", "port_end_distance", "ego_accel",
                     "ego_decel", "lane_change_duration", "lane_convergence_time",
                     "follow_desired_speed", "ttc_horizon_s", "ttc_step_s", "ego_brake_max",
                     "follower_max_decel", "accel_hypothesis_min", "hdv_desired_speed"):  # fmt: skip
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("margin_lateral", "margin_longitudinal",
                     "follower_min_gap", "margin_radius", "alpha_policy", "alpha_lane",
                     "alpha_speed", "alpha_lane_change", "accel_hold_time",
                     "stop_line_tolerance", "exit_change_reach_deg", "leader_reach",
                     "ego_leader_reach", "exit_critical_headway_s", "follow_up_headway_s",
                     "gap_pass_s", "gap_commit_s", "emergency_reach_m",
                     "emergency_reach_s"):  # fmt: skip
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)}")


__all__ = ["InspectorConfig"]
