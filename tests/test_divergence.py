"""scripts/divergence.py: where two policies first execute different actions, and where that was."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pandas as pd

_PATH = Path(__file__).resolve().parents[1] / "scripts" / "divergence.py"
_spec = importlib.util.spec_from_file_location("divergence", _PATH)
divergence = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(divergence)


def _log(xy, applied, chosen=None):
    return pd.DataFrame(
        {
            "x_m": [p[0] for p in xy],
            "y_m": [p[1] for p in xy],
            "action_applied": applied,
            "action_chosen": chosen if chosen is not None else applied,
        }
    )


# Approach from the west, on the ring (radius 24 m), out to the north.
PATH = [(-80.0, -6.0), (-40.0, -6.0), (-24.0, 0.0), (0.0, 24.0), (6.0, 60.0)]


def test_decisions_are_approach_until_the_ring_then_ring_then_exit():
    assert divergence.regions(_log(PATH, [3] * 5)) == [
        "approach", "approach", "ring", "ring", "exit",
    ]  # fmt: skip


def test_the_first_applied_difference_is_found_with_its_region_and_actions():
    a = _log(PATH, [3, 3, 3, 2, 3], chosen=[0, 3, 3, 2, 3])
    b = _log(PATH, [3, 3, 3, 1, 3])
    d = divergence.first_divergence(a, b)
    assert d == {"decision": 3, "region": "ring", "applied_a": "LANE_RIGHT",
                 "applied_b": "IDLE", "chosen_differ": 2}  # fmt: skip


def test_identical_episodes_do_not_diverge_even_if_one_is_longer():
    a, b = _log(PATH, [3] * 5), _log(PATH[:3], [3] * 3)
    assert divergence.first_divergence(a, b)["region"] == "none"


def test_the_entrance_lane_is_read_from_the_distance_to_the_arms_axis():
    """Lane 1 is centred 2.25 m from the axis, lane 0 6.25 m (0.5 m splitter, 4 m lanes), on
    whichever arm; the lane at the last decision before the ring counts."""
    west_left = [(-80.0, -2.25), (-40.0, -2.25), (-24.0, 0.0)]
    west_moved_right = [(-80.0, -2.25), (-40.0, -6.25), (-24.0, 0.0)]
    south_right = [(6.25, -80.0), (6.25, -40.0), (0.0, -24.0)]
    on_ring = [(-24.0, 0.0), (0.0, 24.0)]
    assert divergence.entrance_lane(_log(west_left, [3] * 3)) == 1
    assert divergence.entrance_lane(_log(west_moved_right, [2, 3, 3])) == 0
    assert divergence.entrance_lane(_log(west_moved_right[:1], [2])) == 1  # where it started
    assert divergence.entrance_lane(_log(south_right, [3] * 3)) == 0
    assert divergence.entrance_lane(_log(on_ring, [3] * 2)) == -1
