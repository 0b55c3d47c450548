"""Demand of the two modes (paper Fig. 5) and the placement of circulating HDVs."""

from __future__ import annotations

import numpy as np
import pytest

from kdqn_sumo.world.geometry import RoundaboutGeometry, ccw_delta
from kdqn_sumo.world.scenario import (
    MODES,
    ring_path,
    sample_circulating,
    scenario_for,
    speed_factor_spec,
)
from scenarios.generate import render, route_file

GEO = RoundaboutGeometry()
CIRCUIT = {0: [2 * np.pi * 26 / 4] * 4, 1: [2 * np.pi * 22 / 4] * 4}


@pytest.mark.parametrize("mode", sorted(MODES))
def test_committed_route_files_are_regenerated_exactly(mode):
    assert route_file(mode).read_text() == render(mode)


def test_modes_have_the_papers_vehicle_counts():
    assert scenario_for("normal").n_circulating == 6  # + ego = 7 (Fig. 5a)
    assert scenario_for("hard").n_circulating == 10  # + ego = 11 (Fig. 5b)
    assert scenario_for("hard").merge_rate > scenario_for("normal").merge_rate > 0
    with pytest.raises(ValueError, match="unknown mode"):
        scenario_for("extreme")


def test_ring_path_goes_counter_clockwise_to_the_outlet():
    # ring_m<i> runs from arm i's merge to arm i+1's diverge; ring_a<i> crosses arm i.
    assert ring_path(GEO, 0, 1, False) == ["in0", "ring_m0", "out1"]
    assert ring_path(GEO, 3, 2, False) == [
        "in3", "ring_m3", "ring_a0", "ring_m0", "ring_a1", "ring_m1", "out2",
    ]  # fmt: skip
    assert ring_path(GEO, 1, 3, True) == ["ring_m1", "ring_a2", "ring_m2", "out3"]


def test_speed_factor_gives_20_mps_plus_minus_15_percent():
    spec = speed_factor_spec(scenario_for("normal"), GEO)
    mean, dev, lo, hi = (float(x) for x in spec[6:-1].split(","))
    assert mean * GEO.speed_limit == pytest.approx(20.0)
    assert lo * GEO.speed_limit == pytest.approx(17.0) and hi * GEO.speed_limit == pytest.approx(
        23.0
    )
    assert dev > 0


@pytest.mark.parametrize("mode", ["normal", "hard"])
def test_circulating_hdvs_are_spread_and_reproducible(mode):
    cfg = scenario_for(mode)
    a = sample_circulating(np.random.default_rng(1), cfg, GEO, CIRCUIT, cfg.min_spacing)
    b = sample_circulating(np.random.default_rng(1), cfg, GEO, CIRCUIT, cfg.min_spacing)
    c = sample_circulating(np.random.default_rng(2), cfg, GEO, CIRCUIT, cfg.min_spacing)
    assert a == b and a != c
    assert len(a) == cfg.n_circulating
    for lane in (0, 1):
        r = GEO.lane_radius(lane)
        pos = sorted(sp.arm * CIRCUIT[lane][0] + sp.offset for sp in a if sp.lane == lane)
        circ = sum(CIRCUIT[lane])
        gaps = np.diff(pos + [pos[0] + circ]) if pos else []
        assert all(g >= cfg.min_spacing - 1e-9 for g in gaps), (lane, gaps, r)
    for sp in a:
        assert 17.0 <= sp.speed <= 23.0
        assert sp.edges[0] == f"in{sp.arm}" and sp.edges[1] == f"ring_m{sp.arm}"
        assert sp.edges[-1].startswith("out")
        assert sum(e.startswith("ring_m") for e in sp.edges) >= GEO.n_arms * cfg.extra_laps
        # A connected ring path: ring_m<i> and ring_a<i+1> alternate.
        ring = sp.edges[1:-1]
        for a, b in zip(ring, ring[1:], strict=False):
            i = int(a[6:])
            assert b == (f"ring_a{(i + 1) % GEO.n_arms}" if a[5] == "m" else f"ring_m{i}"), (a, b)
        assert sp.edges[-1] == f"out{(int(ring[-1][6:]) + 1) % GEO.n_arms}"


def test_too_many_hdvs_for_the_ring_is_an_error():
    cfg = scenario_for("hard")
    with pytest.raises(ValueError, match="do not fit"):
        sample_circulating(np.random.default_rng(0), cfg, GEO, CIRCUIT, 60.0)


def test_positions_cover_the_whole_ring():
    cfg = scenario_for("hard")
    angles = []
    for seed in range(200):
        for sp in sample_circulating(
            np.random.default_rng(seed), cfg, GEO, CIRCUIT, cfg.min_spacing
        ):
            angles.append(
                ccw_delta(0.0, 2 * np.pi * (sp.arm + sp.offset / CIRCUIT[sp.lane][0]) / 4)
            )
    hist, _ = np.histogram(angles, bins=8, range=(0, 2 * np.pi))
    assert hist.min() > 0.8 * hist.mean()  # uniform around the ring, not clumped at the edges
