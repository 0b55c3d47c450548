"""`kdqn-sumo bench`: the keys INTERFACE.md promises, measured, and bad input."""

from __future__ import annotations

import json

import pytest

from kdqn_sumo.cli.bench import PARTS, bench_networks


def test_bench_env_writes_the_interface_keys(cli, tmp_path):
    out = tmp_path / "bench.json"
    code, stdout, _ = cli("bench", "env", "--sim-seconds", "3", "--json", out)
    assert code == 0 and f"wrote {out}" in stdout
    data = json.loads(out.read_text())
    for mode in ("normal", "hard"):
        full = data[f"env.{mode}.sim_seconds_per_second"]
        bare = data[f"env.{mode}.bare_libsumo_sim_seconds_per_second"]
        core = data[f"env.{mode}.core_sim_seconds_per_second"]
        assert full > 0 and bare > 0 and core > 0
        assert data[f"env.{mode}.ratio_to_bare"] == pytest.approx(full / bare)
        # whole episodes: at least the asked-for simulated time
        assert data[f"env.{mode}.sim_seconds"] >= 3.0 and data[f"env.{mode}.episodes"] >= 1
        # the safety layer and the MPC cost something on top of the bare environment
        assert core > full
    hw = data.get("env.highway_env_roundabout.sim_seconds_per_second")
    if hw is not None:
        assert data["env.normal.speedup_vs_highway_env"] == pytest.approx(
            data["env.normal.sim_seconds_per_second"] / hw
        )
        assert data["env.hard.core_speedup_vs_highway_env"] == pytest.approx(
            data["env.hard.core_sim_seconds_per_second"] / hw
        )
    assert data["machine"]["cpus"] >= 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--sim-seconds", "0"), "--sim-seconds must be positive"),
        (("--record-scenes", "-1"), "--record-scenes must be >= 0"),
        (("--train-episodes", "0"), "--train-episodes and --train-rounds must be >= 1"),
        (("--train-rounds", "0"), "--train-episodes and --train-rounds must be >= 1"),
        (("--train-config", '{"lr": -1}'), "--train-config"),
        (("--train-config", '{"nope": 1}'), "--train-config"),
    ],
)
def test_bench_bad_input_one_line_exit_2(cli, tmp_path, args, message):
    out = tmp_path / "bench.json"
    code, _, err = cli("bench", "train", *args, "--json", out)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_bench_soak_counts_resets_steps_and_rss_growth(cli, tmp_path):
    """A short soak (the full one, 10,000 resets and 100,000 steps, is `kdqn-sumo bench soak`)."""
    out = tmp_path / "soak.json"
    code, stdout, _ = cli(
        "bench", "soak", "--soak-resets", "60", "--soak-steps", "300", "--json", out
    )
    assert code == 0
    data = json.loads(out.read_text())
    assert data["soak.resets"] == 60 and data["soak.steps"] == 300
    assert data["soak.rss_end_mb"] > 0 and abs(data["soak.rss_growth_mb"]) < 30
    code, _, err = cli("bench", "soak", "--soak-resets", "0", "--json", out)
    assert code == 2 and "--soak-resets" in err


def test_bench_train_times_kdqn_and_dqn_on_the_same_episodes(cli, tmp_path):
    """A tiny run (the learners' warm-up shortened by --train-config); `bench all` includes it."""
    out = tmp_path / "bench.json"
    fast = '{"learning_starts": 10}'
    code, _, err = cli(
        "bench", "train", "--train-episodes", "1", "--train-rounds", "2", "--train-config", fast,
        "--json", out,
    )  # fmt: skip
    assert code == 0, err
    data = json.loads(out.read_text())
    for key in (
        "train.kdqn.decisions_per_second",
        "train.dqn.decisions_per_second",
        "train.kdqn_over_dqn_wall",
    ):
        assert isinstance(data[key], float) and data[key] > 0, key
    assert data["train.kdqn_over_dqn_wall"] == pytest.approx(
        data["train.dqn.decisions_per_second"] / data["train.kdqn.decisions_per_second"]
    )
    assert data["train.episodes"] == 2
    for algo in ("kdqn", "dqn"):  # every timed decision is past learning_starts
        assert data[f"train.{algo}.decisions"] >= 2
        assert data[f"train.{algo}.gradient_steps"] == data[f"train.{algo}.decisions"]
    assert not any(k.startswith(("env.", "kan.", "mpc.", "study.", "soak.")) for k in data)
    assert "train" in PARTS


def test_bench_takes_several_parts_and_measures_only_those(cli, tmp_path):
    out = tmp_path / "bench.json"
    code, _, err = cli("bench", "mpc", "mpc", "--json", out)
    assert code == 0, err
    data = json.loads(out.read_text())
    assert "mpc.median_ms" in data and not any(
        k.startswith(("env.", "kan.", "study.")) for k in data
    )
    assert cli("bench", "mpc", "warp")[0] == 2


def test_bench_networks_reports_the_interface_keys() -> None:
    out = bench_networks(obs_dim=8, n_actions=3, hidden=(16,), batch=16, repeats=20)
    for key in ("kan.train_step_ms", "kan.inference_us", "mlp.train_step_ms", "mlp.inference_us",
                "kan_paper.train_step_ms"):  # fmt: skip
        assert out[key] > 0
    assert out["torch_threads"] == 1


def test_record_mpc_scenes_keeps_the_inputs_of_every_solve(tmp_path) -> None:
    from kdqn_sumo.cli.bench import record_mpc_scenes
    from kdqn_sumo.safety.mpc_scenes import load_scenes

    path = tmp_path / "scenes.json"
    assert record_mpc_scenes(path, 4, seed=0) == 4
    scenes = load_scenes(path)
    assert len(scenes) == 4 and {s.episode for s in scenes} <= {0, 1}
    assert all(s.v_target >= 0.0 for s in scenes)
