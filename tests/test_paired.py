"""``report STUDY --against REFERENCE``: paired differences on the same held-out episodes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest

from kdqn_sumo.cli.paired import paired_table


def _cell(folder: Path, name: str, seeds: list[int], dist: list[float], coll: list[int]) -> None:
    folder.mkdir(parents=True)
    n = len(seeds)
    pd.DataFrame(
        {
            "algo": "x", "mode": "hard", "seed": 0, "episode": range(n), "phase": "eval",
            "steps": 10, "sim_time_s": 10.0, "reward": 1.0, "collision": coll,
            "arrived": [1 - c for c in coll], "truncated": 0, "avg_speed_mps": 1.0,
            "travel_time_s": 10.0, "lane_changes": 0, "inspector_overrides": 0,
            "mpc_fallbacks": 0, "min_ttc_s": 3.0, "mpc_solves": 1, "distance_m": dist,
            "episode_seed": seeds,
        }
    ).to_csv(folder / name, index=False)  # fmt: skip


def _study(out: Path, kind: str, who: str, names: list[str], cells: dict) -> Path:
    """cells: {(name, seed): (episode seeds, distances, collisions)}"""
    spec = {"kind": kind, "episodes": 4, "grid": {who: names, "mode": ["hard"], "seed": [0, 1]},
            "variant": []}  # fmt: skip
    records = []
    for (name, seed), (eps, dist, coll) in cells.items():
        cid = f"{who}-{name}__mode-hard__seed-{seed}"
        _cell(out / "cells" / cid, "run.csv" if kind == "run" else "eval.csv", eps, dist, coll)
        if kind == "train":  # the training curve the study's summary also reads
            df = pd.read_csv(out / "cells" / cid / "eval.csv")
            df.assign(phase="train").to_csv(out / "cells" / cid / "episodes.csv", index=False)
        records.append({"id": cid, "flags": {who: name, "mode": "hard", "seed": seed},
                        "status": "done", "seconds": 1.0, "commit": "x", "error": ""})  # fmt: skip
    (out / "study.json").write_text(json.dumps({"format": "x", "spec": spec, "cells": records}))
    return out


def test_differences_are_per_seed_on_shared_episodes_then_over_seeds(tmp_path):
    # learner: seed 0 episodes 10, 11, 12 (12 not in the floor's run); seed 1 episodes 20, 21
    learner = _study(tmp_path / "a", "train", "algo", ["kdqn"], {
        ("kdqn", 0): ([10, 11, 12], [150.0, 100.0, 999.0], [0, 0, 0]),
        ("kdqn", 1): ([20, 21], [120.0, 80.0], [0, 1]),
    })  # fmt: skip
    floors = _study(tmp_path / "b", "run", "policy", ["faster"], {
        ("faster", 0): ([11, 10], [100.0, 100.0], [0, 0]),
        ("faster", 1): ([20, 21], [100.0, 100.0], [0, 0]),
    })  # fmt: skip
    table, ids, refs = paired_table(learner, floors)
    assert ids == ["algo", "mode"] and refs == ["ref_policy"]
    row = table.iloc[0]
    # seed 0: (150 + 100) / 20 - 200 / 20 = +2.5 m/s; seed 1: 200 / 20 - 200 / 20 = 0
    assert row["d_speed_mps"] == pytest.approx(1.25)
    t975 = 12.706204736174705  # Student's t, 0.975 quantile, 1 degree of freedom
    half = t975 * math.sqrt(((2.5 - 1.25) ** 2 + 1.25**2) / 1) / math.sqrt(2)
    assert row["d_speed_high"] == pytest.approx(1.25 + half)
    assert row["d_collision_pct"] == pytest.approx(25.0)  # 0 and +50 % points
    assert row["d_arrival_pct"] == pytest.approx(-25.0)
    # episodes: 10 (+5 m/s), 11 (0), 20 (+2), 21 (-2): episode 12 is not paired
    assert row["episodes"] == 4
    assert (row["faster_episodes"], row["slower_episodes"]) == (2, 1)
    assert math.isnan(row["wilcoxon_p"])  # fewer than 10 non-zero differences


def test_report_against_writes_the_paired_tables(tmp_path, cli):
    eps = list(range(12))
    learner = _study(tmp_path / "a", "train", "algo", ["kdqn"], {
        ("kdqn", s): (eps, [120.0] * 12, [0] * 12) for s in (0, 1)
    })  # fmt: skip
    floors = _study(tmp_path / "b", "run", "policy", ["faster", "idle"], {
        (p, s): (eps, [d] * 12, [0] * 12)
        for p, d in (("faster", 100.0), ("idle", 150.0)) for s in (0, 1)
    })  # fmt: skip
    code, stdout, _ = cli("report", learner, "--against", floors)
    assert code == 0
    table = pd.read_csv(learner / "paired.csv").set_index("ref_policy")
    assert table.loc["faster", "d_speed_mps"] == pytest.approx(2.0)
    assert table.loc["idle", "d_speed_mps"] == pytest.approx(-3.0)
    assert table.loc["faster", "faster_episodes"] == 24
    assert table.loc["faster", "wilcoxon_p"] < 0.001
    assert "| kdqn | faster | +2.00 [+2.00, +2.00]" in (learner / "paired.md").read_text()


def test_against_a_folder_that_is_no_study_is_one_line_and_status_2(tmp_path, cli):
    learner = _study(tmp_path / "a", "train", "algo", ["kdqn"], {
        ("kdqn", 0): ([1], [1.0], [0])
    })  # fmt: skip
    (tmp_path / "empty").mkdir()
    code, _, stderr = cli("report", learner, "--against", tmp_path / "empty")
    assert code == 2 and "not a study folder" in stderr and len(stderr.strip().splitlines()) == 1
    assert not (learner / "paired.csv").exists()


def test_density_levels_pair_only_with_the_same_demand(tmp_path):
    """A density study's levels are variants setting --hdvs / --merge-rate: the same seed's
    episodes at another level are other traffic, never a pair."""
    eps = list(range(12))

    def levels(out: Path, who: str, name: str, dist: dict[str, float]) -> Path:
        out.mkdir(parents=True)
        _study(out, "run", who, [name], {})
        record = json.loads((out / "study.json").read_text())
        record["spec"]["variant"] = [{"name": "L0", "hdvs": 0}, {"name": "L8", "hdvs": 24}]
        for level, hdvs in (("L0", 0), ("L8", 24)):
            for seed in (0, 1):
                cid = f"{who}-{name}__mode-hard__seed-{seed}__{level}"
                _cell(out / "cells" / cid, "run.csv", eps, [dist[level]] * 12, [0] * 12)
                record["cells"].append({"id": cid, "status": "done", "seconds": 1.0,
                                        "commit": "x", "error": "", "flags": {who: name,
                                        "mode": "hard", "seed": seed, "hdvs": hdvs,
                                        "variant": level}})  # fmt: skip
        (out / "study.json").write_text(json.dumps(record))
        return out

    trained = levels(tmp_path / "a", "policy", "kdqn", {"L0": 150.0, "L8": 30.0})
    reference = levels(tmp_path / "b", "policy", "faster", {"L0": 190.0, "L8": 25.0})
    table, _, _ = paired_table(trained, reference)
    got = {(r.variant, r.ref_variant): r.d_speed_mps for r in table.itertuples()}
    assert got == {("L0", "L0"): pytest.approx(-4.0), ("L8", "L8"): pytest.approx(0.5)}
