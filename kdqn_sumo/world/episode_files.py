"""The files of an environment's episodes: the route file SUMO loads (the committed one,
:func:`default_route_file`, or one of
the env's own for a custom merging rate), SUMO's outputs and messages kept per episode
(``sumo_output_dir``), and the edge data of SUMO's traffic measures (``traffic_measures``) with
their reading at the episode's end. Nothing here changes the simulation; the env hands these
paths to :meth:`kdqn_sumo.world.sumo_adapter.SumoAdapter.load`.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_write_text
from kdqn_sumo.world import traffic
from kdqn_sumo.world.scenario import route_xml

if TYPE_CHECKING:
    from kdqn_sumo.world.geometry import RoundaboutGeometry
    from kdqn_sumo.world.idm import IdmConfig
    from kdqn_sumo.world.scenario import ScenarioConfig
    from kdqn_sumo.world.sumo_adapter import SumoAdapter

_PKG_ROOT = Path(__file__).resolve().parents[2]  # the repository (sumo_net/, scenarios/)
DEFAULT_NET = _PKG_ROOT / "sumo_net" / "roundabout.net.xml"


def default_route_file(mode: str, hdv_driver: str = "paper") -> Path:
    """The committed route file of ``mode`` with the HDV driver ``hdv_driver``:
    ``scenarios/<mode>.rou.xml`` for the paper's, ``scenarios/<mode>_<driver>.rou.xml`` else
    (``scenarios/generate.py`` writes them)."""
    stem = mode if hdv_driver == "paper" else f"{mode}_{hdv_driver}"
    return _PKG_ROOT / "scenarios" / f"{stem}.rou.xml"


SUMO_OUTPUT_KINDS = ("tripinfo", "fcd", "collision")  # SUMO's files kept per episode
SUMO_LOG_SUFFIX = "_log.txt"  # ... and SUMO's messages, warnings on: <prefix>_log.txt


def episode_output_prefix(output_dir: Path | str, episode: int) -> Path:
    """The common prefix of one episode's files in a ``sumo_output_dir``: SUMO's are
    ``<prefix>_<kind>.xml`` for each of :data:`SUMO_OUTPUT_KINDS`; the episode is the env's
    reset count (0 for the first episode)."""
    return Path(output_dir) / f"ep{int(episode):05d}"


class FilesConfig(Protocol):
    """What the files read of the environment's configuration (``kdqn_sumo.env.EnvConfig``)."""

    @property
    def scenario(self) -> ScenarioConfig: ...  # the demand (its merging rate)

    @property
    def custom_demand(self) -> bool: ...  # a merging rate of its own: a route file written

    @property
    def route_path(self) -> Path: ...  # the committed route file

    mode: str
    hdv_driver: str
    geometry: RoundaboutGeometry
    idm: IdmConfig
    ego_accel_max: float  # [m/s^2]
    ego_decel_max: float  # [m/s^2]
    step_length: float  # [s]
    decision_period: int  # [steps]
    traffic_measures: bool
    sumo_output_dir: str  # "" = none kept


class EpisodeFiles:
    """The route file of an environment and the files of each of its episodes.

    Raises:
        UserError: the route file does not exist.
    """

    def __init__(self, cfg: FilesConfig) -> None:
        self.cfg = cfg
        self.geo = cfg.geometry
        self._route_dir = None  # the env's own files (a route file, the edge data), if any
        self.route_path = cfg.route_path
        if cfg.custom_demand or cfg.traffic_measures:
            self._route_dir = tempfile.TemporaryDirectory(prefix="kdqn_env_")
        if cfg.custom_demand:  # this demand's merging flows, in a route file of this env's own
            self.route_path = Path(self._route_dir.name) / f"{cfg.mode}_custom.rou.xml"
            atomic_write_text(
                self.route_path,
                route_xml(
                    cfg.scenario,
                    cfg.geometry,
                    cfg.idm,
                    cfg.ego_accel_max,
                    cfg.ego_decel_max,
                    cfg.hdv_driver,
                ),  # fmt: skip
            )
        if not self.route_path.is_file():
            raise UserError(f"route file not found: {self.route_path}")
        self._edge_data: Path | None = None  # this episode's edge data
        self._ring_lengths: dict[str, float] | None = None  # [m] (read once: fixed network)

    def cleanup(self) -> None:
        """Remove the env's own files (idempotent)."""
        if self._route_dir is not None:
            self._route_dir.cleanup()
            self._route_dir = None

    def measure_files(self, episode: int) -> tuple[Path, ...]:
        """The additional file of this episode's edge data (kept beside SUMO's outputs when they
        are kept), or nothing without ``traffic_measures``."""
        if not self.cfg.traffic_measures:
            return ()
        work = Path(self._route_dir.name)
        if self.cfg.sumo_output_dir:
            prefix = episode_output_prefix(self.cfg.sumo_output_dir, episode)
            self._edge_data = Path(f"{prefix}_edgedata.xml")
        else:
            self._edge_data = work / "edgedata.xml"
        add = work / "measures.add.xml"
        period = self.cfg.decision_period * self.cfg.step_length  # [s] one interval a decision
        edges = (*traffic.ring_edges(self.geo), *traffic.entry_edges(self.geo))
        add.write_text(traffic.edge_data_additional(self._edge_data.resolve(), edges, period))
        return (add,)

    def traffic(self, adapter: SumoAdapter, begin_s: float) -> dict[str, float] | None:
        """SUMO's measures of the episode so far (its whole intervals) from ``begin_s`` [s] of
        SUMO time, or None."""
        if self._ring_lengths is None:
            self._ring_lengths = {
                e: adapter.lane_length(f"{e}_0") for e in traffic.ring_edges(self.geo)
            }
        m = traffic.read_measures(
            self._edge_data, self._ring_lengths, traffic.entry_edges(self.geo),
            begin_s=begin_s,
        )  # fmt: skip
        return None if m is None else m.as_dict()

    def sumo_log(self, episode: int) -> Path | None:
        """SUMO's messages of this episode (warnings on) beside its outputs, or None (off)."""
        if not self.cfg.sumo_output_dir:
            return None
        prefix = episode_output_prefix(self.cfg.sumo_output_dir, episode)
        return Path(f"{prefix}{SUMO_LOG_SUFFIX}")

    def sumo_outputs(self, episode: int) -> dict[str, Path] | None:
        """SUMO's output files of this episode by kind, or None (off)."""
        if not self.cfg.sumo_output_dir:
            return None
        prefix = episode_output_prefix(self.cfg.sumo_output_dir, episode)
        return {kind: Path(f"{prefix}_{kind}.xml") for kind in SUMO_OUTPUT_KINDS}


__all__ = [
    "DEFAULT_NET",
    "SUMO_LOG_SUFFIX",
    "SUMO_OUTPUT_KINDS",
    "EpisodeFiles",
    "FilesConfig",
    "default_route_file",
    "episode_output_prefix",
]
