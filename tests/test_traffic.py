"""SUMO's traffic measures (--traffic-measures): read from its edge data, checked against fcd."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest
import sumolib

from kdqn_sumo.env import DEFAULT_NET
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.metrics import TRAFFIC_COLUMNS
from kdqn_sumo.world.traffic import entry_edges, read_measures, ring_edges

GEO = RoundaboutGeometry()


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    """Three hard-mode episodes with SUMO's edge data and fcd kept: (sumo dir, CSV frame).

    SUMO drives the ego (``idm``): with the layered ``idle`` ego, episode 1 of this seed is a
    gridlock since the inspector yields at the line (2e40496): the ego stops inside the merge
    junction, the ring's HDVs stop behind it for 45 s, and with vehicles standing across edge
    ends SUMO's edge density (65.3 veh/km) and the count of fronts on the ring edges in the fcd
    output (78.7) no longer agree. Issue 14 owns that gridlock."""
    from kdqn_sumo.cli import main

    root = tmp_path_factory.mktemp("traffic")
    code = main([
        "run", "--mode", "hard", "--policy", "idm", "--episodes", "3", "--seed", "4",
        "--traffic-measures", "--sumo-output", str(root / "sumo"), "--csv", str(root / "run.csv"),
        "--no-progress",
    ])  # fmt: skip
    assert code == 0
    return root / "sumo", pd.read_csv(root / "run.csv")


def test_every_episode_gets_the_four_measures(measured):
    _, df = measured
    assert set(TRAFFIC_COLUMNS) <= set(df.columns)
    assert df[list(TRAFFIC_COLUMNS)].notna().all().all()
    assert (df.ring_density_veh_per_km > 0).all() and (df.ring_flow_veh_per_h > 0).all()
    assert df.ring_speed_mps.between(0.0, 30.0).all() and (df.entry_wait_s >= 0).all()
    # flow is density times speed (SUMO's definition), interval by interval: close on average
    assert (
        df.ring_flow_veh_per_h / (df.ring_density_veh_per_km * df.ring_speed_mps * 3.6)
    ).mean() == pytest.approx(1.0, abs=0.15)


def test_sumos_density_is_the_number_of_vehicles_on_the_ring_counted_from_fcd(measured):
    sumo_dir, _ = measured
    net = sumolib.net.readNet(str(DEFAULT_NET))
    lengths = {e: net.getEdge(e).getLength() for e in ring_edges(GEO)}
    km = sum(lengths.values()) / 1000.0
    for ep in range(3):
        edge_data = sumo_dir / f"ep{ep:05d}_edgedata.xml"
        m = read_measures(edge_data, lengths, entry_edges(GEO), begin_s=0.0)
        text = edge_data.read_text()
        begins = [float(b) for b in re.findall(r'<interval begin="([0-9.]+)"', text)]
        ends = [float(b) for b in re.findall(r'<interval begin="[0-9.]+" end="([0-9.]+)"', text)]
        t0, t1 = begins[0], ends[-1]
        counts = []
        for step in sumolib.xml.parse(str(sumo_dir / f"ep{ep:05d}_fcd.xml"), "timestep"):
            t = float(step.time)
            if t0 - 1e-9 <= t < t1 - 1e-9:
                on_ring = [v for v in step.vehicle or () if v.lane.rsplit("_", 1)[0] in lengths]
                counts.append(len(on_ring))
        fcd_density = sum(counts) / len(counts) / km  # [veh/km]
        assert m.ring_density_veh_per_km == pytest.approx(fcd_density, rel=0.05)


def test_without_the_option_the_columns_are_empty(cli, tmp_path: Path):
    csv = tmp_path / "plain.csv"
    code, _, _ = cli("run", "--policy", "idle", "--episodes", "1", "--csv", csv, "--no-progress")
    assert code == 0
    df = pd.read_csv(csv)
    assert df[list(TRAFFIC_COLUMNS)].isna().all().all()


def test_an_unwritten_file_reads_as_no_measures(tmp_path: Path):
    assert read_measures(tmp_path / "none.xml", {"ring_m0": 10.0}, ["in0"]) is None
    (tmp_path / "open.xml").write_text('<meandata>\n<interval begin="0.00" end="1.00" id="x">\n')
    assert read_measures(tmp_path / "open.xml", {"ring_m0": 10.0}, ["in0"]) is None
