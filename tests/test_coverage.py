"""The prediction-coverage measure (kdqn_sumo/safety/coverage.py, issue 30 item 7): on
hand-built hypotheses and paths, then on a short SUMO run of scripts/prediction_coverage.py."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from scenes import G, on_approach, on_ring

from kdqn_sumo.safety.config import InspectorConfig
from kdqn_sumo.safety.coverage import (
    ROAD_PARTS,
    Predicted,
    actual_centres,
    box_excess,
    headings,
    pair_coverage,
    path_offsets,
    predicted,
    read_tracks,
    road_part,
    summarise,
)
from kdqn_sumo.safety.prediction import Forecast, sample_times
from kdqn_sumo.world.records import VehicleState

ROOT = Path(__file__).resolve().parents[1]
CFG = InspectorConfig()
MARGIN = (CFG.margin_longitudinal, CFG.margin_lateral)  # (2.35, 1.05) m
T = sample_times(CFG)  # 0, 0.25, ..., 4 s


def straight(speeds: list[float], kinds: tuple[str, ...] | None = None) -> Predicted:
    """Hypotheses along +x from the origin, one per speed [m/s]."""
    z = np.array([v * T for v in speeds], dtype=complex)
    u = np.ones_like(z)
    v = VehicleState("hdv", 0.0, 0.0, speeds[0], 0.0)
    return Predicted(v, kinds or tuple(f"h{i}" for i in range(len(speeds))), z, u)


# --- the road parts -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("lane", "part"),
    [
        ("ring_m1_0", "ring"),
        ("ring_a3_1", "ring"),
        ("in0_1", "entrance"),
        ("out2_0", "exit"),
        (":m0_2_0", "junction"),  # where an entrance merges
        (":d3_1_0", "junction"),  # where an exit leaves
    ],
)
def test_road_part(lane: str, part: str) -> None:
    assert road_part(lane) == part
    assert part in ROAD_PARTS


def test_road_part_refuses_an_unknown_lane() -> None:
    with pytest.raises(ValueError, match="no part"):
        road_part("elsewhere_0")


# --- the margin box -------------------------------------------------------------------------


def test_box_excess_in_the_egos_frame() -> None:
    one = np.ones(1, dtype=complex)
    assert box_excess(np.array([2.0 + 1.0j]), one, MARGIN)[0] == 0.0  # inside
    assert box_excess(np.array([3.0 + 0.0j]), one, MARGIN)[0] == pytest.approx(0.65)
    assert box_excess(np.array([0.0 - 2.0j]), one, MARGIN)[0] == pytest.approx(0.95)
    assert box_excess(np.array([3.35 + 2.05j]), one, MARGIN)[0] == pytest.approx(math.sqrt(2))
    # the ego heading north: 3 m north is along it (0.65 m out), 2 m east across (0.95 m)
    north = np.array([1j])
    assert box_excess(np.array([3.0j]), north, MARGIN)[0] == pytest.approx(0.65)
    assert box_excess(np.array([2.0 + 0.0j]), north, MARGIN)[0] == pytest.approx(0.95)


# --- one pair -------------------------------------------------------------------------------


def test_a_path_inside_the_margin_of_one_hypothesis_is_covered() -> None:
    pred = straight([10.0, 5.0])
    actual = 5.0 * T + 2.0 + 0.9j  # the slow one, 2 m ahead and 0.9 m to the left
    pc = pair_coverage(pred, T, actual.astype(complex), np.ones_like(actual), MARGIN)
    assert pc.covered and pc.excess_m == 0.0 and pc.n_instants == len(T)
    assert pc.first_out_s == math.inf
    assert pc.err_max_m == pytest.approx(math.hypot(2.0, 0.9))


def test_a_path_between_two_hypotheses_leaves_by_the_distance_to_the_nearer() -> None:
    pred = straight([10.0, 5.0], ("const", "accel"))
    actual = (7.5 * T).astype(complex)  # halfway: 10 m from either at 4 s
    pc = pair_coverage(pred, T, actual, np.ones_like(actual), MARGIN)
    assert not pc.covered
    assert pc.excess_m == pytest.approx(10.0 - MARGIN[0])
    assert pc.worst_t_s == pytest.approx(4.0)
    assert pc.along_m == pytest.approx(-10.0) or pc.along_m == pytest.approx(10.0)
    assert pc.across_m == pytest.approx(0.0, abs=1e-9)
    # first out where 2.5 t > 2.35 m: t = 1 s is the first instant past 0.94 s
    assert pc.first_out_s == pytest.approx(1.0)


def test_a_lane_change_is_across_the_path() -> None:
    pred = straight([10.0])
    actual = (10.0 * T - 4.0j * (T >= 2.0)).astype(complex)  # 4 m to the right from 2 s
    pc = pair_coverage(pred, T, actual, np.ones_like(actual), MARGIN)
    assert pc.excess_m == pytest.approx(4.0 - MARGIN[1])
    assert pc.across_m == pytest.approx(-4.0)
    assert pc.along_m == pytest.approx(0.0, abs=1e-9)
    assert pc.first_out_s == pytest.approx(2.0)


def test_unobserved_instants_are_left_out() -> None:
    pred = straight([6.0])
    actual = (5.0 * T).astype(complex)
    actual[T > 1.0] = complex(math.nan, math.nan)  # the episode ended after 1 s
    pc = pair_coverage(pred, T, actual, np.ones_like(actual), MARGIN)
    assert pc.n_instants == int((T <= 1.0).sum())
    assert pc.covered  # 1 m behind at 1 s (it would be 4 m at 4 s)
    pc_out = pair_coverage(straight([20.0]), T, actual, np.ones_like(actual), MARGIN)
    assert not pc_out.covered and pc_out.excess_m == pytest.approx(15.0 - MARGIN[0])


def test_along_is_measured_along_a_curved_path() -> None:
    r, v = 26.0, 10.0
    th = v * T / r
    z = (r * np.exp(1j * th))[None]
    pred = Predicted(VehicleState("hdv", r, 0.0, v, math.pi / 2), ("const",), z, 1j * z / r)
    # 3 m/s slower on the same circle: 12 m of arc behind the prediction at 4 s
    th_act = (v - 3.0) * T / r
    actual = r * np.exp(1j * th_act)
    pc = pair_coverage(pred, T, actual, 1j * np.exp(1j * th_act), MARGIN)
    assert pc.worst_t_s == pytest.approx(4.0) and not pc.covered
    assert (pc.along_m, pc.across_m) == pytest.approx((-12.0, 0.0), abs=0.05)
    # 3 m inside the circle (to the left of a counter-clockwise path)
    inner = (r - 3.0) * np.exp(1j * th[-1])
    along, across = path_offsets(z[0], len(T) - 1, complex(inner))
    assert along == pytest.approx(0.0, abs=0.2)  # (the chords of 2.5 m of arc)
    assert across == pytest.approx(3.0, abs=0.05)


def test_summary_per_part() -> None:
    rows = [
        {"part": "ring", "covered": True, "excess_m": 0.0, "err_max_m": 1.0},
        {"part": "ring", "covered": False, "excess_m": 2.0, "err_max_m": 4.0},
        {"part": "junction", "covered": False, "excess_m": 6.0, "err_max_m": 8.0},
    ]
    by = {s.part: s for s in summarise(rows)}
    assert (by["ring"].pairs, by["ring"].covered, by["ring"].covered_pct) == (2, 1, 50.0)
    assert by["ring"].excess_q[-1] == 2.0  # only the uncovered pair's excess
    assert by["all"].pairs == 3 and by["all"].excess_q[-1] == 6.0
    assert by["entrance"].pairs == 0 and math.isnan(by["entrance"].covered_pct)


# --- the forecast's hypotheses, the fcd file ------------------------------------------------


def test_predicted_is_the_forecasts_samples_by_vehicle() -> None:
    ego = on_approach("ego", 0, 0, 60.0, 10.0, exit_arm=2)
    nbs = [on_ring("a", 10.0, 0, 12.0, accel=-2.0), on_ring("b", 60.0, 1, 20.0)]
    fc = Forecast(ego, nbs, G, CFG)
    pred = predicted(fc)
    assert set(pred) == {n.id for n in fc.nbs}
    s = fc.samples()
    rows = [j for j, h in enumerate(fc.hyps) if h.vehicle.id == "a"]
    assert len(pred["a"].kinds) == len(rows) >= 2 and pred["a"].kinds[:2] == ("const", "accel")
    np.testing.assert_array_equal(pred["a"].z, s.z[rows])
    # at t = 0 every hypothesis is at the centre (the front bumper moved back half a length)
    a = nbs[0]
    c = complex(
        a.x - 0.5 * a.length * math.cos(a.heading), a.y - 0.5 * a.length * math.sin(a.heading)
    )
    assert np.allclose(pred["a"].z[:, 0], c)


FCD = """<?xml version="1.0"?>
<fcd-export>
  <timestep time="1.00">
    <vehicle id="hdv" x="10.00" y="0.00" angle="90.00" speed="10.00" lane="ring_m0_0"/>
    <vehicle id="ego" x="0.00" y="5.00" angle="0.00" speed="5.00" lane="in0_0"/>
  </timestep>
  <timestep time="1.10">
    <vehicle id="hdv" x="11.00" y="0.00" angle="90.00" speed="10.00" lane=":d0_0_0"/>
  </timestep>
</fcd-export>
"""


def test_tracks_from_the_fcd_file(tmp_path: Path) -> None:
    path = tmp_path / "ep_fcd.xml"
    path.write_text(FCD)
    tracks = read_tracks(path)
    assert set(tracks) == {"hdv", "ego"} and set(read_tracks(path, ["hdv"])) == {"hdv"}
    hdv = tracks["hdv"]
    assert hdv.lane_at(1.0) == "ring_m0_0" and hdv.lane_at(1.1) == ":d0_0_0"
    v = VehicleState("hdv", 10.0, 0.0, 10.0, 0.0)
    c = actual_centres(hdv, np.array([1.0, 1.05, 1.1, 1.2]), v, CFG)
    # heading east (SUMO's 90 deg): the centre 2.35 m behind the front bumper
    assert c[:3] == pytest.approx([7.65, 8.15, 8.65])
    assert np.isnan(c[3])  # after its last step: not observed
    assert headings(tracks["ego"], np.array([1.0]))[0] == pytest.approx(1j)  # north


# --- a short SUMO run -----------------------------------------------------------------------


def _script():
    spec = importlib.util.spec_from_file_location(
        "prediction_coverage", ROOT / "scripts" / "prediction_coverage.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_short_sumo_run_measures_every_neighbour(tmp_path: Path) -> None:
    rows = _script().run_mode("normal", 2, 0, "faster", tmp_path)
    assert rows
    K = len(T)
    by_decision: dict[tuple, list[dict]] = {}
    for r in rows:
        by_decision.setdefault((r["episode"], r["decision"]), []).append(r)
        assert r["part"] in ROAD_PARTS
        assert 1 <= r["n_instants"] <= K and r["complete"] == (r["n_instants"] == K)
        assert r["excess_m"] >= 0.0 and (r["excess_m"] == 0.0) == r["covered"]
        assert r["err0_m"] < 0.05  # at the decision the fcd file and the state agree
        for v in r.values():
            assert not (isinstance(v, float) and math.isnan(v)), r
    for rs in by_decision.values():  # every neighbour of every decision, once
        assert len(rs) == rs[0]["n_neighbours"] == len({r["vehicle"] for r in rs})
    cov = sum(r["covered"] for r in rows) / len(rows)
    assert 0.0 < cov < 1.0
    assert not list(tmp_path.rglob("*_fcd.xml"))  # read and removed


@pytest.mark.slow
def test_the_measurement_changes_no_episode(tmp_path: Path) -> None:
    """The same episode with the measurement's forecasts and fcd output and without."""
    import gymnasium as gym

    from kdqn_sumo import ENV_ID
    from kdqn_sumo.learning.learner import episode_seed

    def episode(measure: bool) -> list[tuple]:
        kw = {"sumo_output_dir": str(tmp_path)} if measure else {}
        env = gym.make(ENV_ID, mode="normal", **kw)
        u = env.unwrapped
        out, done = [], False
        env.reset(seed=episode_seed(0, 1, held_out=True))
        while not done:
            if measure:
                predicted(Forecast(u.ego_state, u.neighbour_states, u.geo, u.inspector_config))
            _, r, term, trunc, info = env.step(3)
            e = u.ego_state
            out.append((r, info["action_executed"], e.x if e else None, e.y if e else None))
            done = term or trunc
        env.close()
        return out

    assert episode(True) == episode(False)
