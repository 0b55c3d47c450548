"""SUMO's ring density against the vehicles on the ring counted in its fcd output (issue 11).

    kdqn-sumo run --mode hard --policy idm --episodes 3 --seed 4 --traffic-measures \\
        --sumo-output sumo --csv run.csv --no-progress
    python scripts/density_check.py sumo 3

For each episode: the density of SUMO's edge data on the ring edges (read as ``--traffic-measures``
reads it) and the mean number of vehicles on those edges over the same intervals, from the fcd
output, per ring kilometre; ``tests/test_traffic.py`` asserts the two within 5 %.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import sumolib

from kdqn_sumo.env import DEFAULT_NET
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.traffic import entry_edges, read_measures, ring_edges


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sumo_dir", type=Path, help="the run's --sumo-output folder")
    p.add_argument("episodes", type=int)
    args = p.parse_args()
    geo = RoundaboutGeometry()
    net = sumolib.net.readNet(str(DEFAULT_NET))
    lengths = {e: net.getEdge(e).getLength() for e in ring_edges(geo)}
    km = sum(lengths.values()) / 1000.0
    for ep in range(args.episodes):
        edge_data = args.sumo_dir / f"ep{ep:05d}_edgedata.xml"
        m = read_measures(edge_data, lengths, entry_edges(geo), begin_s=0.0)
        text = edge_data.read_text()
        t0 = float(re.findall(r'<interval begin="([0-9.]+)"', text)[0])
        t1 = float(re.findall(r'<interval begin="[0-9.]+" end="([0-9.]+)"', text)[-1])
        counts = []
        for step in sumolib.xml.parse(str(args.sumo_dir / f"ep{ep:05d}_fcd.xml"), "timestep"):
            if t0 - 1e-9 <= float(step.time) < t1 - 1e-9:
                on_ring = [v for v in step.vehicle or () if v.lane.rsplit("_", 1)[0] in lengths]
                counts.append(len(on_ring))
        fcd = sum(counts) / len(counts) / km
        print(f"episode {ep}: SUMO {m.ring_density_veh_per_km:.2f} veh/km, fcd {fcd:.2f} veh/km, "
              f"ratio {m.ring_density_veh_per_km / fcd:.4f}")  # fmt: skip


if __name__ == "__main__":
    main()
