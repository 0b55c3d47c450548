"""Per-episode metrics and the per-episode CSV (INTERFACE.md), written outside the env.

:class:`EpisodeRecorder` folds the ``info`` dict of every ``env.step`` into one row;
:class:`EpisodeCsv` writes rows atomically (the whole file is rewritten through a temporary
file, so an interrupted run never leaves half a row behind).
"""

from __future__ import annotations

import csv
import io
import math
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_write_text, check_writable_file

TRAFFIC_COLUMNS = (
    "ring_density_veh_per_km", "ring_flow_veh_per_h", "ring_speed_mps", "entry_wait_s",
)  # fmt: skip
CSV_COLUMNS: tuple[str, ...] = (
    "algo",
    "mode",
    "seed",
    "episode",
    "phase",
    "steps",
    "sim_time_s",
    "reward",
    "collision",
    "arrived",
    "truncated",
    "avg_speed_mps",
    "travel_time_s",
    "lane_changes",
    "inspector_overrides",
    "mpc_fallbacks",
    "min_ttc_s",
    "mpc_solves",
    "speed_std_mps",
    "end_reason",
    "entry_arm",
    "exit_arm",
    "distance_m",
    "episode_seed",
    # SUMO's traffic measures (kdqn_sumo.world.traffic), with --traffic-measures; empty without
    "ring_density_veh_per_km",
    "ring_flow_veh_per_h",
    "ring_speed_mps",
    "entry_wait_s",
    # SUMO's record of the ego's collision (collision output): "collider" (SUMO holds the ego
    # responsible) or "victim", SUMO's type ("collision" on a lane, "junction" inside one...)
    # and the lane; empty without a collision
    "collision_role",
    "collision_type",
    "collision_lane",
    # the distinct HDV-HDV collisions of the episode in SUMO's collision output (each pair of
    # vehicles once; the warm-up and the ego's insertion included)
    "hdv_collisions",
)
# SUMO's emergency vehicles (issue 32), only with an emergency rate > 0 (so that every other CSV
# keeps its bytes): how many were on the road during the episode (from the ego's start), and
# the time they lost in it [s], SUMO's timeLoss (TraCI's vehicle.getTimeLoss: the time lost
# against driving at their desired speed; tripinfo's timeLoss only counts finished trips, and
# most are not finished when a 60 s episode ends).
EMERGENCY_COLUMNS: tuple[str, ...] = ("emergency_vehicles", "emergency_time_lost_s")


@dataclass
class EpisodeRecorder:
    """Accumulates one episode from ``(reward, terminated, truncated, info)`` of each step.

    Works with any gymnasium env; the roundabout-specific fields fall back to neutral values
    when ``info`` lacks them (e.g. on CartPole).
    """

    algo: str
    mode: str
    seed: int
    episode: int
    phase: str = "train"
    steps: int = 0
    reward: float = 0.0
    collision: bool = False
    arrived: bool = False
    truncated: bool = False
    lane_changes: int = 0
    inspector_overrides: int = 0
    mpc_fallbacks: int = 0
    mpc_solves: int = 0
    min_ttc_s: float = math.inf
    sim_time_s: float = 0.0
    end_reason: str = ""
    entry_arm: int | str = ""
    exit_arm: int | str = ""
    distance_m: float = 0.0  # [m] the ego's ground distance (sum of info["distance_m"])
    episode_seed: int | str = ""  # the seed SUMO and the scene were reset with
    traffic: dict[str, float] | None = None  # SUMO's measures at the episode's end, if asked
    collision_role: str = ""  # SUMO's record of the ego's collision (see CSV_COLUMNS)
    collision_type: str = ""
    collision_lane: str = ""
    hdv_collisions: int = 0  # the episode's distinct HDV-HDV collisions (info, cumulative)
    emergency: dict[str, float] | None = None  # the emergency vehicles' (info, episode's end)
    _speed_sum: float = 0.0
    _speed_sq_sum: float = 0.0
    _speed_n: int = 0
    _travel_time_s: float | None = field(default=None, repr=False)

    def start(self, info: Mapping[str, Any]) -> None:
        """Record what ``reset`` returned."""
        self.entry_arm = info.get("entry_arm", "")
        self.exit_arm = info.get("exit_arm", "")
        self.episode_seed = info.get("episode_seed", "")
        self.hdv_collisions = int(info.get("hdv_collisions", 0))

    def step(
        self, reward: float, terminated: bool, truncated: bool, info: Mapping[str, Any]
    ) -> None:
        self.steps += 1
        self.reward += float(reward)
        self.collision |= bool(info.get("collision", False))
        self.arrived |= bool(info.get("arrived", False))
        self.truncated = bool(truncated) and not terminated
        self.lane_changes += int(info.get("lane_change", 0))
        self.inspector_overrides += int(bool(info.get("inspector_override", False)))
        self.mpc_fallbacks += int(info.get("mpc_fallbacks_step", info.get("mpc_fallback", 0)))
        self.mpc_solves += int(info.get("mpc_solves_step", 0))
        self.distance_m += float(info.get("distance_m", 0.0))
        self.hdv_collisions = max(self.hdv_collisions, int(info.get("hdv_collisions", 0)))
        if info.get("traffic") is not None:
            self.traffic = dict(info["traffic"])
        if info.get("emergency") is not None:
            self.emergency = dict(info["emergency"])
        if info.get("collision_role") and not self.collision_role:
            self.collision_role = str(info["collision_role"])
            self.collision_type = str(info.get("collision_type", ""))
            self.collision_lane = str(info.get("collision_lane", ""))
        ttc = info.get("min_ttc_s")
        if ttc is not None:
            self.min_ttc_s = min(self.min_ttc_s, float(ttc))
        # Speed samples: one per simulation step when the env provides them, else per action.
        samples = info.get("speed_samples")
        if samples is None and "speed" in info:
            samples = (info["speed"],)
        for v in samples or ():
            self._speed_sum += v
            self._speed_sq_sum += v * v
            self._speed_n += 1
        self.sim_time_s = float(info.get("sim_time_s", self.steps))
        if terminated or truncated:
            self.end_reason = str(
                info.get("end_reason", "terminated" if terminated else "truncated")
            )
            if self.arrived:
                self._travel_time_s = float(info.get("travel_time_s", self.sim_time_s))

    @property
    def avg_speed(self) -> float:
        return self._speed_sum / self._speed_n if self._speed_n else 0.0

    @property
    def speed_std(self) -> float:
        if self._speed_n < 2:
            return 0.0
        mean = self.avg_speed
        var = max(0.0, self._speed_sq_sum / self._speed_n - mean * mean)
        return math.sqrt(var)

    def row(self) -> dict[str, Any]:
        row = self._row()
        if self.emergency is not None:  # (only with emergency vehicles in the demand)
            row["emergency_vehicles"] = int(self.emergency["vehicles"])
            row["emergency_time_lost_s"] = round(float(self.emergency["time_lost_s"]), 3)
        return row

    def _row(self) -> dict[str, Any]:
        return {
            "algo": self.algo,
            "mode": self.mode,
            "seed": self.seed,
            "episode": self.episode,
            "phase": self.phase,
            "steps": self.steps,
            "sim_time_s": round(self.sim_time_s, 3),
            "reward": round(self.reward, 6),
            "collision": int(self.collision),
            "arrived": int(self.arrived),
            "truncated": int(self.truncated),
            "avg_speed_mps": round(self.avg_speed, 4),
            "travel_time_s": "" if self._travel_time_s is None else round(self._travel_time_s, 3),
            "lane_changes": self.lane_changes,
            "inspector_overrides": self.inspector_overrides,
            "mpc_fallbacks": self.mpc_fallbacks,
            "min_ttc_s": "" if math.isinf(self.min_ttc_s) else round(self.min_ttc_s, 4),
            "mpc_solves": self.mpc_solves,
            "speed_std_mps": round(self.speed_std, 4),
            "end_reason": self.end_reason,
            "entry_arm": self.entry_arm,
            "exit_arm": self.exit_arm,
            "distance_m": round(self.distance_m, 3),
            "episode_seed": self.episode_seed,
            **{
                k: ""
                if self.traffic is None or not math.isfinite(v := self.traffic.get(k, math.nan))
                else round(v, 4)
                for k in TRAFFIC_COLUMNS
            },
            "collision_role": self.collision_role,
            "collision_type": self.collision_type,
            "collision_lane": self.collision_lane,
            "hdv_collisions": self.hdv_collisions,
        }


class EpisodeCsv:
    """The per-episode CSV, always rewritten whole and atomically (never a half-written file).

    :meth:`append` rewrites it at once, or with ``min_interval_s > 0`` at most that often (a
    long training run would otherwise spend O(episodes^2) in rewriting); :meth:`flush` writes it
    now (training flushes at every checkpoint and at the end).
    """

    def __init__(
        self, path: Path, rows: Iterable[Mapping[str, Any]] = (), min_interval_s: float = 0.0
    ) -> None:
        self.path = check_writable_file(Path(path))
        self.rows: list[dict[str, Any]] = [dict(r) for r in rows]
        self.min_interval_s = float(min_interval_s)  # [s] wall time between two rewrites
        self._written_at = -math.inf
        self.pending = 0  # rows appended since the last write

    def append(self, row: Mapping[str, Any]) -> None:
        self.rows.append(dict(row))
        self.pending += 1
        if time.monotonic() - self._written_at >= self.min_interval_s:
            self.flush()

    def flush(self) -> None:
        buf = io.StringIO()
        columns = list(CSV_COLUMNS)
        if any("emergency_vehicles" in r for r in self.rows):
            columns += EMERGENCY_COLUMNS
        writer = csv.DictWriter(
            buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n", restval=""
        )
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_text(self.path, buf.getvalue())
        self._written_at = time.monotonic()
        self.pending = 0


def resumable_rows(path: Path, **expect: Any) -> list[dict[str, Any]]:
    """The rows of a per-episode CSV that ``--resume`` continues (``run``, ``eval``).

    A missing file is a run not yet started (no rows). Otherwise the file must be one of ours
    with episodes ``0 .. n-1`` whose ``expect`` columns (e.g. ``algo``, ``mode``, ``seed``)
    match the command: continuing another run's CSV would mix two runs in one file.

    Raises:
        UserError: the file is not such a CSV, or it belongs to another run.
    """
    path = Path(path)
    if not path.exists():
        return []
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            header = reader.fieldnames or []
            rows = list(reader)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UserError(f"--resume: cannot read {path} ({exc})") from None
    missing = [c for c in CSV_COLUMNS if c not in header]
    if missing:
        raise UserError(f"--resume: {path} is not a per-episode CSV (no column {missing[0]})")
    for i, row in enumerate(rows):
        if None in row or any(v is None for v in row.values()):
            raise UserError(f"--resume: {path} row {i + 1} is incomplete")
        if row["episode"] != str(i):
            raise UserError(f"--resume: {path} row {i + 1} is episode {row['episode']}, not {i}")
        for key, value in expect.items():
            if row[key] != str(value):
                raise UserError(
                    f"--resume: {path} holds {key}={row[key]}, the command asks for "
                    f"{key}={value}; use another --csv"
                )
    return rows
