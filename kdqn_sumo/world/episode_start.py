"""The start of an episode (paper Sec. III-C, "Starting State"): everything that builds the world
at ``reset`` once SUMO has loaded the scenario. The circulating HDVs are placed at random on the
ring at their start speeds, spread by a random warm-up, then the ego is inserted on its
entrance, and the HDVs that could not have been behind it (in its way, or unable to brake for
it) are removed. Every random draw comes from the episode's generator, in a fixed order.

Only the adapter talks to SUMO; this module tells it what to do, in the order that makes the
episode (the fixed-seed checks compare it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from kdqn_sumo.errors import SimulationError
from kdqn_sumo.world.idm import IdmConfig, start_speed
from kdqn_sumo.world.records import VEHICLE_LENGTH
from kdqn_sumo.world.scenario import (
    EGO_TYPE,
    HDV_TYPE,
    ScenarioConfig,
    route_id,
    sample_circulating,
    start_speeds,
)
from kdqn_sumo.world.sumo_adapter import EGO_ID
from kdqn_sumo.world.sumo_adapter import VAR_LANE as _LANE
from kdqn_sumo.world.sumo_adapter import VAR_SPEED as _SPEED

if TYPE_CHECKING:
    from kdqn_sumo.world.geometry import RoundaboutGeometry
    from kdqn_sumo.world.sumo_adapter import SumoAdapter

EGO_FOLLOWER_CHECK_M = 150.0  # [m] behind the ego at its start: followers that must brake for it


def draw_trip(
    rng: np.random.Generator,
    n_arms: int,
    entry: int | None,
    exit_: int | None,
    ego_lane: int | None,
) -> tuple[int, int, int]:
    """The ego's entry arm, exit arm (1 to ``n_arms - 1`` arms after the entry) and lane, each
    drawn at random unless given. All three are drawn whatever is given, so that the episode's
    later draws do not depend on it.

    Raises:
        ValueError: the exit is the entry.
    """
    n = n_arms
    draw_entry, draw_exit, draw_lane = (
        int(rng.integers(n)),
        int(rng.integers(1, n)),
        int(rng.integers(2)),
    )
    entry = draw_entry if entry is None else int(entry) % n
    exit_ = (entry + draw_exit) % n if exit_ is None else int(exit_) % n
    if exit_ == entry:
        raise ValueError("exit_arm must differ from entry_arm")
    ego_lane = draw_lane if ego_lane is None else int(ego_lane)
    return entry, exit_, ego_lane


class StartConfig(Protocol):
    """What the start reads of the environment's configuration (``kdqn_sumo.env.EnvConfig``)."""

    @property
    def scenario(self) -> ScenarioConfig: ...  # the demand: how many HDVs, their spacing, warm-up

    geometry: RoundaboutGeometry
    idm: IdmConfig
    step_length: float  # [s] SUMO step
    ego_start_distance: float  # [m] from the ego's start to the end of its entrance
    ego_initial_speed: float  # [m/s]
    ego_driver: str  # "agent" (our controller) or "sumo"


class EpisodeStart:
    """Builds the world of each episode in a loaded simulation: :meth:`populate`."""

    def __init__(self, adapter: SumoAdapter, cfg: StartConfig) -> None:
        self.adapter = adapter
        self.cfg = cfg
        self.geo = cfg.geometry
        self.dt = cfg.step_length  # [s]
        self._circuits: dict[int, list[list[tuple[str, float]]]] | None = None  # the ring lanes

    def populate(self, rng: np.random.Generator, entry: int, exit_: int, ego_lane: int) -> int:
        """Insert the circulating HDVs, warm up, then insert the ego on its entrance; returns
        how many of the circulating HDVs are still in the simulation at the ego's start."""
        cfg, ad = self.cfg, self.adapter
        scen = cfg.scenario
        if self._circuits is None:  # (read once: the network does not change)
            self._circuits = ad.ring_circuits(self.geo.n_arms)
        lengths = {
            lane: [sum(ln for _, ln in seg) for seg in segs]
            for lane, segs in self._circuits.items()
        }
        spawns = sample_circulating(rng, scen, self.geo, lengths, scen.min_spacing)
        # Each HDV's desired speed on the ring (SUMO's: its speed factor times the lane's limit,
        # the lowest on its lane's circuit), and the speed its gap allows at the start.
        limits = {
            lane: min(ad.lane_info(lid).max_speed for seg in segs for lid, _ in seg)
            for lane, segs in self._circuits.items()
        }
        desired = [sp.speed / self.geo.speed_limit * limits[sp.lane] for sp in spawns]
        speeds = start_speeds(spawns, lengths, desired, cfg.idm)
        # SUMO cannot insert vehicles into a busy ring at speed (its insertion checks need the
        # braking distance of the follower free). So each HDV is inserted standing on its entrance,
        # at a free spot, and then moved onto its sampled ring position at its start speed.
        per_arm: dict[int, int] = {}
        for k, sp in enumerate(spawns):
            j = per_arm.get(sp.arm, 0)
            per_arm[sp.arm] = j + 1
            ad.add_route(f"circ{k}", sp.edges)
            ad.add_vehicle(sp.id, f"circ{k}", HDV_TYPE, j % 2, 5.0 + 8.0 * (j // 2), 0.0)
        ad.step()
        for sp, v in zip(spawns, speeds, strict=True):
            lane_id, pos = _locate(self._circuits[sp.lane][sp.arm], sp.offset)
            ad.move_to(sp.id, lane_id, pos, v)
            ad.set_speed_factor(sp.id, sp.speed / self.geo.speed_limit)
        ids = {sp.id for sp in spawns}
        extra = float(rng.uniform(scen.warmup_min, scen.warmup_max))
        for _ in range(max(1, round(extra / self.dt))):
            ad.step()
        present = set(ad.vehicle_ids())
        n_circulating = len(ids & present)
        # The ego, ego_start_distance before the end of its entrance. HDVs in its way are
        # removed: from 15 m ahead back to 60 m behind (a follower at 20 m/s needs that much room
        # for SUMO to insert the ego in front of it).
        in_edge = f"in{entry}"
        pos = ad.lane_length(f"{in_edge}_0") - cfg.ego_start_distance
        for vid, p in ad.vehicles_on(in_edge):
            if pos - 60.0 < p < pos + 15.0:
                ad.remove(vid)
        # "max": the highest safe speed, so a queue ahead delays nothing; then capped at the
        # configured initial speed (the ego starts at min(initial speed, safe speed)).
        ad.add_vehicle(EGO_ID, route_id(entry, exit_), EGO_TYPE, ego_lane, pos, "max")
        for _ in range(50):  # SUMO retries a pending insertion every step
            ad.step()
            if EGO_ID in ad.vehicle_ids():
                break
        else:
            raise SimulationError("the ego could not be inserted within 5 s")
        ad.setup_ego(agent_driven=cfg.ego_driver == "agent")
        raw = ad.ego_raw()
        # The HDVs behind the ego on its lane that could not brake comfortably for it at its
        # start speed (the rule the circulating HDVs are placed by) were never there: removed,
        # as those in its way are.
        v_start = min(raw[_SPEED], cfg.ego_initial_speed) if raw is not None else 0.0
        lead_v, extra = v_start, 0.0  # the nearest kept vehicle ahead: speed, gap added [m]
        for vid, gap, v, v_desired in ad.followers(EGO_ID, EGO_FOLLOWER_CHECK_M):
            if v > start_speed(gap + extra, lead_v, v_desired, cfg.idm) + 1e-6:
                ad.remove(vid)  # the next one follows from further back
                extra += gap + VEHICLE_LENGTH
            else:
                lead_v, extra = v, 0.0
        if raw is not None and raw[_SPEED] > cfg.ego_initial_speed:
            # Placed at the initial speed, as the HDVs are (no braking from SUMO's insertion
            # speed in one step, which SUMO reads as 150 m/s^2 of emergency braking).
            ad.set_current_speed(EGO_ID, cfg.ego_initial_speed)
            if cfg.ego_driver == "agent":
                ad.set_ego_speed(cfg.ego_initial_speed, raw[_LANE])
            ad.step()
        return n_circulating


def _locate(segment: list[tuple[str, float]], offset: float) -> tuple[str, float]:
    """(lane id, position) at ``offset`` [m] along a ring segment's lanes."""
    for lane_id, length in segment:
        if offset < length:
            return lane_id, offset
        offset -= length
    lane_id, length = segment[-1]
    return lane_id, max(0.0, length - 0.1)


__all__ = ["EGO_FOLLOWER_CHECK_M", "EpisodeStart", "StartConfig", "draw_trip"]
