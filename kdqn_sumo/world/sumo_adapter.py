"""The SUMO adapter: the one module that talks to SUMO (libsumo, or traci for sumo-gui).

It starts SUMO headless in-process, reloads it quickly for each episode (``libsumo.load``, a
few milliseconds, instead of a new process), steps it, reads the ego's and its neighbours' states
through subscriptions, applies the ego's commands and closes cleanly.

With ``gui=True`` the same simulation runs in ``sumo-gui`` instead (libsumo has no GUI), driven
through a traci connection: traci and libsumo have the same API, so the adapter holds the module
(or connection) it uses in ``self._sim`` and every call goes through it. The simulation is the
same: the same options, the same seed, the same commands (traci carries doubles exactly), so an
episode in the GUI is the episode without it. Only the drawing differs: the ego is coloured and
highlighted, and the view is set on the roundabout.

The ego is driven only by our commands: speed mode 32 (no safe-speed, acceleration or
right-of-way checks: :meth:`set_ego_speed` clamps the acceleration itself) and lane-change mode 0
(no lane change of SUMO's own, and requested changes are executed without regard for others). An
unsafe command can therefore really collide, and SUMO counts the collision (junctions included,
physical contact only, ``--collision.action warn`` so that the ego's state at the crash stays
readable). ``--time-to-teleport -1``: no jam is hidden by teleporting vehicles away.

libsumo allows one simulation per process: a second adapter that loads takes the simulation over
from the first, which then raises :class:`SimulationError` when stepped (parallel runs need
separate processes). A GUI adapter has its own traci connection (its own sumo-gui process) and
does not take part in that hand-over.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import logging
import math
import os
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import libsumo
import traci

from kdqn_sumo.errors import SimulationError, UserError
from kdqn_sumo.world.lanes import LaneInfo, lane_table
from kdqn_sumo.world.records import Road, VehiclePose, VehicleState

log = logging.getLogger(__name__)

EGO_ID = "ego"
SPEED_MODE_EGO = 32  # all of SUMO's speed checks off: the agent's commands are applied as given
LANE_CHANGE_MODE_EGO = 0  # no own lane changes; requested ones executed without safety checks
# moveTo as driving: SUMO's detectors (edge data) count the moved vehicle
MOVE_REASON = libsumo.MOVE_NORMAL

_EGO_VARS = (
    libsumo.VAR_POSITION,
    libsumo.VAR_SPEED,
    libsumo.VAR_ANGLE,
    libsumo.VAR_LANE_ID,
    libsumo.VAR_LANE_INDEX,
    libsumo.VAR_ROAD_ID,
    libsumo.VAR_LANEPOSITION,
    libsumo.VAR_ACCELERATION,
)
_CTX_VARS = (
    libsumo.VAR_POSITION,
    libsumo.VAR_SPEED,
    libsumo.VAR_ANGLE,
    libsumo.VAR_LANE_ID,
    libsumo.VAR_LANE_INDEX,
    libsumo.VAR_ACCELERATION,
    libsumo.VAR_ROUTE_INDEX,
)

# Keys of the ego's subscription results (:meth:`SumoAdapter.ego_raw`) and libsumo's error for a
# command to a vehicle SUMO no longer has: the names the environment needs without libsumo.
VAR_ROAD = libsumo.VAR_ROAD_ID
VAR_LANE = libsumo.VAR_LANE_ID
VAR_SPEED = libsumo.VAR_SPEED
# libsumo and traci raise their own classes; ``except CommandError`` catches either.
CommandError: tuple[type[Exception], ...] = (libsumo.TraCIException, traci.TraCIException)

GUI_VIEW = "View #0"  # sumo-gui's first (default) view
EGO_GUI_COLOUR = (230, 25, 25, 255)  # RGBA: the ego in red; SUMO's default colour is yellow
GUI_WINDOW_SIZE = (1000, 1000)  # [px] sumo-gui's window (the screenshot is the view inside it)
_GUI_LABELS = itertools.count()  # traci connection labels: one connection per GUI adapter

_ACTIVE: SumoAdapter | None = None  # the one live simulation of this process


def _heading(sumo_angle_deg: float) -> float:
    """SUMO's angle (degrees, clockwise from north) -> radians, counter-clockwise from +x."""
    return math.radians(90.0 - sumo_angle_deg)


class SumoAdapter:
    """Owns the SUMO simulation of one environment: in-process libsumo, or sumo-gui via traci.

    Args:
        net_file: the network.
        step_length: SUMO's step [s].
        context_range: reach of the ego's neighbour subscription [m].
        extra_args: more SUMO options.
        gui: run the simulation in sumo-gui (needs a display) instead of headless libsumo.
        gui_delay_ms: sumo-gui's delay between two steps [ms] (100 with 0.1 s steps: real time).
        gui_view: (xmin, ymin, xmax, ymax) [m], the part of the network the GUI shows.
    """

    def __init__(
        self,
        net_file: Path,
        step_length: float,
        context_range: float = 200.0,
        extra_args: Sequence[str] = (),
        *,
        gui: bool = False,
        gui_delay_ms: float = 0.0,
        gui_view: tuple[float, float, float, float] | None = None,
    ) -> None:
        self.net_file = Path(net_file)
        if not self.net_file.is_file():
            raise UserError(f"network file not found: {self.net_file}")
        try:
            self.lanes = lane_table(self.net_file)
        except ET.ParseError as exc:
            raise UserError(f"malformed network file {self.net_file}: {exc}") from None
        if not self.lanes:
            raise UserError(
                f"{self.net_file} is not a kdqn_sumo roundabout network (no known edges)"
            )
        self._n_arms = len({i.arm for i in self.lanes.values() if i.road is Road.APPROACH})
        if gui_delay_ms < 0:
            raise UserError(f"the GUI delay must be >= 0 ms, got {gui_delay_ms}")
        if gui:
            check_gui_available()  # fail when the environment is made, not at its first reset
        self.step_length = float(step_length)
        self.context_range = float(context_range)
        self.extra_args = tuple(extra_args)
        self.gui = bool(gui)
        self.gui_delay_ms = float(gui_delay_ms)
        self.gui_view = gui_view
        # The simulation's API: the libsumo module, or (GUI) the traci connection to sumo-gui.
        self._sim: Any = libsumo
        self._gui_label = f"kdqn_sumo_gui_{next(_GUI_LABELS)}" if self.gui else ""
        self._running = False
        self._ego_subscribed = False
        self._ring_factors: dict[int, float] | None = None
        self.time = 0.0
        self._steps = 0  # SUMO steps since the last load: subscription results change with it
        self._neigh_cache: tuple[int, list[VehicleState]] | None = None
        # each vehicle's (outlet arm, number of route edges), read once from its route
        self._routes: dict[str, tuple[int | None, int]] = {}
        # SUMO's collisions of the last step, and every HDV-HDV pair that collided since the load
        self._collisions: list[tuple[str, str, str, str]] = []
        self._hdv_pairs: set[frozenset[str]] = set()
        self.log_file: Path | None = None  # SUMO's messages of the loaded simulation, if kept
        # Whether the demand has emergency vehicles: then each neighbour's vClass is read (once
        # per vehicle and episode) and the ego kept from SUMO's blue-light reactions.
        self.emergency_demand = False
        self._emergency: dict[str, bool] = {}  # vehicle id -> vClass "emergency"
        self._agent_ego = False  # the ego is our controller's (setup_ego)
        # each emergency vehicle's SUMO timeLoss [s]: at the ego's start, and as last read
        self._ev_loss_start: dict[str, float] = {}
        self._ev_loss: dict[str, float] = {}
        self._ev_on_road: set[str] = set()

    # --- life cycle ------------------------------------------------------------------------

    def _args(
        self,
        route_file: Path,
        seed: int,
        outputs: dict[str, Path] | None,
        log_file: Path | None = None,
    ) -> list[str]:
        """SUMO's options. Without ``log_file`` SUMO's warnings are off (``--no-warnings``);
        with it they are on, and SUMO writes every message to that file (and to stderr)."""
        args = [
            "-n",
            str(self.net_file),
            "-r",
            str(route_file),
            "--step-length",
            f"{self.step_length}",
            "--seed",
            str(int(seed) % 2**31),
            "--collision.check-junctions",
            "true",
            "--collision.action",
            "warn",
            "--collision.mingap-factor",
            "0",
            "--time-to-teleport",
            "-1",
            "--no-step-log",
            "true",
            "--duration-log.disable",
            "true",
            "--xml-validation",
            "never",
            "--default.speeddev",
            "0",
            # what SUMO sets by itself (with a warning) for the HDVs' 0.2 s action step
            "--step-method.ballistic",
            "true",
        ]
        args += ["--log", str(log_file)] if log_file is not None else ["--no-warnings", "true"]
        for key, path in (outputs or {}).items():
            args += [f"--{key}-output", str(path)]
        return args + list(self.extra_args) + self._gui_args()

    def _gui_args(self) -> list[str]:
        """sumo-gui's own options, given again at every load (a load replaces all options):
        start at once, quit when traci closes, the step delay, the window size."""
        if not self.gui:
            return []
        return [
            "--start",
            "--quit-on-end",
            "--delay",
            f"{self.gui_delay_ms:g}",
            "--window-size",
            f"{GUI_WINDOW_SIZE[0]},{GUI_WINDOW_SIZE[1]}",
        ]

    def load(
        self,
        route_file: Path,
        seed: int,
        outputs: dict[str, Path] | None = None,
        additional: tuple[Path, ...] = (),
        log_file: Path | None = None,
    ) -> None:
        """Start SUMO (first call) or reload it with a new route file and seed (and additional
        files, e.g. the edge data of :mod:`kdqn_sumo.world.traffic`). With ``log_file`` SUMO's
        warnings are on and kept in that file; without, they are off."""
        route_file = Path(route_file)
        if not route_file.is_file():
            raise UserError(f"route file not found: {route_file}")
        if log_file is None and self.log_file is None and not self._running:
            log.info(
                "SUMO's warnings are off (--no-warnings); keep them with sumo_output_dir "
                "(kdqn-sumo run --sumo-output DIR): SUMO then writes DIR/epNNNNN_log.txt"
            )
        self.log_file = Path(log_file) if log_file is not None else None
        if self.log_file is not None:
            log.info("SUMO's messages of this simulation: %s", self.log_file)
        args = self._args(route_file, seed, outputs, self.log_file)
        if additional:
            args += ["-a", ",".join(str(p) for p in additional)]
        if self.gui:
            self._load_gui(args)
        else:
            self._load_libsumo(args, route_file)
        self._ego_subscribed = False
        self.time = 0.0
        self._neigh_cache = None
        self._routes = {}  # (ids are used again in the next episode, with other routes)
        self._emergency = {}
        self._ev_loss_start, self._ev_loss, self._ev_on_road = {}, {}, set()
        self._agent_ego = False
        self._collisions = []
        self._hdv_pairs = set()

    def _load_libsumo(self, args: list[str], route_file: Path) -> None:
        global _ACTIVE
        if _ACTIVE is not None and _ACTIVE is not self:
            # libsumo holds one simulation per process: the newest environment takes it over and
            # the older one can no longer step (it raises SimulationError until it is reset).
            _ACTIVE.close()
        try:
            if self._running:
                libsumo.load(args)
            else:
                libsumo.start(["sumo", *args])
                self._running = True
                _ACTIVE = self
        except libsumo.TraCIException as exc:
            self._running = False
            _ACTIVE = None if _ACTIVE is self else _ACTIVE
            with _suppress():
                libsumo.close()
            msg = " ".join(str(exc).split())
            raise UserError(f"SUMO could not load {route_file.name}: {msg}") from None

    def _load_gui(self, args: list[str]) -> None:
        """Start sumo-gui under traci (first call) or reload it; then set the view."""
        if self._running:
            try:
                self._sim.load(args)
            except (traci.TraCIException, traci.FatalTraCIError) as exc:
                self.close()
                raise SimulationError(f"sumo-gui could not reload: {exc}") from None
        else:
            check_gui_available()
            import sumolib

            binary = sumolib.checkBinary("sumo-gui")
            try:
                with contextlib.redirect_stdout(io.StringIO()):  # traci's "Retrying..." notes
                    traci.start([binary, *args], label=self._gui_label, doSwitch=False)
            except (traci.TraCIException, traci.FatalTraCIError) as exc:
                msg = " ".join(str(exc).split())
                raise UserError(f"could not start sumo-gui ({binary}): {msg}") from None
            self._sim = traci.getConnection(self._gui_label)
            self._running = True
        if self.gui_view is not None:
            self._sim.gui.setBoundary(GUI_VIEW, *self.gui_view)

    def close(self) -> None:
        """Close the simulation; safe to call twice."""
        global _ACTIVE
        if self._running:
            with _suppress():
                self._sim.close()
            self._running = False
        if self.gui:
            self._sim = libsumo  # the connection is gone; nothing may use it any more
        if _ACTIVE is self:
            _ACTIVE = None

    @property
    def running(self) -> bool:
        return self._running

    @property
    def output_time(self) -> float:
        """The time [s] under which SUMO's outputs (fcd, ...) list the state read now: SUMO labels
        a step's outputs with the time at which the step began, one step before its clock."""
        return self.time - self.step_length

    def screenshot(self, path: Path) -> None:
        """Ask sumo-gui for a picture of its view; SUMO writes it at the end of the next step."""
        if not (self.gui and self._running):
            raise SimulationError("screenshots need a running GUI simulation (gui=True)")
        self._sim.gui.screenshot(GUI_VIEW, str(path))

    def gui_boundary(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) [m] of what the GUI's view shows now."""
        (x0, y0), (x1, y1) = self._sim.gui.getBoundary(GUI_VIEW)
        return (x0, y0, x1, y1)

    # --- stepping ------------------------------------------------------------------------

    def step(self) -> None:
        if not self._running:
            raise SimulationError(
                "the simulation is closed (or was taken over by another environment)"
            )
        try:
            self._sim.simulationStep()
        except CommandError as exc:
            raise SimulationError(str(exc)) from None
        except traci.FatalTraCIError as exc:  # sumo-gui went away (its window was closed)
            self._running = False
            raise SimulationError(f"sumo-gui closed the connection: {exc}") from None
        self.time += self.step_length
        self._steps += 1
        if self.emergency_demand:
            self._emergency_step()
        if self._sim.simulation.getCollidingVehiclesNumber() == 0:
            self._collisions = []
            return
        self._collisions = [
            (c.collider, c.victim, c.type, c.lane) for c in self._sim.simulation.getCollisions()
        ]
        for collider, victim, *_ in self._collisions:
            if EGO_ID not in (collider, victim):
                self._hdv_pairs.add(frozenset((collider, victim)))

    def _emergency_step(self) -> None:
        """After a step with emergency vehicles in the demand: each one's time lost so far
        (SUMO's ``vehicle.getTimeLoss``, read every step while it is on the road), and the
        agent's ego kept out of SUMO's blue-light reactions. SUMO's device gives the vehicles
        ahead of an emergency vehicle lane-change mode 1605 (its own strategic and keep-right
        changes): for the ego that would be SUMO driving it, so its mode 0 is set again. (Its
        speed is ours anyway: the ego's speed command, given every step, replaces the braking
        the device asks of junction foes.)"""
        sim = self._sim
        for vid in sim.simulation.getDepartedIDList():
            if self.is_emergency(vid):
                self._ev_on_road.add(vid)
        for vid in tuple(self._ev_on_road):
            try:
                self._ev_loss[vid] = sim.vehicle.getTimeLoss(vid)
            except CommandError:  # arrived (or removed) in this step: its last value stands
                self._ev_on_road.discard(vid)
        if self._agent_ego and self._ego_subscribed:
            with _suppress():
                if sim.vehicle.getLaneChangeMode(EGO_ID) != LANE_CHANGE_MODE_EGO:
                    sim.vehicle.setLaneChangeMode(EGO_ID, LANE_CHANGE_MODE_EGO)

    def emergency_episode_start(self) -> None:
        """The ego's start: the emergency vehicles' time lost from now on is the episode's."""
        self._ev_loss = {v: self._ev_loss.get(v, 0.0) for v in self._ev_on_road}
        self._ev_loss_start = dict(self._ev_loss)

    def emergency_time_lost(self) -> tuple[int, float]:
        """(emergency vehicles on the road at some time since :meth:`emergency_episode_start`,
        their time lost in that time [s]: SUMO's timeLoss, the time a vehicle lost against
        driving at its desired speed, at its last reading less its value at the start)."""
        lost = sum(t - self._ev_loss_start.get(v, 0.0) for v, t in self._ev_loss.items())
        return len(self._ev_loss), max(0.0, lost)

    def colliding_pairs(self) -> list[tuple[str, str, str, str]]:
        """(collider, victim, type, lane) of every collision SUMO detected in the last step:
        SUMO's own record (its collision output's fields), the collider being the vehicle SUMO
        holds (more) responsible, ``type`` SUMO's word for it (``collision`` on a lane,
        ``junction`` inside one, ...), ``lane`` where it happened."""
        return self._collisions

    @property
    def hdv_collisions(self) -> int:
        """The distinct HDV-HDV collisions since the load (every step, the ego's insertion and
        the warm-up included): each pair of vehicles without the ego counted once, however many
        steps SUMO's collision output lists it (:func:`kdqn_sumo.world.sumo_outputs.collisions`
        counts the file the same way)."""
        return len(self._hdv_pairs)

    # --- vehicles --------------------------------------------------------------------------

    def add_route(self, route_id: str, edges: Iterable[str]) -> None:
        self._sim.route.add(route_id, list(edges))

    def add_vehicle(
        self, veh_id: str, route_id: str, type_id: str, lane: int, pos: float, speed: float | str
    ) -> None:
        """Insert a vehicle at the next step; ``speed`` in m/s, or a SUMO keyword like "max"
        (the highest safe speed, so that SUMO waits for a free slot instead of refusing)."""
        self._sim.vehicle.add(
            veh_id,
            route_id,
            typeID=type_id,
            departLane=str(lane),
            departPos=f"{pos:.3f}",
            departSpeed=speed if isinstance(speed, str) else f"{speed:.3f}",
        )

    def set_speed_factor(self, veh_id: str, factor: float) -> None:
        self._sim.vehicle.setSpeedFactor(veh_id, factor)

    def vehicle_ids(self) -> tuple[str, ...]:
        return tuple(self._sim.vehicle.getIDList())

    def remove(self, veh_id: str) -> None:
        with _suppress():
            self._sim.vehicle.remove(veh_id)

    def vehicles_on(self, edge_id: str) -> list[tuple[str, float]]:
        """(id, lane position) of the vehicles on an edge."""
        return [
            (v, self._sim.vehicle.getLanePosition(v))
            for v in self._sim.edge.getLastStepVehicleIDs(edge_id)
        ]

    def ring_circuits(self, n_arms: int) -> dict[int, list[list[tuple[str, float]]]]:
        """For each ring lane, its ``n_arms`` segments as lists of (lane id, length [m]): segment
        i runs from ``ring_m<i>`` through arm i+1's diverge junction, ``ring_a<i+1>`` and its
        merge junction up to (excluding) ``ring_m<i+1>``."""
        out: dict[int, list[list[tuple[str, float]]]] = {}
        for lane in (0, 1):
            segs = []
            for i in range(n_arms):
                seg = []
                cur = f"ring_m{i}_{lane}"
                stop = f"ring_m{(i + 1) % n_arms}_{lane}"
                for _ in range(8):
                    seg.append((cur, self._sim.lane.getLength(cur)))
                    nxt = None
                    for link in self._sim.lane.getLinks(cur):
                        to_lane, via = link[0], link[4]
                        info = self.lanes.get(to_lane)
                        if info is not None and info.road is Road.RING and info.ring_lane == lane:
                            nxt = (via, to_lane)
                            break
                    if nxt is None:
                        raise SimulationError(f"ring lane {cur} has no ring successor")
                    via, to_lane = nxt
                    while via and via != to_lane:  # internal lanes, split ones included
                        seg.append((via, self._sim.lane.getLength(via)))
                        via = self._sim.lane.getLinks(via)[0][0]
                    if to_lane == stop:
                        break
                    cur = to_lane
                segs.append(seg)
            out[lane] = segs
        return out

    def move_to(self, veh_id: str, lane_id: str, pos: float, speed: float) -> None:
        """Put a vehicle at a position on a lane of its route, driving at ``speed`` [m/s] with
        no acceleration carried over.

        Without an explicit previous acceleration SUMO back-computes one from the speed change
        over its last step ((speed - old speed) / 0.1 s: about 200 m/s^2 for a car moved at
        20 m/s from standstill), which a vehicle keeps until its next action step (HDVs decide
        every 0.2 s): it doubles its speed, then brakes at its emergency deceleration. Resetting
        the action offset makes the next step an action step, so the vehicle's plan for the lane
        ends ahead is made from its new place, not from the one it left.
        """
        sim = self._sim.vehicle
        sim.moveTo(veh_id, lane_id, pos, MOVE_REASON)
        self.set_current_speed(veh_id, speed)

    def set_current_speed(self, veh_id: str, speed: float) -> None:
        """Give a vehicle ``speed`` [m/s] now, as if it had driven at it over the last step (no
        acceleration carried over; see :meth:`move_to`), and make its next step an action step
        (it plans from this state)."""
        sim = self._sim.vehicle
        sim.setPreviousSpeed(veh_id, speed, 0.0)  # [m/s], prevAcceleration [m/s^2]
        sim.setActionStepLength(veh_id, sim.getActionStepLength(veh_id), True)

    def speed_and_gap(self, veh_id: str, distance: float = 200.0) -> tuple[float, float]:
        """A vehicle's SUMO speed [m/s] and its bumper-to-bumper gap [m] to the vehicle ahead on
        its route within ``distance`` (inf without one): the state the start is checked by."""
        sim = self._sim.vehicle
        lead = sim.getLeader(veh_id, distance)
        # getLeader's gap leaves out the follower's minGap; add it back for the bumper gap
        gap = lead[1] + sim.getMinGap(veh_id) if lead and lead[0] else math.inf
        return sim.getSpeed(veh_id), gap

    def followers(self, veh_id: str, distance: float) -> list[tuple[str, float, float, float]]:
        """(id, bumper-to-bumper gap [m] to the vehicle ahead of it, SUMO speed [m/s], desired
        speed [m/s] on its lane) of the vehicles behind ``veh_id`` on its lane and the lanes
        leading into it, within ``distance`` [m], nearest first."""
        sim = self._sim.vehicle
        out: list[tuple[str, float, float, float]] = []
        ahead, total = veh_id, 0.0
        while total < distance:
            fid, gap = sim.getFollower(ahead, distance - total)
            if not fid:
                break
            gap += sim.getMinGap(fid)  # getFollower leaves out the follower's minGap
            out.append((fid, gap, sim.getSpeed(fid), sim.getAllowedSpeed(fid)))
            total += gap + sim.getLength(fid)
            ahead = fid
        return out

    def lane_length(self, lane_id: str) -> float:
        return self._sim.lane.getLength(lane_id)

    def set_hdv_speed(self, veh_id: str, speed: float) -> None:
        """Command an HDV's speed within SUMO's safety checks (-1 hands it back to IDM)."""
        with _suppress():
            self._sim.vehicle.setSpeed(veh_id, speed)

    # --- the ego ---------------------------------------------------------------------------

    def setup_ego(self, agent_driven: bool = True) -> None:
        """Subscribe to the ego (after it has been inserted) and, if ``agent_driven``, hand it to
        our controller with SUMO's own checks off."""
        if agent_driven:
            self._sim.vehicle.setSpeedMode(EGO_ID, SPEED_MODE_EGO)
            self._sim.vehicle.setLaneChangeMode(EGO_ID, LANE_CHANGE_MODE_EGO)
        self._agent_ego = agent_driven
        self._sim.vehicle.subscribe(EGO_ID, _EGO_VARS)
        self._sim.vehicle.subscribeContext(
            EGO_ID, libsumo.CMD_GET_VEHICLE_VARIABLE, self.context_range, _CTX_VARS
        )
        self._ego_subscribed = True
        self._neigh_cache = None
        if self.gui:  # drawing only: colours and a highlight change nothing in the simulation
            self._sim.vehicle.setColor(EGO_ID, EGO_GUI_COLOUR)
            self._sim.vehicle.highlight(EGO_ID, EGO_GUI_COLOUR)

    def vehicle_poses(self) -> list[VehiclePose]:
        """Every vehicle's pose now, the ego's included (read only: for drawing the scene)."""
        sim = self._sim.vehicle
        out = []
        for vid in sim.getIDList():
            x, y = sim.getPosition(vid)
            out.append(
                VehiclePose(
                    vid,
                    x,
                    y,
                    _heading(sim.getAngle(vid)),
                    sim.getSpeed(vid),
                    sim.getLength(vid),
                    sim.getWidth(vid),
                )
            )
        return out

    def ego_raw(self) -> dict[int, object] | None:
        """The ego's subscribed variables after the last step, or None when it is gone."""
        res = self._sim.vehicle.getSubscriptionResults(EGO_ID)
        return res or None

    def ego_state(
        self,
        raw: dict[int, object] | None = None,
        *,
        speed: float | None = None,
        exit_arm: int | None = None,
    ) -> VehicleState | None:
        """The ego's state from its subscribed variables; ``speed`` [m/s] replaces SUMO's (the
        controller's own ground speed), ``exit_arm`` is its target outlet."""
        raw = raw if raw is not None else self.ego_raw()
        if raw is None:
            return None
        return self._state(EGO_ID, raw, speed, exit_arm)

    def neighbours(self) -> list[VehicleState]:
        """All other vehicles within ``context_range`` of the ego after the last step. Built
        once per step (the list is shared: do not modify it)."""
        cache = self._neigh_cache
        if cache is not None and cache[0] == self._steps:
            return cache[1]
        ctx = self._sim.vehicle.getContextSubscriptionResults(EGO_ID)
        out = [
            self._state(
                vid,
                raw,
                exit_arm=self._exit_of(vid, raw[libsumo.VAR_ROUTE_INDEX]),
                emergency=self.emergency_demand and self.is_emergency(vid),
            )  # fmt: skip
            for vid, raw in ctx.items()
            if vid != EGO_ID
        ]
        self._neigh_cache = (self._steps, out)
        return out

    def is_emergency(self, vid: str) -> bool:
        """Whether vehicle ``vid`` is of SUMO's vClass "emergency" (read once per episode)."""
        known = self._emergency.get(vid)
        if known is None:
            known = self._emergency[vid] = self._sim.vehicle.getVehicleClass(vid) == "emergency"
        return known

    def _exit_of(self, vid: str, route_index: int) -> int | None:
        """The arm by which vehicle ``vid`` leaves, once that is less than a lap away: the
        outlet that ends its SUMO route (HDV routes do not change) when at most
        ``2 n_arms - 2`` edges of the route are left after its current one (``route_index``);
        None before that (a circulating HDV laps the ring several times, passing its outlet) or
        for a route that ends elsewhere. (From the ring edge after its outlet's merge on: the
        next diverge of that arm is the one it leaves by.)"""
        route = self._routes.get(vid)
        if route is None:
            edges = self._sim.vehicle.getRoute(vid)
            last = self.lanes.get(f"{edges[-1]}_0")  # (the lane table names every arm)
            arm = last.arm if last is not None and last.road is Road.OUTLET else None
            self._routes[vid] = route = (arm, len(edges))
        arm, n_edges = route
        if arm is None or n_edges - 1 - route_index > 2 * self._n_arms - 2:
            return None
        return arm

    def set_ego_speed(self, speed: float, lane_id: str = "") -> None:
        """Command the ego's ground speed for the next step [m/s] (converted to SUMO's speed on
        ``lane_id``, see :func:`lane_table`); -1 hands it back to SUMO."""
        if speed == -1.0:
            self._sim.vehicle.setSpeed(EGO_ID, -1.0)
            return
        info = self.lanes.get(lane_id)
        self._sim.vehicle.setSpeed(EGO_ID, max(0.0, speed) / (info.ground_factor if info else 1.0))

    def ego_limits_ahead(self, lane_id: str, n: int = 2) -> list[tuple[float, float]]:
        """(ground distance [m] to its start, ground speed limit [m/s]) of each of the next ``n``
        lanes on the ego's route after ``lane_id`` (junction lanes included), nearest first."""
        info = self.lanes.get(lane_id)
        if info is None:
            return []
        try:
            pos = self._sim.vehicle.getLanePosition(EGO_ID)
            links = self._sim.vehicle.getNextLinks(EGO_ID)
        except CommandError:
            return []
        ahead = (self._sim.lane.getLength(lane_id) - pos) * info.ground_factor
        out: list[tuple[float, float]] = []
        for link in links:
            for nxt in (link[4], link[0]):  # the junction lane (if any), then the lane after it
                nxt_info = self.lanes.get(nxt) if nxt else None
                if nxt_info is None:
                    continue
                out.append((max(0.0, ahead), nxt_info.max_ground_speed))
                if len(out) == n:
                    return out
                ahead += self._sim.lane.getLength(nxt) * nxt_info.ground_factor
        return out

    def ego_leader(self, distance: float) -> tuple[str, float] | None:
        """(id, bumper-to-bumper gap [m]) of the vehicle ahead of the ego on its route within
        ``distance``, or None (no leader, or the ego is gone)."""
        try:
            lead = self._sim.vehicle.getLeader(EGO_ID, distance)
        except CommandError:
            return None
        if not lead or not lead[0]:
            return None
        return lead[0], max(0.0, float(lead[1]))

    def ego_road(self) -> str:
        """The id of the edge (or internal junction edge) the ego is on."""
        raw = self.ego_raw()
        return raw[libsumo.VAR_ROAD_ID] if raw else ""

    def edge_vehicle_counts(self, edge_ids: Iterable[str]) -> dict[str, int]:
        """Vehicles on each edge in the last step (the N_e of eq. 33)."""
        return {e: self._sim.edge.getLastStepVehicleNumber(e) for e in edge_ids}

    def set_ego_route(self, edges: Sequence[str]) -> None:
        """Give the ego a new route; it must start with the edge the ego is on."""
        self._sim.vehicle.setRoute(EGO_ID, list(edges))

    def change_ego_lane(self, lane_index: int) -> None:
        self._sim.vehicle.changeLane(EGO_ID, lane_index, self.step_length)

    def lane_info(self, lane_id: str) -> LaneInfo | None:
        return self.lanes.get(lane_id)

    def _ring_mean_factor(self, lane: int) -> float:
        """Ground length over driving length of a whole lap of ring lane ``lane`` (1.07 outer,
        0.93 inner by default)."""
        if self._ring_factors is None:
            n = len({i.arm for i in self.lanes.values() if i.road is Road.RING and not i.internal})
            self._ring_factors = {
                ln: sum(
                    length * self.lanes[lid].ground_factor for seg in segs for lid, length in seg
                )
                / sum(length for seg in segs for _, length in seg)
                for ln, segs in self.ring_circuits(n).items()
            }
        return self._ring_factors[lane]

    def _state(
        self,
        vid: str,
        raw: dict[int, object],
        speed: float | None = None,
        exit_arm: int | None = None,
        emergency: bool = False,
    ) -> VehicleState:
        """A vehicle's state, its speed over the ground. For other vehicles on the ring the
        factor of a whole lap is used, not the current lane's: their speed is kept over the
        predictions' horizon, across ring edges (factor 1.10 / 0.90), diverge junctions (1.0)
        and the two-lane merge junctions (1.06 / 0.94)."""
        x, y = raw[libsumo.VAR_POSITION]
        info = self.lanes.get(raw[libsumo.VAR_LANE_ID])
        factor = info.ground_factor if info else 1.0
        if (
            vid != EGO_ID
            and info is not None
            and info.road is Road.RING
            and info.ring_lane is not None
        ):
            factor = self._ring_mean_factor(info.ring_lane)
        return VehicleState(
            id=vid,
            x=x,
            y=y,
            speed=raw[libsumo.VAR_SPEED] * factor if speed is None else speed,
            heading=_heading(raw[libsumo.VAR_ANGLE]),
            road=info.road if info else Road.RING,
            ring_lane=info.ring_lane if info else None,
            lane_index=info.lane_index if info else int(raw[libsumo.VAR_LANE_INDEX]),
            arm=info.arm if info else None,
            accel=raw[libsumo.VAR_ACCELERATION],
            exit_arm=exit_arm,
            emergency=emergency,
        )


class _suppress:
    """Swallow libsumo errors on best-effort calls (removing a vehicle that already left...)."""

    def __enter__(self) -> None:
        return None

    def __exit__(self, exc_type, exc, tb) -> bool:
        return exc_type is not None and issubclass(exc_type, (*CommandError, RuntimeError))


def check_gui_available() -> None:
    """Raise a one-line :class:`UserError` when sumo-gui cannot open a window here: on Linux and
    other X11 systems it needs a display (``DISPLAY``; ``xvfb-run`` gives a virtual one)."""
    if sys.platform in ("win32", "darwin"):
        return
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UserError(
            "the GUI needs a display and DISPLAY is not set "
            "(run under xvfb-run for a virtual one, or leave the GUI off)"
        )
