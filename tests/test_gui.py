"""sumo-gui through traci: the same episodes as headless libsumo, a picture of the network.

These tests need a display: the one in ``DISPLAY``, or a virtual one from Xvfb (Debian's
``xvfb`` package, which ``.ci/run`` installs). They skip only when neither exists, and never in
CI (``CI=true``), where a missing Xvfb is a failure.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import time

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from kdqn_sumo.env import IDLE, RoundaboutEnv
from kdqn_sumo.world.sumo_adapter import EGO_GUI_COLOUR

RUN = ("run", "--mode", "hard", "--policy", "random", "--episodes", "1", "--seed", "1000")


@pytest.fixture(scope="module")
def display():
    """A display for sumo-gui: ``DISPLAY`` if set, else an Xvfb started for these tests."""
    if os.environ.get("DISPLAY"):
        yield os.environ["DISPLAY"]
        return
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        if os.environ.get("CI") == "true":
            pytest.fail("CI must run the GUI tests: install Xvfb (Debian package xvfb)")
        pytest.skip("no DISPLAY and no Xvfb (apt-get install xvfb)")
    # -displayfd: Xvfb picks a free display number and writes it to fd 1 once it is ready
    proc = subprocess.Popen(
        [xvfb, "-displayfd", "1", "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
    )
    number = proc.stdout.readline().decode().strip()
    if not number.isdigit():
        proc.kill()
        pytest.fail(f"Xvfb did not start (exit status {proc.wait()})")
    os.environ["DISPLAY"] = f":{number}"
    try:
        yield os.environ["DISPLAY"]
    finally:
        del os.environ["DISPLAY"]
        proc.terminate()
        proc.wait(timeout=10)


def _wait_for(path, timeout_s: float = 10.0) -> None:
    end = time.monotonic() + timeout_s
    while not (path.is_file() and path.stat().st_size > 0):
        if time.monotonic() > end:
            raise AssertionError(f"sumo-gui wrote no screenshot {path}")
        time.sleep(0.05)
    time.sleep(0.2)  # the file may still be being written


def test_gui_screenshot_shows_the_network_and_the_ego(display, tmp_path):
    env = RoundaboutEnv(mode="normal", gui=True, gui_delay_ms=0, inspector=False, mpc=False)
    shot = tmp_path / "view.png"
    try:
        env.reset(seed=1)
        env.adapter.screenshot(shot)  # written at the end of the next SUMO step
        env.step(IDLE)
        _wait_for(shot)
        x0, y0, x1, y1 = env.adapter.gui_boundary()
    finally:
        env.close()
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    h, w, _ = img.shape
    background = img[2, 2]  # a corner of the view: no road there

    def at(x: float, y: float) -> np.ndarray:
        return img[int((y1 - y) / (y1 - y0) * h), int((x - x0) / (x1 - x0) * w)]

    # The view is on the roundabout: both ring lanes' centre lines (r = 22 m, 26 m) are drawn
    # road, the central island and the space between the arms are background. The samples
    # avoid the arm axes, where sumo-gui draws the (white, like the background) borders between
    # the diverge and the merge junction.
    ring = [
        at(r * math.cos(a), r * math.sin(a))
        for r in (22.0, 26.0)
        for a in np.linspace(0.0, 2.0 * math.pi, 16, endpoint=False) + math.pi / 16
    ]
    on_road = [not np.array_equal(px, background) for px in ring]
    assert sum(on_road) >= 0.9 * len(ring)
    for x, y in ((0.0, 0.0), (50.0, 50.0), (-50.0, -50.0)):
        assert np.array_equal(at(x, y), background)
    # the ego is drawn in its own colour (red), nothing else is
    red = np.abs(img - np.array(EGO_GUI_COLOUR[:3])).max(axis=2) < 40
    assert red.sum() > 20


def test_the_gui_episode_is_the_headless_one(cli, display, tmp_path):
    gui, plain = tmp_path / "gui.csv", tmp_path / "plain.csv"
    code, _, err = cli(*RUN, "--csv", gui, "--gui", "--gui-delay", "0", "--no-progress")
    assert code == 0, err
    code, _, err = cli(*RUN, "--csv", plain, "--no-progress")
    assert code == 0, err
    assert gui.read_text() == plain.read_text()
    df = pd.read_csv(gui)
    assert df.inspector_overrides[0] > 0  # the whole stack ran through traci


def test_gui_without_a_display_is_a_one_line_error(cli, tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    csv = tmp_path / "x.csv"
    code, _, err = cli(*RUN, "--csv", csv, "--gui", "--no-progress")
    assert code == 2 and "needs a display" in err and len(err.strip().splitlines()) == 1
    assert not csv.exists()
