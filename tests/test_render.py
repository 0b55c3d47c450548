"""Pictures: the env's render modes, the decision log, and ``kdqn-sumo render``."""

from __future__ import annotations

import math
from contextlib import nullcontext

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from PIL import Image

from kdqn_sumo import ENV_ID
from kdqn_sumo.cli.decision_log import DecisionLog, decision_log_path, read_decision_log
from kdqn_sumo.cli.render import EpisodeRecord, draw_episode, load_episode
from kdqn_sumo.env import OverrideMark, RoundaboutEnv
from kdqn_sumo.errors import UserError
from kdqn_sumo.world.drawing import (
    EGO_COLOUR,
    HDV_COLOUR,
    OVERRIDE_COLOUR,
    Scene,
    draw_scene,
    figure_to_array,
    lane_outline,
    network_lanes,
    new_figure,
)
from kdqn_sumo.world.records import VehiclePose

# An episode with inspector overrides and MPC fallbacks (seed 1000, hard mode, random policy).
RUN = ("--mode", "hard", "--policy", "random", "--episodes", "2", "--seed", "4")


def rgb(hex_colour: str) -> np.ndarray:
    return np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)])


def pixel(fig, ax, x: float, y: float, img: np.ndarray) -> np.ndarray:
    """The colour at network point (x, y) [m] of a drawn figure's image."""
    px, py = ax.transData.transform((x, y))
    return img[int(round(img.shape[0] - py)), int(round(px))].astype(int)


def near(colour: np.ndarray, hex_colour: str, tol: int = 40) -> bool:
    return bool(np.abs(colour - rgb(hex_colour)).max() <= tol)


def drawn_near(fig, ax, x: float, y: float, img: np.ndarray, hex_colour: str, tol: int = 60,
               radius_px: int = 3) -> bool:  # fmt: skip
    """Whether ``hex_colour`` is drawn within ``radius_px`` pixels of network point (x, y): a
    marker's outline or a neighbour's marker may cover its very centre."""
    px, py = ax.transData.transform((x, y))
    r, c = int(round(img.shape[0] - py)), int(round(px))
    patch = img[r - radius_px : r + radius_px + 1, c - radius_px : c + radius_px + 1].astype(int)
    return bool((np.abs(patch - rgb(hex_colour)).max(axis=2) <= tol).any())


def rollout(env, seed: int, actions, render: bool) -> list:
    """(obs, reward, terminated, truncated, the info's numbers) per step; rendering each step
    when ``render``."""
    obs, info = env.reset(seed=seed)
    out = [(obs.copy(), info["ego_xy"], info["sumo_time_s"])]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        if render:
            img = env.render()
            assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
        keys = ("inspector_override", "mpc_fallbacks_step", "action_applied", "ego_xy", "speed")
        out.append((obs.copy(), r, term, trunc, tuple(info[k] for k in keys)))
        if term or trunc:
            break
    return out


# --- the geometry of the drawing -------------------------------------------------------------


def test_lane_outline_is_the_lane_widened_both_sides():
    poly = lane_outline([(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)], 4.0)
    assert poly.shape == (6, 2)
    assert np.allclose(poly[0], (0.0, 2.0)) and np.allclose(poly[-1], (0.0, -2.0))
    # at the corner the offset is along the bisector, one half-width from the centre line
    assert np.hypot(*(poly[1] - (10.0, 0.0))) == pytest.approx(2.0)
    assert np.allclose(poly[2], (8.0, 10.0)) and np.allclose(poly[3], (12.0, 10.0))


def test_vehicle_box_lies_behind_the_front_bumper():
    v = VehiclePose("a", 10.0, 0.0, math.pi / 2, 5.0, length=4.0, width=2.0)  # heading north
    corners = np.array(v.corners())
    assert np.allclose(corners, [(9.0, 0.0), (11.0, 0.0), (11.0, -4.0), (9.0, -4.0)])


def test_network_lanes_carry_the_junction_connections():
    lanes = network_lanes(str(_net()))
    by_id = {lane.id: lane for lane in lanes}
    # in0 -> ring_m0 through the merge junction lane :m0_0_0 (the network's connection list)
    assert by_id[":m0_0_0"].connects == ("in0", "ring_m0", 0)
    assert by_id[":m0_0_0"].on_route(["in0", "ring_m0", "ring_m1"])
    assert not by_id[":m0_0_0"].on_route(["ring_m3", "ring_m0"])
    assert by_id["ring_m0_1"].on_route(["ring_m0"]) and by_id["ring_m0_1"].lane_number == 1


def _net():
    from kdqn_sumo.env import DEFAULT_NET

    return DEFAULT_NET


def test_scene_drawing_puts_vehicles_route_and_override_where_they_are():
    lanes = network_lanes(str(_net()))
    ego = VehiclePose("ego", 0.0, -26.0, 0.0, 10.0)  # on the outer ring lane, heading east
    hdv = VehiclePose("h1", 26.0, 10.0, math.pi / 2, 10.0)
    mark = OverrideMark(3.0, -50.0, 50.0, chosen=0, applied=1, follow_idm=False)
    scene = Scene(1.0, (ego, hdv), "ego", ("ring_m0", "ring_m1"), 1, mark)
    fig, ax, _ = new_figure()
    draw_scene(ax, scene, lanes)
    img = figure_to_array(fig)
    assert img.shape == (600, 600, 3) and img.dtype == np.uint8
    assert near(pixel(fig, ax, -2.35, -26.0, img), EGO_COLOUR)  # box centre: 2.35 m behind
    assert near(pixel(fig, ax, 26.0, 7.65, img), HDV_COLOUR)
    assert near(pixel(fig, ax, -50.0, 50.0, img), OVERRIDE_COLOUR, tol=60)
    assert "LANE_LEFT -> IDLE" in [t.get_text().split("\n")[-1] for t in ax.texts]


# --- the environment's render modes ----------------------------------------------------------


def test_render_modes_are_declared_and_a_bad_one_refused():
    assert set(RoundaboutEnv.metadata["render_modes"]) == {"human", "rgb_array"}
    env = gym.make(ENV_ID, render_mode="rgb_array")
    try:
        assert env.render_mode == "rgb_array"
        assert env.metadata["render_fps"] == pytest.approx(1.0)  # one frame per 1 s decision
    finally:
        env.close()
    with pytest.raises(UserError, match="render_mode"):
        RoundaboutEnv(render_mode="movie")


def test_rgb_array_shows_the_ego_where_it_is():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    try:
        env.reset(seed=5)
        for _ in range(4):
            env.step(3)  # FASTER
        img = env.render()
        assert img.shape == (600, 600, 3) and img.dtype == np.uint8
        viewer = env.unwrapped._viewer
        ego = next(v for v in env.unwrapped.adapter.vehicle_poses() if v.id == "ego")
        cx = ego.x - 0.5 * ego.length * math.cos(ego.heading)
        cy = ego.y - 0.5 * ego.length * math.sin(ego.heading)
        assert near(pixel(viewer.fig, viewer.ax, cx, cy, img), EGO_COLOUR)
    finally:
        env.close()


def test_rendering_does_not_change_the_episode():
    rng = np.random.default_rng(3)
    actions = [int(a) for a in rng.integers(5, size=25)]
    plain = RoundaboutEnv(mode="hard")
    try:
        a = rollout(plain, 1000, actions, render=False)
    finally:
        plain.close()
    drawn = RoundaboutEnv(mode="hard", render_mode="rgb_array")
    try:
        b = rollout(drawn, 1000, actions, render=True)
        overrides = sum(step[4][0] for step in b[1:])
    finally:
        drawn.close()
    assert overrides > 0  # the inspector was at work (its marks were drawn)
    assert len(a) == len(b)
    assert np.array_equal(a[0][0], b[0][0]) and a[0][1:] == b[0][1:]
    for x, y in zip(a[1:], b[1:], strict=True):
        assert np.array_equal(x[0], y[0]) and x[1:] == y[1:]


def test_human_mode_draws_in_a_window_and_returns_none():
    import matplotlib
    import matplotlib.pyplot as plt

    # Without a display matplotlib draws off-screen, and the env says that nothing is shown.
    headless = matplotlib.get_backend().lower() == "agg"
    warns = pytest.warns(UserWarning, match="nothing is shown") if headless else nullcontext()
    # 5 decisions per second (render_fps 5): the window is paced to it
    env = gym.make(ENV_ID, render_mode="human", decision_period=2)
    try:
        with warns:
            assert env.reset(seed=2)[0] is not None
        env.step(1)
        assert env.render() is None
        fig = env.unwrapped._viewer.fig
        assert plt.fignum_exists(fig.number) and fig.axes[0].collections  # lanes, vehicles
    finally:
        env.close()
    assert not plt.fignum_exists(fig.number)  # close() closes the window


# --- the decision log ------------------------------------------------------------------------


def test_decision_log_records_each_decision_where_it_was_taken(tmp_path):
    reset_info = {
        "output_prefix": str(tmp_path / "ep00003"),
        "ego_xy": (1.0, 2.0),
        "sumo_time_s": 4.2,
    }
    log = DecisionLog.for_episode(reset_info)
    assert log.path == tmp_path / "ep00003_decisions.csv" == decision_log_path(tmp_path / "ep00003")
    log.step(
        0.5,
        {
            "ego_xy": (3.0, 4.0),
            "sumo_time_s": 5.2,
            "sim_time_s": 1.0,
            "action_chosen": 3,
            "action_applied": 1,
            "inspector_override": True,
            "follow_idm": True,
            "mpc_fallbacks_step": 0,
            "mpc_solves_step": 3,
            "end_reason": "",
        },
    )
    log.step(
        -1.0,
        {
            "ego_xy": (5.0, 6.0),
            "sumo_time_s": 6.2,
            "sim_time_s": 2.0,
            "action_chosen": 1,
            "action_applied": 1,
            "inspector_override": False,
            "mpc_fallbacks_step": 2,
            "mpc_solves_step": 3,
            "end_reason": "arrived",
        },
    )
    assert log.write() == log.path
    rows = read_decision_log(log.path)
    assert [(r.x_m, r.y_m, r.sumo_time_s, r.episode_time_s) for r in rows] == [
        (1.0, 2.0, 4.2, 0.0),  # the first decision was taken at the reset's position
        (3.0, 4.0, 5.2, 1.0),
    ]
    assert [r.inspector_override for r in rows] == [True, False]
    assert [r.mpc_fallbacks for r in rows] == [0, 2] and rows[1].end_reason == "arrived"
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically
    assert DecisionLog.for_episode({"ego_xy": (0.0, 0.0)}) is None  # no outputs kept: no log


def test_a_file_that_is_no_decision_log_is_a_user_error(tmp_path):
    bad = tmp_path / "x.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(UserError, match="not a decision log"):
        read_decision_log(bad)


# --- kdqn-sumo render ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sumo_run(tmp_path_factory):
    """Two episodes with SUMO's outputs and the decision logs: (dir, per-episode CSV)."""
    from kdqn_sumo.cli import main

    root = tmp_path_factory.mktemp("run")
    csv = root / "run.csv"
    code = main(
        ["run", *RUN, "--csv", str(csv), "--sumo-output", str(root / "sumo"), "--no-progress"]
    )
    assert code == 0
    return root / "sumo", pd.read_csv(csv)


def test_run_keeps_a_decision_log_that_agrees_with_the_csv(sumo_run):
    out, df = sumo_run
    for ep, row in df.iterrows():
        rows = read_decision_log(out / f"ep{ep:05d}_decisions.csv")
        assert len(rows) == row.steps
        assert sum(r.inspector_override for r in rows) == row.inspector_overrides
        assert sum(r.mpc_fallbacks for r in rows) == row.mpc_fallbacks
        assert rows[-1].end_reason == row.end_reason
        # the first decision starts where SUMO's fcd has the ego at that time
        rec = load_episode(out, ep)
        i = rec.ego.at(rows[0].sumo_time_s)
        assert i is not None
        assert (rec.ego.x[i], rec.ego.y[i]) == pytest.approx((rows[0].x_m, rows[0].y_m), abs=0.01)


def test_episode_picture_marks_the_overrides_where_they_happened(sumo_run):
    out, df = sumo_run
    assert df.inspector_overrides[0] > 0 and df.mpc_fallbacks[0] > 0
    rec: EpisodeRecord = load_episode(out, 0)
    fig, ax, cax = new_figure(with_colourbar=True)
    draw_episode(fig, ax, cax, rec, network_lanes(str(_net())))
    img = figure_to_array(fig)
    first = next(d for d in rec.decisions if d.inspector_override)
    assert drawn_near(fig, ax, first.x_m, first.y_m, img, OVERRIDE_COLOUR)
    assert rec.outcome == df.end_reason[0]
    # the ego's path is coloured by its ground speed: SUMO's speed times the lane's factor
    v = rec.ego.ground_speed(rec.ground_factor)
    assert 0.0 <= v.min() and v.max() <= 25.0 + 1e-6


def test_render_writes_a_png_and_a_gif(cli, sumo_run, tmp_path):
    out, df = sumo_run
    png, gif = tmp_path / "ep1.png", tmp_path / "ep1.gif"
    code, stdout, _ = cli(
        "render", out, "--episode", "1", "--out", png, "--gif", gif, "--gif-step", "2"
    )
    assert code == 0 and "wrote" in stdout
    assert Image.open(png).size == (600, 600)
    ego = load_episode(out, 1).ego
    with Image.open(gif) as anim:
        # one frame every 2 s of the ego's time in SUMO, then the last moment
        assert anim.n_frames == len(np.arange(ego.t[0], ego.t[-1], 2.0)) + 1
    assert ego.t[-1] - ego.t[0] == pytest.approx(df.sim_time_s[1], abs=0.5)


@pytest.mark.parametrize(
    ("where", "args", "message"),
    [
        ("missing", (), "no such directory"),
        ("empty", (), "no SUMO fcd output"),
        ("run", ("--episode", "9"), "no episode 9"),
        ("run", ("--episode", "-1"), "--episode must be >= 0"),
        ("run", ("--gif", "x.png"), "must be a .gif"),
        ("truncated", (), "incomplete or malformed"),
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(cli, sumo_run, tmp_path, where, args, message):
    folder = {"missing": tmp_path / "nope", "empty": tmp_path, "run": sumo_run[0]}.get(where)
    if where == "truncated":
        folder = tmp_path / "cut"
        folder.mkdir()
        text = (sumo_run[0] / "ep00000_fcd.xml").read_text()
        (folder / "ep00000_fcd.xml").write_text(text[: len(text) // 2])
    png = tmp_path / "pic.png"
    code, _, err = cli("render", folder, "--out", png, *args)
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not png.exists() and not list(tmp_path.glob("*.gif"))
