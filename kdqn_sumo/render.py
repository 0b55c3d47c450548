"""Pictures of the roundabout: the environment's ``render()`` and ``kdqn-sumo render``.

Two views of the same drawing (the network's lanes from sumolib, vehicles as oriented boxes):

* :class:`SceneViewer` draws the scene *now* for ``RoundaboutEnv.render`` (an RGB array, or a
  matplotlib window in ``"human"`` mode): every vehicle, the ego in red, its planned route and
  lane, the inspector's last override;
* ``kdqn-sumo render DIR --episode N --out PNG [--gif GIF]`` draws a *finished* episode from the
  files that ``kdqn-sumo run --sumo-output DIR`` keeps: SUMO's fcd output (every vehicle at every
  step) and the decision log beside it (:mod:`kdqn_sumo.decision_log`): the ego's path coloured
  by its speed over the ground, the HDVs' paths, the inspector's overrides and the MPC's
  fallbacks marked where the decision was taken, a collision where it happened; as a PNG, and as
  an animated GIF.

Nothing here talks to SUMO: the scene comes from the environment (through its adapter), an
episode from SUMO's files. matplotlib draws on its Agg canvas (no display needed) except for the
``"human"`` window.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from kdqn_sumo.errors import UserError
from kdqn_sumo.records import VEHICLE_LENGTH, VEHICLE_WIDTH, VehiclePose

if TYPE_CHECKING:  # the env imports this module when it first renders: no import at run time
    from kdqn_sumo.decision_log import Decision
    from kdqn_sumo.env import OverrideMark

FIGURE_SIZE_IN = 6.0  # [in] square figure
DPI = 100  # [px/in]: 600 x 600 px images
SPEED_MAX = 25.0  # [m/s] top of the speed colour scale (the edges' speed limit)
VIEW_MARGIN = 5.0  # [m] around the network's bounding box
EPISODE_VIEW_MIN = 45.0  # [m] half-size of an episode picture at least: the whole ring in view
GIF_STEP_S = 0.5  # [s] of simulated time between two GIF frames (default)
GIF_FPS = 10.0  # [frames/s] GIF playback (default: 5x real time with 0.5 s frames)
HDV_TAIL_S = 2.0  # [s] of each HDV's recent path drawn behind it in a GIF frame
_FILE_BACKENDS = ("agg", "pdf", "ps", "svg", "pgf", "cairo", "template")  # matplotlib, no window

ROAD_COLOUR = "#a3a3a3"
ROAD_EDGE_COLOUR = "#e6e6e6"
BACKGROUND = "#f4f1ea"
EGO_COLOUR = "#e41a1c"
HDV_COLOUR = "#377eb8"
ROUTE_COLOUR = "#ffd92f"
OVERRIDE_COLOUR = "#ff7f00"
FALLBACK_COLOUR = "#984ea3"
COLLISION_COLOUR = "#000000"


# --------------------------------------------------------------------------------------------
# The network
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LaneShape:
    """One lane of the network as drawn: its centre line and width; a junction lane also says
    which connection it carries (so that a route can be drawn through the junctions)."""

    id: str
    edge: str
    index: int
    points: tuple[tuple[float, float], ...]  # [m] centre line
    width: float  # [m]
    connects: tuple[str, str, int] | None = None  # junction lane: (from edge, to edge, to lane)

    def on_route(self, edges: Sequence[str]) -> bool:
        """Whether a vehicle following ``edges`` drives on this lane (or one beside it)."""
        if self.connects is None:
            return self.edge in edges
        pairs = set(zip(edges, edges[1:], strict=False))
        return self.connects[:2] in pairs

    @property
    def lane_number(self) -> int:
        """The lane's index on the road it belongs to (a junction lane: that of its target)."""
        return self.index if self.connects is None else self.connects[2]


@lru_cache(maxsize=4)
def network_lanes(net_file: str) -> tuple[LaneShape, ...]:
    """Every lane of a SUMO network, junction lanes included (read once per file).

    Raises:
        UserError: the file is missing or not a SUMO network.
    """
    path = Path(net_file)
    if not path.is_file():
        raise UserError(f"network file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise UserError(f"malformed network file {path}: {exc}") from None
    # Junction lanes: the connection (from edge, to edge, to lane) each carries; a connection's
    # first junction lane is its "via", later ones are the vias of connections from junction lanes.
    connects: dict[str, tuple[str, str, int]] = {}
    conns = list(root.iter("connection"))
    for _ in range(4):  # chains of junction lanes are short (two lanes at most here)
        for c in conns:
            via, frm = c.get("via"), c.get("from", "")
            if not via or via in connects:
                continue
            if not frm.startswith(":"):
                connects[via] = (frm, c.get("to", ""), int(c.get("toLane", 0)))
            elif f"{frm}_{c.get('fromLane')}" in connects:
                connects[via] = connects[f"{frm}_{c.get('fromLane')}"]
    out = []
    try:
        for edge in root.iter("edge"):
            for lane in edge.iter("lane"):
                pts = tuple(tuple(map(float, p.split(",")[:2])) for p in lane.get("shape").split())
                if len(pts) < 2:
                    continue
                out.append(
                    LaneShape(
                        lane.get("id"),
                        edge.get("id"),
                        int(lane.get("index")),
                        pts,
                        float(lane.get("width", 3.2)),  # SUMO's default lane width [m]
                        connects.get(lane.get("id")),
                    )
                )
    except (AttributeError, TypeError, ValueError) as exc:
        raise UserError(f"{path} is not a SUMO network: {exc}") from None
    if not out:
        raise UserError(f"{path} has no lanes to draw")
    return tuple(out)


def lane_outline(points: Sequence[tuple[float, float]], width: float) -> np.ndarray:
    """The polygon [m] covered by a lane: its centre line offset by half its width each side,
    (2 n, 2), left side forwards then right side backwards."""
    p = np.asarray(points, dtype=float)  # (n, 2)
    seg = np.diff(p, axis=0)  # (n-1, 2)
    seg /= np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-9)
    normal_seg = np.stack([-seg[:, 1], seg[:, 0]], axis=1)  # (n-1, 2) left normals
    normal = np.empty_like(p)  # (n, 2): the mean of the adjacent segments' normals
    normal[0], normal[-1] = normal_seg[0], normal_seg[-1]
    normal[1:-1] = normal_seg[:-1] + normal_seg[1:]
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
    half = 0.5 * width
    return np.concatenate([p + half * normal, (p - half * normal)[::-1]])


def network_bounds(lanes: Iterable[LaneShape]) -> tuple[float, float, float, float]:
    """(xmin, ymin, xmax, ymax) [m] of the lanes' centre lines, with :data:`VIEW_MARGIN`."""
    pts = np.array([pt for lane in lanes for pt in lane.points])
    (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
    return (x0 - VIEW_MARGIN, y0 - VIEW_MARGIN, x1 + VIEW_MARGIN, y1 + VIEW_MARGIN)


# --------------------------------------------------------------------------------------------
# Drawing helpers (matplotlib Axes)
# --------------------------------------------------------------------------------------------


def new_figure(with_colourbar: bool = False) -> tuple[Any, Any, Any]:
    """(figure, axes, colour-bar axes or None) on an Agg canvas: no display needed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(FIGURE_SIZE_IN, FIGURE_SIZE_IN), dpi=DPI, facecolor=BACKGROUND)
    FigureCanvasAgg(fig)
    return fig, *_layout(fig, with_colourbar)


def _layout(fig: Any, with_colourbar: bool) -> tuple[Any, Any]:
    if with_colourbar:
        ax = fig.add_axes((0.02, 0.02, 0.84, 0.9))
        cax = fig.add_axes((0.88, 0.1, 0.03, 0.74))
    else:
        ax, cax = fig.add_axes((0.02, 0.02, 0.96, 0.9)), None
    return ax, cax


def figure_to_array(fig: Any) -> np.ndarray:
    """The figure's pixels, (H, W, 3) uint8."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def draw_network(
    ax: Any, lanes: Sequence[LaneShape], view: tuple[float, float, float, float] | None = None
) -> None:
    """The lanes as grey polygons on the background; the axes show ``view`` (xmin, ymin, xmax,
    ymax) [m], by default the whole network."""
    from matplotlib.collections import PolyCollection

    ax.set_facecolor(BACKGROUND)
    ax.add_collection(
        PolyCollection(
            [lane_outline(lane.points, lane.width) for lane in lanes],
            facecolors=ROAD_COLOUR,
            edgecolors=ROAD_EDGE_COLOUR,
            linewidths=0.3,
            zorder=1,
        )
    )
    x0, y0, x1, y1 = view or network_bounds(lanes)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for spine in ax.spines.values():
        spine.set_visible(False)


def draw_vehicles(ax: Any, vehicles: Iterable[VehiclePose], ego_id: str) -> None:
    """Every vehicle as its oriented box: the ego red and on top, HDVs blue."""
    from matplotlib.collections import PolyCollection

    boxes, colours, ego_box = [], [], None
    for v in vehicles:
        if v.id == ego_id:
            ego_box = v.corners()
        else:
            boxes.append(v.corners())
            colours.append(HDV_COLOUR)
    if boxes:
        ax.add_collection(
            PolyCollection(boxes, facecolors=colours, edgecolors="white", linewidths=0.4, zorder=4)
        )
    if ego_box is not None:
        ax.add_collection(
            PolyCollection(
                [ego_box], facecolors=EGO_COLOUR, edgecolors="black", linewidths=0.8, zorder=10
            )
        )


def draw_speed_path(
    ax: Any, x: np.ndarray, y: np.ndarray, speed: np.ndarray, linewidth: float = 2.5
) -> Any:
    """A path whose segment i (from point i to i+1) is coloured by ``speed[i]`` [m/s] on the
    0..:data:`SPEED_MAX` scale; returns the collection (for a colour bar)."""
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    ax.plot(x, y, color="white", lw=linewidth + 2.0, solid_capstyle="round", zorder=5)  # casing
    pts = np.stack([x, y], axis=1).reshape(-1, 1, 2)  # (n, 1, 2)
    segments = np.concatenate([pts[:-1], pts[1:]], axis=1)  # (n-1, 2, 2)
    lc = LineCollection(
        segments,
        cmap="viridis",
        norm=Normalize(0.0, SPEED_MAX),
        linewidths=linewidth,
        capstyle="round",
        zorder=5,
    )
    lc.set_array(np.asarray(speed[: len(segments)], dtype=float))
    ax.add_collection(lc)
    return lc


def speed_colourbar(fig: Any, cax: Any, mappable: Any | None = None) -> None:
    """The ego-speed colour bar (the scale alone when nothing is drawn yet)."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    if mappable is None:
        mappable = ScalarMappable(norm=Normalize(0.0, SPEED_MAX), cmap="viridis")
    bar = fig.colorbar(mappable, cax=cax)
    bar.set_label("ego speed over the ground [m/s]", fontsize=8)
    bar.ax.tick_params(labelsize=7)


# --------------------------------------------------------------------------------------------
# The scene now: RoundaboutEnv.render()
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Scene:
    """What the environment shows at one instant."""

    time_s: float  # [s] episode time
    vehicles: tuple[VehiclePose, ...]
    ego_id: str
    planned_edges: tuple[str, ...] = ()  # the planner's route (eqs. 27-30), from the ego's edge
    planned_lane: int | None = None  # the planner's lane (eqs. 31-35) at the last decision
    override: OverrideMark | None = None  # the inspector's last override
    target_speed: float | None = None  # [m/s]
    title: str = ""
    view: tuple[float, float, float, float] | None = None  # [m] shown area; None: the network


def draw_scene(ax: Any, scene: Scene, lanes: Sequence[LaneShape]) -> None:
    """The network, the planned route (its planned lane bold), the vehicles, the last override."""
    from matplotlib.collections import PolyCollection

    draw_network(ax, lanes, scene.view)
    on_route = [lane for lane in lanes if lane.on_route(scene.planned_edges)]
    if on_route:
        chosen = [lane for lane in on_route if lane.lane_number == scene.planned_lane]
        others = [lane for lane in on_route if lane.lane_number != scene.planned_lane]
        for group, alpha in ((others, 0.2), (chosen, 0.8)):
            if group:
                ax.add_collection(
                    PolyCollection(
                        [lane_outline(lane.points, 0.8 * lane.width) for lane in group],
                        facecolors=ROUTE_COLOUR,
                        edgecolors="none",
                        alpha=alpha,
                        zorder=2,
                    )
                )
    draw_vehicles(ax, scene.vehicles, scene.ego_id)
    if scene.override is not None:
        o = scene.override
        ax.plot(o.x, o.y, marker="^", ms=9, color=OVERRIDE_COLOUR, mec="black", zorder=7)
        ax.annotate(
            f"override t={o.time_s:.0f} s\n{o.label}",
            (o.x, o.y),
            xytext=(8, 8),
            textcoords="offset points",
            fontsize=7,
            color="black",
            bbox={"boxstyle": "round", "fc": "white", "ec": OVERRIDE_COLOUR, "alpha": 0.85},
            zorder=8,
        )
    line = f"t = {scene.time_s:.1f} s"
    if scene.target_speed is not None:
        line += f"   target speed {scene.target_speed:.0f} m/s"
    if scene.planned_lane is not None:
        line += f"   planned lane {'inner' if scene.planned_lane == 1 else 'outer/right'}"
    ax.set_title(f"{scene.title}\n{line}" if scene.title else line, fontsize=9)


class SceneViewer:
    """Draws :class:`Scene`\\ s: to an RGB array, or (``human``) in a matplotlib window at most
    ``fps`` frames per second."""

    def __init__(self, net_file: Path, human: bool = False, fps: float = 1.0) -> None:
        self.lanes = network_lanes(str(net_file))
        self.human = human
        self.fps = float(fps)
        self._last_frame = -math.inf
        if human:
            import matplotlib
            import matplotlib.pyplot as plt

            backend = matplotlib.get_backend()
            if backend.lower() in _FILE_BACKENDS:  # matplotlib found no display
                import gymnasium as gym

                gym.logger.warn(
                    f'render_mode="human": matplotlib\'s backend is {backend} (no display), so '
                    'nothing is shown; render_mode="rgb_array" returns the pictures'
                )
            self.fig = plt.figure(
                figsize=(FIGURE_SIZE_IN, FIGURE_SIZE_IN), dpi=DPI, facecolor=BACKGROUND
            )
            self.ax, _ = _layout(self.fig, False)
        else:
            self.fig, self.ax, _ = new_figure()

    def show(self, scene: Scene) -> np.ndarray | None:
        self.ax.clear()
        draw_scene(self.ax, scene, self.lanes)
        if not self.human:
            return figure_to_array(self.fig)
        import matplotlib.pyplot as plt

        wait = self._last_frame + 1.0 / self.fps - time.monotonic()
        plt.pause(max(wait, 1e-3))  # draws and runs the window's event loop
        self._last_frame = time.monotonic()
        return None

    def close(self) -> None:
        if self.human:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
        self.fig = None


# --------------------------------------------------------------------------------------------
# A finished episode: SUMO's fcd output and the decision log
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Track:
    """One vehicle's samples from SUMO's fcd output."""

    t: np.ndarray  # [s] SUMO time, (n,)
    x: np.ndarray  # [m] front bumper, (n,)
    y: np.ndarray  # [m]
    heading: np.ndarray  # [rad], 0 = +x, counter-clockwise
    speed: np.ndarray  # [m/s] SUMO's speed (along its lane's driving length)
    lane: tuple[str, ...]  # the lane of each sample

    def at(self, t: float) -> int | None:
        """Index of the sample at time ``t`` [s] (within half a step), or None."""
        i = int(np.searchsorted(self.t, t - 1e-6))
        return i if i < len(self.t) and abs(self.t[i] - t) < 1e-3 else None

    def ground_speed(self, ground_factor: dict[str, float]) -> np.ndarray:
        """Speed over the ground [m/s] of each sample, (n,): SUMO's ``speed`` times its lane's
        ground factor (``sumo_adapter.lane_table``: SUMO's speed is along the lane's driving
        length, up to +-22 % off the ground on the ring). Not from the positions: a lane change
        moves a SUMO vehicle sideways by a lane width within one step."""
        factor = np.array([ground_factor.get(lane, 1.0) for lane in self.lane])
        return self.speed * factor


def read_fcd(path: Path) -> dict[str, Track]:
    """Every vehicle's track from an fcd file.

    Raises:
        UserError: the file is missing, malformed or incomplete.
    """
    rows: dict[str, list[tuple[float, float, float, float, float]]] = {}
    lanes: dict[str, list[str]] = {}
    try:
        for _, elem in ET.iterparse(path, events=("end",)):
            if elem.tag != "timestep":
                continue
            t = float(elem.get("time"))
            for v in elem.iter("vehicle"):
                lanes.setdefault(v.get("id"), []).append(v.get("lane", ""))
                rows.setdefault(v.get("id"), []).append(
                    (
                        t,
                        float(v.get("x")),
                        float(v.get("y")),
                        float(v.get("angle")),
                        float(v.get("speed")),
                    )
                )
            elem.clear()
    except FileNotFoundError:
        raise UserError(f"fcd file not found: {path}") from None
    except ET.ParseError as exc:
        raise UserError(
            f"{path} is incomplete or malformed ({exc}); SUMO finishes an episode's files when "
            "the next episode starts or the run ends"
        ) from None
    except (TypeError, ValueError) as exc:
        raise UserError(f"{path} is not SUMO fcd output: {exc}") from None
    tracks = {}
    for vid, r in rows.items():
        a = np.array(r, dtype=float)  # (n, 5)
        tracks[vid] = Track(
            a[:, 0], a[:, 1], a[:, 2], np.radians(90.0 - a[:, 3]), a[:, 4], tuple(lanes[vid])
        )
    return tracks


def read_collisions(path: Path) -> list[tuple[float, str, str]]:
    """(time [s], collider, victim) of every collision in SUMO's collision output ([] when the
    file is missing)."""
    if not Path(path).is_file():
        return []
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise UserError(f"{path} is incomplete or malformed: {exc}") from None
    return [
        (float(c.get("time")), c.get("collider", ""), c.get("victim", ""))
        for c in root.iter("collision")
    ]


@dataclass
class EpisodeRecord:
    """One finished episode as SUMO and the decision log recorded it."""

    episode: int
    tracks: dict[str, Track]
    ego_id: str
    decisions: list[Decision] | None  # the decision log's rows, None without a log
    collisions: list[tuple[float, str, str]] = field(default_factory=list)
    ground_factor: dict[str, float] = field(default_factory=dict)  # lane id -> ground / SUMO length

    @property
    def ego(self) -> Track:
        return self.tracks[self.ego_id]

    @property
    def outcome(self) -> str:
        if self.decisions:
            reason = self.decisions[-1].end_reason
            if reason:
                return reason
        if any(self.ego_id in (c, v) for _, c, v in self.collisions):
            return "collision"
        return "ended"

    def ego_collision(self) -> tuple[float, float, float] | None:
        """(time, x, y) of the ego's first collision, or None."""
        for t, c, v in self.collisions:
            if self.ego_id in (c, v):
                i = self.ego.at(t)
                i = len(self.ego.t) - 1 if i is None else i
                return t, float(self.ego.x[i]), float(self.ego.y[i])
        return None


def episode_numbers(output_dir: Path) -> list[int]:
    """The episodes whose fcd output lies in ``output_dir``."""
    out = []
    for p in Path(output_dir).glob("ep*_fcd.xml"):
        tag = p.name[2 : -len("_fcd.xml")]
        if tag.isdigit():
            out.append(int(tag))
    return sorted(out)


def load_episode(output_dir: Path, episode: int, net_file: Path | None = None) -> EpisodeRecord:
    """Read episode ``episode`` of a ``run --sumo-output`` folder run on ``net_file`` (default:
    the committed network).

    Raises:
        UserError: no such folder, no fcd output in it, no such episode, no ego in it.
    """
    from kdqn_sumo.decision_log import decision_log_path, read_decision_log
    from kdqn_sumo.env import DEFAULT_NET, episode_output_prefix
    from kdqn_sumo.sumo_adapter import EGO_ID, lane_table

    output_dir = Path(output_dir)
    if not output_dir.is_dir():
        raise UserError(f"no such directory: {output_dir}")
    available = episode_numbers(output_dir)
    if not available:
        raise UserError(
            f"no SUMO fcd output in {output_dir} (write it with kdqn-sumo run --sumo-output DIR)"
        )
    if episode not in available:
        raise UserError(
            f"no episode {episode} in {output_dir} (episodes there: {_ranges(available)})"
        )
    prefix = episode_output_prefix(output_dir, episode)
    tracks = read_fcd(Path(f"{prefix}_fcd.xml"))
    if EGO_ID not in tracks:
        raise UserError(f"{prefix}_fcd.xml has no ego vehicle ({EGO_ID!r})")
    log = decision_log_path(prefix)
    decisions = read_decision_log(log) if log.is_file() else None
    collisions = read_collisions(Path(f"{prefix}_collision.xml"))
    factors = {
        lane: info.ground_factor for lane, info in lane_table(net_file or DEFAULT_NET).items()
    }
    return EpisodeRecord(episode, tracks, EGO_ID, decisions, collisions, factors)


def _ranges(numbers: Sequence[int]) -> str:
    """'0-4, 7' for [0, 1, 2, 3, 4, 7] (sorted, not empty)."""
    runs: list[list[int]] = []
    for n in numbers:
        if runs and n == runs[-1][1] + 1:
            runs[-1][1] = n
        else:
            runs.append([n, n])
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs)


def _pose(vid: str, tr: Track, i: int) -> VehiclePose:
    return VehiclePose(
        vid,
        float(tr.x[i]),
        float(tr.y[i]),
        float(tr.heading[i]),
        float(tr.speed[i]),
        VEHICLE_LENGTH,
        VEHICLE_WIDTH,
    )


def episode_view(ego: Track) -> tuple[float, float, float, float]:
    """A square on the roundabout's centre that holds the ego's whole path [m]."""
    half = max(EPISODE_VIEW_MIN, float(np.max(np.abs(np.concatenate([ego.x, ego.y])))) + 12.0)
    return (-half, -half, half, half)


def draw_episode(
    fig: Any,
    ax: Any,
    cax: Any,
    rec: EpisodeRecord,
    lanes: Sequence[LaneShape],
    until: float | None = None,
) -> None:
    """The episode up to SUMO time ``until`` [s] (None: all of it): the network; the HDVs'
    paths (all of them, or their last :data:`HDV_TAIL_S` in a frame); the ego's path coloured by
    speed; overrides, fallbacks and a collision where they happened; every vehicle's box at the
    end (or at ``until``)."""
    ego = rec.ego
    t0, t_end = float(ego.t[0]), float(ego.t[-1])
    t1 = t_end if until is None else min(until, t_end)
    draw_network(ax, lanes, episode_view(ego))
    # HDVs: their paths over the ego's time in the episode.
    lo = t0 if until is None else t1 - HDV_TAIL_S
    for vid, tr in rec.tracks.items():
        if vid == rec.ego_id:
            continue
        m = (tr.t >= lo - 1e-6) & (tr.t <= t1 + 1e-6)
        if m.sum() >= 2:
            ax.plot(tr.x[m], tr.y[m], color=HDV_COLOUR, lw=0.6, alpha=0.3, zorder=3)
    # The ego's path so far, coloured by its speed over the ground.
    k = int(np.searchsorted(ego.t, t1 + 1e-6))  # samples up to t1
    mappable = None
    if k >= 2:
        # segment i runs from sample i to i + 1: the speed of the step that ends at i + 1
        speed = ego.ground_speed(rec.ground_factor)[1:k]
        mappable = draw_speed_path(ax, ego.x[:k], ego.y[:k], speed)
    ax.plot(ego.x[0], ego.y[0], marker="o", ms=6, color="white", mec="black", zorder=7)
    # The boxes at t1.
    poses = []
    for vid, tr in rec.tracks.items():
        i = tr.at(t1)
        if i is not None:
            poses.append(_pose(vid, tr, i))
    draw_vehicles(ax, poses, rec.ego_id)
    # Decisions: where the inspector overrode the policy, where the MPC fell back.
    handles = []  # Line2D markers: their legend keeps the style even when none is shown yet

    def marks(points: list[tuple[float, float]], label: str, **style: Any) -> None:
        xs, ys = zip(*points, strict=True) if points else ((), ())
        handles.append(ax.plot(xs, ys, linestyle="none", label=label, zorder=8, **style)[0])

    if rec.decisions:
        shown = [d for d in rec.decisions if d.sumo_time_s <= t1 + 1e-6]
        n_ov = sum(d.inspector_override for d in rec.decisions)
        n_fb = sum(d.mpc_fallbacks for d in rec.decisions)
        marks(
            [(d.x_m, d.y_m) for d in shown if d.inspector_override],
            f"inspector override ({_count(n_ov, 'decision')})",
            marker="^",
            ms=7,
            color=OVERRIDE_COLOUR,
            mec="black",
            mew=0.6,
        )
        marks(
            [(d.x_m, d.y_m) for d in shown if d.mpc_fallbacks > 0],
            f"MPC fallback ({_count(n_fb, 'solve')})",
            marker="X",
            ms=7,
            color=FALLBACK_COLOUR,
            mec="white",
            mew=0.5,
        )
    hit = rec.ego_collision()
    if hit is not None and hit[0] <= t1 + 1e-6:
        marks([hit[1:]], "collision", marker="*", ms=16, color=COLLISION_COLOUR, mec="white")
    if handles:
        ax.legend(handles=handles, loc="lower left", fontsize=7, framealpha=0.85)
    if rec.decisions is None:
        ax.text(
            0.99,
            0.01,
            "no decision log: overrides and fallbacks not shown",
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=7,
        )
    speed_colourbar(fig, cax, mappable)
    ax.set_title(
        f"episode {rec.episode}: {rec.outcome} after {t_end - t0:.1f} s   (t = {t1 - t0:.1f} s)",
        fontsize=9,
    )


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def episode_png(rec: EpisodeRecord, lanes: Sequence[LaneShape]) -> bytes:
    """The whole episode as PNG bytes."""
    import io

    fig, ax, cax = new_figure(with_colourbar=True)
    draw_episode(fig, ax, cax, rec, lanes)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, facecolor=BACKGROUND)
    return buf.getvalue()


def episode_gif(
    rec: EpisodeRecord, lanes: Sequence[LaneShape], step_s: float = GIF_STEP_S, fps: float = GIF_FPS
) -> bytes:
    """The episode as an animated GIF (bytes): one frame every ``step_s`` [s] of SUMO time, the
    last frame held for a second."""
    import io

    from PIL import Image

    ego = rec.ego
    times = list(np.arange(float(ego.t[0]), float(ego.t[-1]), step_s)) + [float(ego.t[-1])]
    frames = []
    for t in times:
        fig, ax, cax = new_figure(with_colourbar=True)
        draw_episode(fig, ax, cax, rec, lanes, until=t)
        frames.append(
            Image.fromarray(figure_to_array(fig)).convert("P", palette=Image.Palette.ADAPTIVE)
        )
    frame_ms = round(1000.0 / fps)
    durations = [frame_ms] * (len(frames) - 1) + [max(frame_ms, 1000)]
    buf = io.BytesIO()
    frames[0].save(
        buf, format="GIF", save_all=True, append_images=frames[1:], duration=durations, loop=0
    )
    return buf.getvalue()


# --------------------------------------------------------------------------------------------
# kdqn-sumo render
# --------------------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", type=Path, help="a folder written by kdqn-sumo run --sumo-output DIR")
    p.add_argument("--episode", type=int, default=0, help="episode number (default 0, the first)")
    p.add_argument("--out", type=Path, required=True, help="the picture to write (.png)")
    p.add_argument("--gif", type=Path, default=None, help="also an animated GIF here (.gif)")
    p.add_argument(
        "--gif-step",
        type=float,
        default=GIF_STEP_S,
        help=f"simulated seconds between GIF frames (default {GIF_STEP_S})",
    )
    p.add_argument(
        "--gif-fps",
        type=float,
        default=GIF_FPS,
        help=f"GIF frames per second (default {GIF_FPS:g})",
    )
    p.add_argument(
        "--net", type=Path, default=None, help="network file (default: the committed one)"
    )


def main(args: argparse.Namespace) -> int:
    from kdqn_sumo.env import DEFAULT_NET
    from kdqn_sumo.io import atomic_write_bytes, check_writable_file

    if args.episode < 0:
        raise UserError(f"--episode must be >= 0, got {args.episode}")
    if args.out.suffix.lower() != ".png":
        raise UserError(f"--out must be a .png file, got {args.out}")
    if args.gif is not None and args.gif.suffix.lower() != ".gif":
        raise UserError(f"--gif must be a .gif file, got {args.gif}")
    if not (args.gif_step > 0 and args.gif_fps > 0):
        raise UserError("--gif-step and --gif-fps must be positive")
    for path in (args.out, args.gif):
        if path is not None:
            check_writable_file(path)
    lanes = network_lanes(str(args.net or DEFAULT_NET))  # checks the network file first
    rec = load_episode(args.dir, args.episode, args.net)
    png = episode_png(rec, lanes)
    gif = episode_gif(rec, lanes, args.gif_step, args.gif_fps) if args.gif is not None else None
    # Everything is drawn before anything is written: a failure leaves no file behind.
    atomic_write_bytes(args.out, png)
    written = [args.out]
    if gif is not None:
        atomic_write_bytes(args.gif, gif)
        written.append(args.gif)
    if rec.decisions is None:
        print(
            "note: no decision log beside the fcd file: overrides and fallbacks not marked",
            file=sys.stderr,
        )
    print(f"episode {rec.episode} ({rec.outcome}): wrote {', '.join(map(str, written))}")
    return 0
