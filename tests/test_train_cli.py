"""``kdqn-sumo train`` / ``kdqn-sumo eval`` on CartPole: outputs, resume, Ctrl-C, bad input."""

from __future__ import annotations

import csv
import json
import os
import signal
from pathlib import Path

import gymnasium as gym
import pytest
import torch

from kdqn_sumo.cli.evaluate import load_policy
from kdqn_sumo.learning.learner import load_checkpoint
from kdqn_sumo.world.metrics import CSV_COLUMNS

# Fast-learning overrides: updates and target syncs start within the first episodes.
FAST = {
    "learning_starts": 30,
    "train_freq": 1,
    "gradient_steps": 1,
    "target_update_interval": 20,
    "buffer_size": 400,
    "eps_decay_steps": 300,
}
TEST_ENV = "KdqnSumoTestCartPole-v0"


class _Faults:
    """Global step counter of the test env and what to do at a given step."""

    steps = 0
    sigint_at: int | None = None
    crash_at: int | None = None


class _FaultyCartPole(gym.Wrapper):
    """CartPole that can send itself SIGINT (a user's Ctrl-C) or crash at a given step."""

    def __init__(self) -> None:
        super().__init__(gym.make("CartPole-v1"))

    def step(self, action: int):
        _Faults.steps += 1
        if _Faults.sigint_at == _Faults.steps:
            os.kill(os.getpid(), signal.SIGINT)
        if _Faults.crash_at == _Faults.steps:
            raise RuntimeError("simulated crash")
        return self.env.step(action)


if TEST_ENV not in gym.registry:
    gym.register(TEST_ENV, entry_point=_FaultyCartPole)


@pytest.fixture(autouse=True)
def _reset_faults() -> None:
    _Faults.steps, _Faults.sigint_at, _Faults.crash_at = 0, None, None


@pytest.fixture
def fast_config(tmp_path: Path) -> Path:
    path = tmp_path / "fast.json"
    path.write_text(json.dumps(FAST), encoding="utf-8")
    return path


def _train(
    cli,
    out: Path,
    cfg: Path,
    *extra: str,
    algo: str = "dqn",
    episodes: int = 8,
    env: str = "CartPole-v1",
):
    """``train`` on CartPole with the overrides ``cfg`` (a resumed run keeps its own config)."""
    config = () if "--resume" in extra else ("--config", cfg)
    return cli(
        "train", "--algo", algo, "--env", env, "--episodes", str(episodes), "--out", out,
        *config, "--checkpoint-every", "3", *extra,
    )  # fmt: skip


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_train_writes_config_csv_checkpoint_and_summary(
    cli, tmp_path: Path, fast_config: Path
) -> None:
    out = tmp_path / "run"
    code, stdout, stderr = _train(cli, out, fast_config, algo="kdqn", episodes=5)
    assert code == 0, stderr
    assert {p.name for p in out.iterdir()} == {"config.json", "episodes.csv", "checkpoint.pt"}
    config = json.loads((out / "config.json").read_text())
    assert config["run"]["algo"] == "kdqn" and config["run"]["env_id"] == "CartPole-v1"
    assert config["learner"]["learning_starts"] == 30  # the override is resolved into it
    assert (
        config["learner"]["kan"]["grid_size"] == 5 and config["learner"]["kan"]["spline_order"] == 3
    )
    with open(out / "episodes.csv", encoding="utf-8") as fh:
        assert fh.readline().strip().split(",") == list(CSV_COLUMNS)
    rows = _rows(out / "episodes.csv")
    assert [r["episode"] for r in rows] == ["0", "1", "2", "3", "4"]
    assert {(r["algo"], r["mode"], r["phase"]) for r in rows} == {("kdqn", "CartPole-v1", "train")}
    assert all(float(r["reward"]) == int(r["steps"]) for r in rows)  # CartPole: +1 per step
    ckpt = load_checkpoint(out / "checkpoint.pt")
    assert len(ckpt["rows"]) == 5 and ckpt["agent"]["grad_steps"] > 0
    assert "5/5 episodes" in stdout


@pytest.mark.parametrize("algo", ["kdqn", "dqn"])
def test_resumed_run_writes_the_same_rows(cli, tmp_path: Path, algo: str) -> None:
    """Bit-identical continuation: same CSV rows and the same final Q-network. 8 gradient steps
    per transition (~1500 in all), so that any hidden state (e.g. a constant that differs in
    its last bit between processes) would show up."""
    cfg = tmp_path / "heavy.json"
    cfg.write_text(json.dumps({**FAST, "gradient_steps": 8}), encoding="utf-8")
    assert _train(cli, tmp_path / "a", cfg, algo=algo, episodes=8)[0] == 0
    assert _train(cli, tmp_path / "b", cfg, algo=algo, episodes=4)[0] == 0
    code, _, stderr = _train(cli, tmp_path / "b", cfg, "--resume", algo=algo, episodes=8)
    assert code == 0, stderr
    a, b = (tmp_path / d / "episodes.csv" for d in "ab")
    assert a.read_text() == b.read_text()
    qa = load_checkpoint(tmp_path / "a" / "checkpoint.pt")["agent"]["q_net"]
    qb = load_checkpoint(tmp_path / "b" / "checkpoint.pt")["agent"]["q_net"]
    assert all(torch.equal(qa[k], qb[k]) for k in qa)


def test_ctrl_c_saves_a_checkpoint_and_resume_continues_exactly(
    cli, tmp_path: Path, fast_config: Path
) -> None:
    assert _train(cli, tmp_path / "a", fast_config, env=TEST_ENV)[0] == 0
    _Faults.steps, _Faults.sigint_at = 0, 70  # somewhere inside an early episode
    code, _, stderr = _train(cli, tmp_path / "b", fast_config, env=TEST_ENV)
    assert code == 130
    assert "resume with --resume" in stderr
    done = len(_rows(tmp_path / "b" / "episodes.csv"))
    assert 1 <= done < 8  # the interrupted episode was finished, the run stopped there
    assert len(load_checkpoint(tmp_path / "b" / "checkpoint.pt")["rows"]) == done
    _Faults.sigint_at = None
    assert _train(cli, tmp_path / "b", fast_config, "--resume", env=TEST_ENV)[0] == 0
    assert (tmp_path / "a" / "episodes.csv").read_text() == (
        tmp_path / "b" / "episodes.csv"
    ).read_text()


def test_a_crash_leaves_the_last_periodic_checkpoint(
    cli, tmp_path: Path, fast_config: Path
) -> None:
    assert _train(cli, tmp_path / "a", fast_config, env=TEST_ENV)[0] == 0
    steps_a = sum(int(r["steps"]) for r in _rows(tmp_path / "a" / "episodes.csv"))
    _Faults.steps, _Faults.crash_at = 0, steps_a - 1  # during the last episode
    with pytest.raises(RuntimeError, match="simulated crash"):
        _train(cli, tmp_path / "b", fast_config, env=TEST_ENV)
    ckpt = load_checkpoint(tmp_path / "b" / "checkpoint.pt")
    assert len(ckpt["rows"]) == 6  # written after episodes 3 and 6 (--checkpoint-every 3)
    _Faults.crash_at = None
    assert _train(cli, tmp_path / "b", fast_config, "--resume", env=TEST_ENV)[0] == 0
    assert (tmp_path / "a" / "episodes.csv").read_text() == (
        tmp_path / "b" / "episodes.csv"
    ).read_text()


def test_corrupt_checkpoint_is_one_line_error(cli, tmp_path: Path, fast_config: Path) -> None:
    out = tmp_path / "run"
    assert _train(cli, out, fast_config, episodes=2)[0] == 0
    path = out / "checkpoint.pt"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # truncated
    for argv in (
        ("train", "--algo", "dqn", "--env", "CartPole-v1", "--out", out, "--resume"),
        ("eval", "--checkpoint", path, "--episodes", "1", "--csv", tmp_path / "e.csv"),
    ):
        code, stdout, stderr = cli(*argv)
        assert code == 2
        assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr
        assert "truncated or corrupt" in stderr
    assert not (tmp_path / "e.csv").exists()
    torch.save({"weights": torch.zeros(3)}, path)  # readable, but not ours
    code, _, stderr = cli("eval", "--checkpoint", path, "--csv", tmp_path / "e.csv")
    assert code == 2 and "not a kdqn_sumo checkpoint" in stderr


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("--algo", "sac", "--env", "CartPole-v1"), "invalid choice"),
        (("--algo", "dqn", "--env", "CartPole-v1", "--episodes", "-1"), "must be >= 0"),
        (("--algo", "dqn", "--env", "CartPole-v1", "--resume"), "no checkpoint"),
        (("--algo", "dqn", "--env", "CartPole-v1", "--mode", "hard"), "only for the roundabout"),
        (("--algo", "dqn", "--env", "NoSuchEnv-v0"), "cannot make environment"),
        (("--algo", "dqn", "--env", "Pendulum-v1"), "must be Discrete"),
    ],
)
def test_bad_input_is_one_line_exit_2(
    cli, tmp_path: Path, argv: tuple[str, ...], message: str
) -> None:
    code, _, stderr = cli("train", *argv, "--out", tmp_path / "run")
    assert code == 2
    assert message in stderr and len(stderr.strip().splitlines()) == 1


def test_unwritable_out_existing_run_and_bad_config(cli, tmp_path: Path, fast_config: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, stderr = cli(
        "train", "--algo", "dqn", "--env", "CartPole-v1", "--out", blocker / "run"
    )
    assert code == 2 and "cannot create directory" in stderr
    out = tmp_path / "run"
    assert _train(cli, out, fast_config, episodes=1)[0] == 0
    code, _, stderr = _train(cli, out, fast_config, episodes=1)
    assert code == 2 and "already holds a run" in stderr
    argv = ("train", "--algo", "dqn", "--env", "CartPole-v1", "--out", out, "--resume")
    code, _, stderr = cli(*argv, "--config", fast_config)
    assert code == 2 and "checkpoint's learner config" in stderr
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"learning_rate": 1.0}))
    code, _, stderr = _train(cli, tmp_path / "other", bad, episodes=1)
    assert code == 2 and "unknown key" in stderr


def test_eval_greedy_held_out_rows_and_load_policy(cli, tmp_path: Path, fast_config: Path) -> None:
    out = tmp_path / "run"
    assert _train(cli, out, fast_config, algo="kdqn", episodes=3)[0] == 0
    ckpt = out / "checkpoint.pt"
    for name in ("e1.csv", "e2.csv"):
        code, stdout, stderr = cli(
            "eval", "--checkpoint", ckpt, "--episodes", "3", "--seed", "5", "--csv", tmp_path / name
        )
        assert code == 0, stderr
        assert "eval kdqn on CartPole-v1: 3 episodes" in stdout
    rows = _rows(tmp_path / "e1.csv")
    assert [(r["phase"], r["episode"], r["seed"]) for r in rows] == [
        ("eval", str(i), "5") for i in range(3)
    ]
    # greedy and seeded: reproducible
    assert (tmp_path / "e1.csv").read_text() == (tmp_path / "e2.csv").read_text()
    policy = load_policy(ckpt)
    obs = [0.01, -0.02, 0.03, 0.0]
    q = policy.q_values(obs)
    assert q.shape == (2,) and policy.act(obs) == int(q.argmax())
    assert policy.info["algo"] == "kdqn" and policy.info["env_id"] == "CartPole-v1"
    code, _, stderr = cli(
        "eval", "--checkpoint", ckpt, "--mode", "hard", "--csv", tmp_path / "e3.csv"
    )
    assert code == 2 and "does not fit the roundabout" in stderr


def test_no_planner_reaches_the_env_the_checkpoint_and_resume(cli, tmp_path):
    from kdqn_sumo.cli.evaluate import load_policy

    out = tmp_path / "run"
    code, _, err = cli(
        "train", "--algo", "dqn", "--mode", "normal", "--episodes", "2", "--no-planner",
        "--no-mpc", "--out", out,
    )  # fmt: skip
    assert code == 0, err
    assert json.loads((out / "config.json").read_text())["run"]["planner"] is False
    assert load_policy(out / "checkpoint.pt").info["env_kwargs"]["planner"] is False
    code, _, err = cli(
        "train", "--algo", "dqn", "--mode", "normal", "--episodes", "3", "--no-mpc",
        "--out", out, "--resume",
    )  # fmt: skip
    assert code == 2 and "planner=False" in err


def test_the_time_cost_reaches_training_the_checkpoint_eval_and_resume(cli, tmp_path):
    from kdqn_sumo.cli.evaluate import load_policy

    out = tmp_path / "run"
    code, _, err = cli(
        "train", "--algo", "dqn", "--mode", "normal", "--episodes", "2", "--no-mpc",
        "--time-cost", "0.5", "--out", out,
    )  # fmt: skip
    assert code == 0, err
    assert json.loads((out / "config.json").read_text())["run"]["time_cost"] == 0.5
    policy = load_policy(out / "checkpoint.pt")
    assert policy.info["env_kwargs"]["reward"].time_cost == 0.5
    code, _, err = cli(
        "train", "--algo", "dqn", "--mode", "normal", "--episodes", "3", "--no-mpc",
        "--out", out, "--resume",
    )  # fmt: skip
    assert code == 2 and "time_cost=0.5" in err
    code, _, err = cli(
        "train", "--algo", "dqn", "--episodes", "2", "--time-cost", "-1", "--out",
        tmp_path / "bad",
    )  # fmt: skip
    assert code == 2 and "--time-cost must be a finite number >= 0" in err
    assert not (tmp_path / "bad").exists()


def test_observe_lane_reaches_training_the_checkpoint_eval_and_resume(cli, tmp_path):
    from kdqn_sumo.cli.evaluate import load_policy

    out = tmp_path / "run"
    code, _, err = cli(
        "train", "--algo", "dqn", "--mode", "normal", "--episodes", "2", "--no-mpc",
        "--observe-lane", "--out", out,
    )  # fmt: skip
    assert code == 0, err
    assert json.loads((out / "config.json").read_text())["run"]["observe_lane"] is True
    policy = load_policy(out / "checkpoint.pt")
    assert policy.info["env_kwargs"]["observe_lane"] is True and policy.info["obs_dim"] == 39
    code, _, err = cli(
        "eval", "--checkpoint", out / "checkpoint.pt", "--episodes", "1", "--csv",
        tmp_path / "eval.csv",
    )  # fmt: skip
    assert code == 0, err
    code, _, err = cli(
        "train", "--algo", "dqn", "--mode", "normal", "--episodes", "3", "--no-mpc",
        "--out", out, "--resume",
    )  # fmt: skip
    assert code == 2 and "observe_lane=True" in err
    code, _, err = cli(
        "run", "--policy", out / "checkpoint.pt", "--episodes", "1", "--no-progress", "--csv",
        tmp_path / "run.csv",
    )  # fmt: skip
    assert code == 2 and "(observation 38," in err and "with --observe-lane" in err
