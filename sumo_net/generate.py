"""Generator of the two-lane, four-arm roundabout network (paper Sec. II and VI, Fig. 1).

Plain XML (nodes, edges with arc shapes, explicit connections, a ``<roundabout>`` element) is
written to a temporary folder and compiled by ``netconvert`` from the ``eclipse-sumo`` wheel into
``roundabout.net.xml``. Exposed as ``kdqn-sumo net``.

Layout: one junction ``r<i>`` per arm on the carriageway's centre line (r = 24 m by default) and
one two-lane ring edge ``ring_m<i>`` from junction i to junction i+1, an arc whose lanes lie at
r = 26 m (lane 0, outer) and 22 m (lane 1, inner). Each arm is a two-way road: the entrance
``in<i>`` on the right of the arm axis, the outlet ``out<i>`` on its left (right-hand traffic,
counter-clockwise circulation). Entrance lane 0 feeds the outer ring lane and lane 1 the inner;
both ring lanes reach every outlet (outer -> outlet lane 0, inner -> lane 1), as Fig. 2(b) needs.
The ``<roundabout>`` element gives circulating traffic priority over entering traffic.

netconvert turns each arm's meeting point into a junction about 24 m long (of a 37.7 m quarter
circle), so each ring edge keeps about 13.9 m of plain arc; the ring-through lanes inside the
junctions are netconvert's smooth curves, within 0.35 m of the lane circles.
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


def plain_xml(geo: RoundaboutGeometry) -> NetFiles:
    """The plain-XML inputs of netconvert for ``geo``."""
    rc = geo.centre_radius
    n = geo.n_arms
    node_lines: list[str] = []
    edge_lines: list[str] = []
    con_lines: list[str] = []

    def node(nid: str, x: float, y: float, ntype: str = "priority") -> None:
        node_lines.append(f'    <node id="{nid}" x="{_fmt(x)}" y="{_fmt(y)}" type="{ntype}"/>')

    def edge(
        eid: str,
        frm: str,
        to: str,
        shape: list[tuple[float, float]] | None = None,
        spread: str = "right",
    ) -> None:
        shape_attr = ""
        if shape:
            shape_attr = " shape=" + quoteattr(" ".join(f"{_fmt(x)},{_fmt(y)}" for x, y in shape))
        edge_lines.append(
            f'    <edge id="{eid}" from="{frm}" to="{to}" priority="{2 if eid.startswith("ring") else 1}" '
            f'numLanes="2" width="{_fmt(geo.lane_width)}" speed="{_fmt(geo.speed_limit)}" '
            f'spreadType="{spread}"{shape_attr}/>'
        )

    def arc(a0: float, a1: float) -> list[tuple[float, float]]:
        span = ccw_delta(a0, a1)
        k = max(2, int(math.ceil(math.degrees(span) / ARC_STEP_DEG)))
        return [_xy(rc, a0 + span * j / k) for j in range(k + 1)]

    for i in range(n):
        phi = geo.arm_angle(i)
        node(f"r{i}", *_xy(rc, phi))
        node(f"end{i}", *_xy(rc + geo.arm_length, phi), "dead_end")

    for i in range(n):
        j = (i + 1) % n
        edge(
            f"ring_m{i}", f"r{i}", f"r{j}", arc(geo.arm_angle(i), geo.arm_angle(j)), spread="center"
        )
        # A two-way arm: with SUMO's default spread the entrance lies on the right of the axis
        # and the outlet on the left, as in the paper's Fig. 1.
        edge(f"in{i}", f"end{i}", f"r{i}")
        edge(f"out{i}", f"r{i}", f"end{i}")

    for i in range(n):
        prev = f"ring_m{(i - 1) % n}"
        for lane in (0, 1):
            con_lines.append(
                f'    <connection from="{prev}" to="ring_m{i}" fromLane="{lane}" toLane="{lane}"/>'
            )
            con_lines.append(
                f'    <connection from="{prev}" to="out{i}" fromLane="{lane}" toLane="{lane}"/>'
            )
            con_lines.append(
                f'    <connection from="in{i}" to="ring_m{i}" fromLane="{lane}" toLane="{lane}"/>'
            )

    ring_nodes = " ".join(f"r{i}" for i in range(n))
    ring_edges = " ".join(f"ring_m{i}" for i in range(n))
    edge_lines.append(f'    <roundabout nodes="{ring_nodes}" edges="{ring_edges}"/>')

    def wrap(tag: str, lines: list[str]) -> str:
        return (
            f'<?xml version="1.0" encoding="UTF-8"?>\n<{tag}>\n'
            + "\n".join(lines)
            + f"\n</{tag}>\n"
        )

    return NetFiles(
        wrap("nodes", node_lines), wrap("edges", edge_lines), wrap("connections", con_lines)
    )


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
            "--node-files",
            str(t / "rb.nod.xml"),
            "--edge-files",
            str(t / "rb.edg.xml"),
            "--connection-files",
            str(t / "rb.con.xml"),
            "--output-file",
            str(tmp_net),
            "--offset.disable-normalization",
            "true",
            "--no-turnarounds",
            "true",
            # Keep the paper's 20 m/s speed scale reachable on the ring: no curvature speed cap
            # (netconvert's default of 5.5 m/s^2 lateral accel. allows ~11.5 m/s at r = 24 m).
            "--junctions.limit-turn-speed",
            "-1",
            "--no-internal-links",
            "false",
            "--output.street-names",
            "false",
            "--geometry.avoid-overlap",
            "false",
            "--junctions.corner-detail",
            "0",
            "--junctions.internal-link-detail",
            "5",
            "--no-warnings",
            "true",
            "--write-license",
            "false",
            "--output.original-names",
            "false",
            "--precision",
            "3",
            "--xml-validation",
            "never",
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

_ARG_FIELDS = (
    "inner_radius",
    "outer_radius",
    "lane_width",
    "arm_length",
    "speed_limit",
    "port_half_angle_deg",
)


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
    p.add_argument(
        "--out", type=Path, default=DEFAULT_NET, help=f"output .net.xml (default {DEFAULT_NET})"
    )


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
