"""Generator of the two-lane, four-arm roundabout network (paper Sec. II and VI, Fig. 1).

Plain XML (nodes, edges with arc shapes, explicit connections, a ``<roundabout>`` element) is
written to a temporary folder and compiled by ``netconvert`` from the ``eclipse-sumo`` wheel into
``roundabout.net.xml``. Exposed as ``kdqn-sumo net``.

Layout (see :mod:`kdqn_sumo.geometry` for the angles): the ring is cut at each arm into a
diverge node (outlet) and a merge node (entrance), eight ring edges in all, each a two-lane arc on
the carriageway's centre line (r = 24 m by default, lanes at 22 m and 26 m). Ring lane 0 is the
outer lane, lane 1 the inner lane. Every arm has a two-lane entrance ``in<i>`` whose lane 0
feeds the outer and lane 1 the inner ring lane, and a two-lane outlet ``out<i>`` fed by both ring
lanes (outer -> lane 0, inner -> lane 1), so both ring lanes can exit (Fig. 2(b)).

Edge ids: ``in<i>``, ``out<i>``, ``ring_d<i>`` (diverge node of arm i -> merge node of arm i)
and ``ring_m<i>`` (merge node of arm i -> diverge node of arm i+1).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import tempfile
from dataclasses import dataclass, fields
from pathlib import Path
from xml.sax.saxutils import quoteattr

from kdqn_sumo.errors import UserError
from kdqn_sumo.geometry import RoundaboutGeometry, ccw_delta

PACKAGE_DIR = Path(__file__).resolve().parent
DEFAULT_NET = PACKAGE_DIR / "roundabout.net.xml"
ARC_STEP_DEG = 3.0  # [deg] spacing of the shape points on ring arcs


@dataclass(frozen=True, slots=True)
class NetFiles:
    nodes: str
    edges: str
    connections: str


def _fmt(v: float) -> str:
    s = f"{v:.3f}"
    return "0.000" if s == "-0.000" else s


def _xy(r: float, a: float) -> tuple[float, float]:
    return (r * math.cos(a), r * math.sin(a))


def ring_edge_ids(i: int) -> tuple[str, str]:
    """(diverge -> merge edge, merge -> next diverge edge) of arm i."""
    return (f"ring_d{i}", f"ring_m{i}")


def plain_xml(geo: RoundaboutGeometry) -> NetFiles:
    """The plain-XML inputs of netconvert for ``geo``."""
    rc = geo.centre_radius
    n = geo.n_arms
    node_lines: list[str] = []
    edge_lines: list[str] = []
    con_lines: list[str] = []

    def node(nid: str, x: float, y: float, ntype: str = "priority") -> None:
        node_lines.append(f'    <node id="{nid}" x="{_fmt(x)}" y="{_fmt(y)}" type="{ntype}"/>')

    def edge(eid: str, frm: str, to: str, shape: list[tuple[float, float]] | None = None) -> None:
        shape_attr = ""
        if shape:
            shape_attr = " shape=" + quoteattr(" ".join(f"{_fmt(x)},{_fmt(y)}" for x, y in shape))
        edge_lines.append(
            f'    <edge id="{eid}" from="{frm}" to="{to}" priority="{2 if eid.startswith("ring") else 1}" '
            f'numLanes="2" width="{_fmt(geo.lane_width)}" speed="{_fmt(geo.speed_limit)}" '
            f'spreadType="center"{shape_attr}/>'
        )

    def arc(a0: float, a1: float) -> list[tuple[float, float]]:
        span = ccw_delta(a0, a1)
        k = max(2, int(math.ceil(math.degrees(span) / ARC_STEP_DEG)))
        return [_xy(rc, a0 + span * j / k) for j in range(k + 1)]

    for i in range(n):
        phi = geo.arm_angle(i)
        axis = (math.cos(phi), math.sin(phi))
        dm, dd = geo.merge_angle(i), geo.diverge_angle(i)
        node(f"m{i}", *_xy(rc, dm))
        node(f"d{i}", *_xy(rc, dd))
        # Arm ends: straight roads parallel to the arm axis, in line with the ring nodes.
        for kind, a in (("in", dm), ("out", dd)):
            px, py = _xy(rc, a)
            node(f"{kind}_end{i}", px + axis[0] * geo.arm_length, py + axis[1] * geo.arm_length, "dead_end")

    for i in range(n):
        j = (i + 1) % n
        e_dm, e_md = ring_edge_ids(i)
        edge(e_dm, f"d{i}", f"m{i}", arc(geo.diverge_angle(i), geo.merge_angle(i)))
        edge(e_md, f"m{i}", f"d{j}", arc(geo.merge_angle(i), geo.diverge_angle(j)))
        edge(f"in{i}", f"in_end{i}", f"m{i}")
        edge(f"out{i}", f"d{i}", f"out_end{i}")

    for i in range(n):
        prev_md = ring_edge_ids((i - 1) % n)[1]
        e_dm, e_md = ring_edge_ids(i)
        for lane in (0, 1):
            # Diverge node d<i>: through on the ring and out to the outlet, from both lanes.
            con_lines.append(f'    <connection from="{prev_md}" to="{e_dm}" fromLane="{lane}" toLane="{lane}"/>')
            con_lines.append(f'    <connection from="{prev_md}" to="out{i}" fromLane="{lane}" toLane="{lane}"/>')
            # Merge node m<i>: ring through and the entrance, lane to lane.
            con_lines.append(f'    <connection from="{e_dm}" to="{e_md}" fromLane="{lane}" toLane="{lane}"/>')
            con_lines.append(f'    <connection from="in{i}" to="{e_md}" fromLane="{lane}" toLane="{lane}"/>')

    ring_nodes = " ".join(f"d{i} m{i}" for i in range(n))
    ring_edges = " ".join(" ".join(ring_edge_ids(i)) for i in range(n))
    edge_lines.append(f'    <roundabout nodes="{ring_nodes}" edges="{ring_edges}"/>')

    def wrap(tag: str, lines: list[str]) -> str:
        return f'<?xml version="1.0" encoding="UTF-8"?>\n<{tag}>\n' + "\n".join(lines) + f"\n</{tag}>\n"

    return NetFiles(wrap("nodes", node_lines), wrap("edges", edge_lines), wrap("connections", con_lines))


def netconvert_binary() -> str:
    import sumolib

    return sumolib.checkBinary("netconvert")


def generate(geo: RoundaboutGeometry, out: Path) -> Path:
    """Write ``out`` (a ``.net.xml``) for ``geo`` with netconvert, atomically."""
    out = Path(out)
    files = plain_xml(geo)
    with tempfile.TemporaryDirectory(prefix="kdqn_net_") as tmp:
        t = Path(tmp)
        (t / "rb.nod.xml").write_text(files.nodes)
        (t / "rb.edg.xml").write_text(files.edges)
        (t / "rb.con.xml").write_text(files.connections)
        tmp_net = t / "rb.net.xml"
        cmd = [
            netconvert_binary(),
            "--node-files", str(t / "rb.nod.xml"),
            "--edge-files", str(t / "rb.edg.xml"),
            "--connection-files", str(t / "rb.con.xml"),
            "--output-file", str(tmp_net),
            "--offset.disable-normalization", "true",
            "--no-turnarounds", "true",
            # Keep the paper's 20 m/s speed scale reachable on the ring: no curvature speed cap
            # (netconvert's default of 5.5 m/s^2 lateral accel. allows ~11.5 m/s at r = 24 m).
            "--junctions.limit-turn-speed", "-1",
            "--no-internal-links", "false",
            "--output.street-names", "false",
            "--geometry.avoid-overlap", "false",
            "--junctions.corner-detail", "0",
            "--junctions.internal-link-detail", "5",
            "--no-warnings", "true",
            "--write-license", "false",
            "--output.original-names", "false",
            "--precision", "3",
            "--xml-validation", "never",
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            msg = (proc.stderr or proc.stdout).strip().splitlines()
            raise UserError(f"netconvert failed: {msg[-1] if msg else proc.returncode}")
        text = _strip_header_comment(tmp_net.read_text())
        from kdqn_sumo.io import atomic_write_text, check_writable_file

        check_writable_file(out)
        atomic_write_text(out, text)
    return out


def _strip_header_comment(text: str) -> str:
    """Drop netconvert's leading comment (it holds a date and temporary paths), so regenerating
    gives byte-identical output."""
    start = text.find("<!--")
    end = text.find("-->", start)
    if start != -1 and end != -1 and start < text.find("<net"):
        text = text[:start] + text[end + 3 :].lstrip("\n")
    return text


# --- command line ------------------------------------------------------------------------------

_ARG_FIELDS = ("inner_radius", "outer_radius", "lane_width", "arm_length", "speed_limit", "port_half_angle_deg")


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = RoundaboutGeometry()
    units = {"port_half_angle_deg": "deg", "speed_limit": "m/s"}
    for f in fields(RoundaboutGeometry):
        if f.name in _ARG_FIELDS:
            p.add_argument(
                "--" + f.name.replace("_", "-"),
                type=float,
                default=getattr(d, f.name),
                help=f"[{units.get(f.name, 'm')}] (default {getattr(d, f.name)})",
            )
    p.add_argument("--out", type=Path, default=DEFAULT_NET, help=f"output .net.xml (default {DEFAULT_NET})")


def geometry_from_args(args: argparse.Namespace) -> RoundaboutGeometry:
    try:
        return RoundaboutGeometry(**{k: getattr(args, k) for k in _ARG_FIELDS})
    except ValueError as exc:
        raise UserError(str(exc)) from None


def main(args: argparse.Namespace) -> int:
    geo = geometry_from_args(args)
    out = generate(geo, args.out)
    print(f"wrote {out}")
    return 0
