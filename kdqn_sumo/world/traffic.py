"""SUMO's own traffic measures of an episode: edge-based mean data on the ring and the entrances.

The measures come from SUMO's ``edgeData`` output (as in SUMO's FundamentalDiagram tutorial),
written for every interval of ``period`` seconds and parsed with sumolib; nothing is recomputed
from vehicle positions. Per episode (the intervals that began after its warm-up):

* ``ring_density_veh_per_km``: SUMO's ``density`` of each plain ring edge, averaged over the
  intervals and weighted by the edges' lengths: the mean number of vehicles per km of ring. The
  junctions (about 40 % of the ring) are internal edges, which SUMO's edge data leaves out, so
  this is the density of the plain 60 %.
* ``ring_flow_veh_per_h``: SUMO's ``flow`` (density times speed) of the same edges, weighted the
  same way.
* ``ring_speed_mps``: SUMO's ``speed``, weighted by the time vehicles spent on each edge
  (``sampledSeconds``): the space-mean speed on the ring.
* ``entry_wait_s``: SUMO's ``waitingTime`` summed over the entrances, per vehicle that came onto
  an entrance (``departed`` + ``entered``): the mean wait at the yield lines.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

from kdqn_sumo.world.geometry import RoundaboutGeometry

MEASURE_ID = "kdqn_ring"
COLUMNS = ("ring_density_veh_per_km", "ring_flow_veh_per_h", "ring_speed_mps", "entry_wait_s")


def ring_edges(geo: RoundaboutGeometry) -> tuple[str, ...]:
    """The plain ring edges: ``ring_m<i>`` (merge of arm i to the next diverge) and ``ring_a<i>``
    (across arm i, between its diverge and merge junctions)."""
    return tuple(f"ring_{kind}{i}" for i in range(geo.n_arms) for kind in ("m", "a"))


def entry_edges(geo: RoundaboutGeometry) -> tuple[str, ...]:
    return tuple(f"in{i}" for i in range(geo.n_arms))


def edge_data_additional(output: Path, edges: Iterable[str], period_s: float) -> str:
    """An additional file that makes SUMO write edge data of ``edges`` every ``period_s``."""
    return (
        "<additional>\n"
        f'    <edgeData id="{MEASURE_ID}" file="{output}" period="{period_s:g}" '
        f'edges="{" ".join(edges)}"/>\n'
        "</additional>\n"
    )


@dataclass(frozen=True, slots=True)
class TrafficMeasures:
    ring_density_veh_per_km: float  # [veh/km]
    ring_flow_veh_per_h: float  # [veh/h]
    ring_speed_mps: float  # [m/s]
    entry_wait_s: float  # [s] per vehicle onto an entrance

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def read_measures(
    path: Path,
    ring_lengths: Mapping[str, float],
    entries: Iterable[str],
    begin_s: float = 0.0,
) -> TrafficMeasures | None:
    """The episode's measures from SUMO's edge-data file ``path``: the intervals that began at or
    after ``begin_s`` [s]; None when there is none (SUMO wrote nothing yet)."""
    import sumolib

    entries = set(entries)
    total_length = sum(ring_lengths.values())
    n = 0
    dens = flow = 0.0
    sampled = moving = 0.0
    wait = arrivals = 0.0
    if not Path(path).is_file():
        return None
    # While SUMO runs, the file holds the intervals written so far and no closing tag: keep the
    # whole intervals and close the document.
    text = Path(path).read_text(encoding="utf-8")
    end = text.rfind("</interval>")
    if end < 0:
        return None
    text = text[: end + len("</interval>")] + "\n</meandata>\n"
    for interval in sumolib.xml.parse(io.StringIO(text), "interval"):
        if float(interval.begin) < begin_s - 1e-9:
            continue
        n += 1
        for edge in interval.edge or ():
            if edge.id in ring_lengths:
                length = ring_lengths[edge.id]
                dens += float(edge.density or 0.0) * length
                flow += float(edge.flow or 0.0) * length
                s = float(edge.sampledSeconds or 0.0)
                sampled += s
                moving += float(edge.speed or 0.0) * s
            elif edge.id in entries:
                wait += float(edge.waitingTime or 0.0)
                arrivals += float(edge.departed or 0.0) + float(edge.entered or 0.0)
    if n == 0:
        return None
    return TrafficMeasures(
        ring_density_veh_per_km=dens / (n * total_length),
        ring_flow_veh_per_h=flow / (n * total_length),
        ring_speed_mps=moving / sampled if sampled > 0 else math.nan,
        entry_wait_s=wait / arrivals if arrivals > 0 else 0.0,
    )
