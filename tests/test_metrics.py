"""Per-episode metrics and the CSV writer."""

from __future__ import annotations

import csv

import pytest

from kdqn_sumo.world.metrics import CSV_COLUMNS, EpisodeCsv, EpisodeRecorder


def test_recorder_folds_steps_into_one_row():
    rec = EpisodeRecorder("kdqn", "hard", 3, 7, "train")
    rec.start({"entry_arm": 1, "exit_arm": 3})
    rec.step(
        1.0,
        False,
        False,
        {
            "speed_samples": [10.0, 12.0],
            "lane_change": True,
            "min_ttc_s": 4.0,
            "inspector_override": True,
            "mpc_fallbacks_step": 2,
            "sim_time_s": 0.2,
        },
    )
    rec.step(
        -100.0,
        True,
        False,
        {
            "speed_samples": [14.0],
            "collision": True,
            "min_ttc_s": 0.5,
            "end_reason": "collision",
            "sim_time_s": 0.3,
        },
    )
    row = rec.row()
    assert row["steps"] == 2 and row["reward"] == pytest.approx(-99.0)
    assert row["collision"] == 1 and row["arrived"] == 0 and row["truncated"] == 0
    assert row["avg_speed_mps"] == pytest.approx(12.0)
    assert row["speed_std_mps"] == pytest.approx((8 / 3) ** 0.5, rel=1e-3)
    assert (
        row["lane_changes"] == 1 and row["inspector_overrides"] == 1 and row["mpc_fallbacks"] == 2
    )
    assert row["min_ttc_s"] == pytest.approx(0.5) and row["travel_time_s"] == ""
    assert row["end_reason"] == "collision" and (row["entry_arm"], row["exit_arm"]) == (1, 3)


def test_recorder_works_on_a_plain_gymnasium_info():
    rec = EpisodeRecorder("dqn", "CartPole-v1", 0, 0)
    for _ in range(3):
        rec.step(1.0, False, False, {})
    rec.step(1.0, False, True, {})
    row = rec.row()
    assert row["steps"] == 4 and row["reward"] == 4.0 and row["truncated"] == 1
    assert (
        row["avg_speed_mps"] == 0.0 and row["min_ttc_s"] == "" and row["end_reason"] == "truncated"
    )


def test_csv_is_rewritten_whole_and_atomically(tmp_path):
    path = tmp_path / "e.csv"
    out = EpisodeCsv(path)
    out.append({"algo": "a", "episode": 0})
    out.append({"algo": "a", "episode": 1})
    rows = list(csv.DictReader(path.open()))
    assert [r["episode"] for r in rows] == ["0", "1"]
    assert list(rows[0].keys()) == list(CSV_COLUMNS)
    assert [p.name for p in tmp_path.iterdir()] == ["e.csv"]  # no temporary file left behind


def test_throttled_csv_defers_rewrites_until_flush(tmp_path):
    path = tmp_path / "e.csv"
    out = EpisodeCsv(path, min_interval_s=3600.0)
    out.append({"algo": "a", "episode": 0})  # the first row is written at once
    out.append({"algo": "a", "episode": 1})
    out.append({"algo": "a", "episode": 2})
    assert [r["episode"] for r in csv.DictReader(path.open())] == ["0"] and out.pending == 2
    out.flush()
    assert [r["episode"] for r in csv.DictReader(path.open())] == ["0", "1", "2"]
    assert out.pending == 0
