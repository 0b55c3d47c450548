"""Demand as a parameter (--hdvs, --merge-rate): the env, the ring's capacity, the commands."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from kdqn_sumo.env import RoundaboutEnv
from kdqn_sumo.errors import UserError
from kdqn_sumo.world.geometry import RoundaboutGeometry
from kdqn_sumo.world.scenario import demand, ring_capacity, sample_circulating, scenario_for

GEO = RoundaboutGeometry()


def test_a_mode_is_a_named_preset_of_both_demand_figures():
    assert demand("normal") == scenario_for("normal")
    d = demand("hard", hdvs=3, merge_rate_veh_h=720.0)
    assert d.n_circulating == 3 and d.merge_rate == pytest.approx(0.2)
    assert d.hdv_speed_mean == scenario_for("hard").hdv_speed_mean  # the rest is the mode's


def test_the_ring_capacity_is_what_the_lanes_hold_at_the_spacing():
    expected = sum(math.floor(0.98 * 2 * math.pi * r / 12.0) for r in (26.0, 22.0))
    assert ring_capacity(GEO, 12.0) == expected == 24


@pytest.mark.parametrize("seed", range(20))
def test_a_full_ring_is_always_placed(seed):
    """At capacity the random lane draw overfills one lane; its surplus moves to the other."""
    circuits = {lane: [2 * math.pi * GEO.lane_radius(lane) / 4] * 4 for lane in (0, 1)}
    cfg = demand("normal", hdvs=ring_capacity(GEO, 12.0))
    spawns = sample_circulating(np.random.default_rng(seed), cfg, GEO, circuits, 12.0)
    assert len(spawns) == 24
    for lane in (0, 1):
        on = sorted(sum(circuits[lane][: s.arm]) + s.offset for s in spawns if s.lane == lane)
        circ = sum(circuits[lane])
        gaps = np.diff([*on, on[0] + circ])
        assert (gaps >= 12.0 - 1e-9).all()


def test_the_env_takes_the_demand_and_writes_its_own_route_file():
    env = RoundaboutEnv(mode="normal", hdvs=14, merge_rate_veh_h=360.0, inspector=False, mpc=False)
    try:
        route = env._route_path
        flows = re.findall(r'probability="([0-9.]+)"', route.read_text())
        assert len(flows) == 12 and all(float(p) == pytest.approx(0.1 / 3, abs=1e-6) for p in flows)
        _, info = env.reset(seed=5)
        assert info["n_circulating"] == 14
    finally:
        env.close()
    assert not route.exists()  # the env's own file goes with it
    plain = RoundaboutEnv(mode="hard", hdvs=2)  # the mode's rate: the committed route file
    try:
        assert plain._route_path == plain.cfg.route_path
        assert plain.reset(seed=1)[1]["n_circulating"] == 2
    finally:
        plain.close()


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"hdvs": 25}, "at most 24 circulating HDVs at 12 m spacing"),
        ({"hdvs": -1}, "hdvs must be in 0..24"),
        ({"merge_rate_veh_h": 4000.0}, "merge_rate_veh_h must be in 0..3600"),
        ({"merge_rate_veh_h": 100.0, "route_file": "x.rou.xml"}, "exclude each other"),
    ],
)
def test_demand_past_what_the_ring_holds_is_a_clear_error(kwargs, words):
    with pytest.raises(UserError, match=re.escape(words)):
        RoundaboutEnv(mode="normal", **kwargs)


def test_the_commands_take_the_demand_and_refuse_too_much(cli, tmp_path: Path):
    code, _, err = cli("run", "--hdvs", "30", "--csv", tmp_path / "x.csv")
    assert code == 2 and "at most 24" in err and not (tmp_path / "x.csv").exists()
    code, _, err = cli("train", "--algo", "dqn", "--merge-rate", "-1", "--out", tmp_path / "t")
    assert code == 2 and "merge_rate" in err
    out = tmp_path / "run"
    code, _, err = cli(
        "train", "--algo", "dqn", "--hdvs", "3", "--merge-rate", "0", "--episodes", "2",
        "--no-mpc", "--out", out,
    )  # fmt: skip
    assert code == 0, err
    run = json.loads((out / "config.json").read_text())["run"]
    assert (run["hdvs"], run["merge_rate_veh_h"]) == (3, 0.0)
    code, _, err = cli(
        "eval", "--checkpoint", out / "checkpoint.pt", "--episodes", "1", "--hdvs", "8",
        "--csv", tmp_path / "e.csv",
    )  # fmt: skip
    assert code == 0, err
    code, _, err = cli(
        "train", "--algo", "dqn", "--episodes", "3", "--no-mpc", "--out", out, "--resume"
    )
    assert code == 2 and "hdvs=3" in err
