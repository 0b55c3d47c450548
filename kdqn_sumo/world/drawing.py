"""Pictures of the roundabout: the network's lanes and the vehicles as oriented boxes.

The drawing that both views share, on matplotlib: :class:`SceneViewer` draws the scene *now*
for ``RoundaboutEnv.render`` (an RGB array, or a matplotlib window in ``"human"`` mode): every
vehicle, the ego in red, its planned route and lane, the inspector's last override;
``kdqn-sumo render`` (:mod:`kdqn_sumo.cli.render`) draws a *finished* episode with the same pieces.

Nothing here talks to SUMO: the network comes from its file (read as XML), the vehicles from
the records the environment gathers. matplotlib draws on its Agg canvas (no display needed)
except for the ``"human"`` window.
"""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from kdqn_sumo.errors import UserError
from kdqn_sumo.world.records import VehiclePose

FIGURE_SIZE_IN = 6.0  # [in] square figure
DPI = 100  # [px/in]: 600 x 600 px images
SPEED_MAX = 25.0  # [m/s] top of the speed colour scale (the edges' speed limit)
VIEW_MARGIN = 5.0  # [m] around the network's bounding box
_FILE_BACKENDS = ("agg", "pdf", "ps", "svg", "pgf", "cairo", "template")  # matplotlib, no window

ROAD_COLOUR = "#a3a3a3"
ROAD_EDGE_COLOUR = "#e6e6e6"
BACKGROUND = "#f4f1ea"
EGO_COLOUR = "#e41a1c"
HDV_COLOUR = "#377eb8"
ROUTE_COLOUR = "#ffd92f"
OVERRIDE_COLOUR = "#ff7f00"


class Mark(Protocol):
    """What :func:`draw_scene` reads of the inspector's last override: the environment's
    ``OverrideMark`` (this module draws it, the environment makes it)."""

    @property
    def time_s(self) -> float: ...  # [s] episode time of the decision

    @property
    def x(self) -> float: ...  # [m] the ego's position then

    @property
    def y(self) -> float: ...  # [m]

    @property
    def label(self) -> str: ...  # "CHOSEN -> APPLIED"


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
    planned_edges: tuple[str, ...] = ()  # the planner's route (eqs. 32-35), from the ego's edge
    planned_lane: int | None = None  # the planner's lane (eqs. 36-40) at the last decision
    override: Mark | None = None  # the inspector's last override (env.OverrideMark)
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
