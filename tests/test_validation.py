"""``train --eval-every``: validation seeds, the unchanged training episodes, validation.csv,
best.pt, early stopping, resume, bad input; and a study cell evaluating best.pt."""

from __future__ import annotations

import csv
import json
import os
import signal
from pathlib import Path

import gymnasium as gym
import pytest
import torch

from kdqn_sumo.learning.learner import episode_seed, load_checkpoint
from kdqn_sumo.learning.validation import (
    VALIDATION_COLUMNS,
    first_draw,
    reserved_seeds,
    summarize,
    validation_seed,
)

# updates from the first episodes, so that the policy (and the validations) change
FAST = {
    "learning_starts": 30,
    "batch_size": 16,
    "target_update_interval": 20,
    "buffer_size": 400,
    "eps_decay_steps": 300,
}
TEST_ENV = "KdqnSumoValidationCartPole-v0"


class _Faults:
    steps = 0  # every step, validation episodes' included
    sigint_at: int | None = None
    crash_at: int | None = None
    validation_resets = 0
    sigint_in_validation: int | None = None  # SIGINT in the n-th validation episode (1-based)


class _FaultyCartPole(gym.Wrapper):
    """CartPole that sends itself SIGINT or crashes at a given step (validation steps count)."""

    def __init__(self) -> None:
        super().__init__(gym.make("CartPole-v1"))

    def reset(self, *, seed=None, options=None):
        if seed in {validation_seed(0, i) for i in range(3)}:
            _Faults.validation_resets += 1
            if _Faults.validation_resets == _Faults.sigint_in_validation:
                _Faults.sigint_at = _Faults.steps + 2
        return self.env.reset(seed=seed, options=options)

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
    _Faults.validation_resets, _Faults.sigint_in_validation = 0, None


def _train(cli, out: Path, *extra: str, algo: str = "dqn", episodes: int = 10, env=TEST_ENV):
    config = () if "--resume" in extra else ("--config", json.dumps(FAST))
    return cli(
        "train", "--algo", algo, "--env", env, "--episodes", str(episodes), "--out", out,
        *config, "--checkpoint-every", "3", *extra,
    )  # fmt: skip


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


# ------------------------------------------------------------------------------------------------
# Seeds and scores


def test_validation_seeds_are_disjoint_from_training_and_held_out_seeds() -> None:
    others = {
        episode_seed(s, e, held_out=h) for s in range(10) for e in range(10_000) for h in (0, 1)
    }
    assert reserved_seeds() == others
    seeds = [validation_seed(s, e) for s in range(10) for e in range(300)]
    assert not others & set(seeds)
    assert all(0 <= v < 2**31 for v in seeds)
    assert len(set(seeds)) == len(seeds)  # distinct validation episodes
    assert validation_seed(3, 17) == validation_seed(3, 17)  # a fixed set, the same each time


@pytest.mark.parametrize(("run_seed", "episode"), [(0, 1090), (2, 738), (7, 3974)])
def test_a_colliding_draw_is_drawn_again(run_seed: int, episode: int) -> None:
    """(s, e) whose first candidate is a training or held-out seed (found by scanning)."""
    first = first_draw(run_seed, episode)
    assert first in reserved_seeds()
    seed = validation_seed(run_seed, episode)
    assert seed != first and seed not in reserved_seeds()
    assert seed == first_draw(run_seed, episode, 1)  # the next draw, deterministically


def test_existing_seeds_are_unchanged() -> None:
    """The training and held-out seeds every committed result depends on (known values)."""
    assert [episode_seed(0, 0), episode_seed(1, 5)] == [821328062, 877555841]
    assert [episode_seed(0, 0, held_out=True), episode_seed(2, 99, held_out=True)] == [
        1683718082,
        1964301537,
    ]


def test_speed_score_counts_a_collided_episode_as_zero() -> None:
    rows = [
        {"reward": 2.0, "avg_speed_mps": 10.0, "collision": 0, "arrived": 1},
        {"reward": -4.0, "avg_speed_mps": 14.0, "collision": 1, "arrived": 0},
    ]
    speed = summarize(rows, "speed")
    assert speed["score"] == pytest.approx(5.0)  # (10 + 0) / 2, not (10 + 14) / 2
    assert speed["mean_speed_mps"] == pytest.approx(12.0)
    assert speed["collision_rate"] == 0.5 and speed["arrival_rate"] == 0.5
    assert summarize(rows, "reward")["score"] == pytest.approx(-1.0)


# ------------------------------------------------------------------------------------------------
# Training with validation


@pytest.mark.parametrize("algo", ["kdqn", "dqn", "ppo"])
def test_validation_leaves_the_training_episodes_unchanged(cli, tmp_path: Path, algo) -> None:
    extra = (
        ("--config", '{"n_steps": 32, "batch_size": 16, "n_epochs": 2}') if algo == "ppo" else ()
    )
    plain = _train(cli, tmp_path / "a", *extra, algo=algo, episodes=8)
    assert plain[0] == 0, plain[2]
    assert not (tmp_path / "a" / "validation.csv").exists()
    assert not (tmp_path / "a" / "best.pt").exists()
    code, stdout, err = _train(
        cli, tmp_path / "b", *extra, "--eval-every", "2", "--validation-episodes", "3",
        algo=algo, episodes=8,
    )  # fmt: skip
    assert code == 0, err
    a, b = (tmp_path / d for d in "ab")
    assert (a / "episodes.csv").read_text() == (b / "episodes.csv").read_text()
    sa, sb = (load_checkpoint(d / "checkpoint.pt")["agent"] for d in (a, b))
    net = "policy" if algo == "ppo" else "q_net"
    assert all(torch.equal(sa[net][k], sb[net][k]) for k in sa[net])
    assert torch.equal(sa["torch_rng"], sb["torch_rng"])
    if algo != "ppo":
        assert sa["rng"] == sb["rng"]  # the agent's numpy generator
    rows = _rows(b / "validation.csv")
    assert list(rows[0]) == list(VALIDATION_COLUMNS)
    assert [int(r["episode"]) for r in rows] == [2, 4, 6, 8]
    assert rows[0]["best"] == "1"
    assert "best validation reward" in stdout


@pytest.mark.parametrize(
    "stack",
    [
        ("--algo", "dqn", "--mode", "normal", "--no-mpc"),
        pytest.param(("--algo", "kdqn", "--mode", "hard"), marks=pytest.mark.slow),  # with MPC
    ],
)
def test_roundabout_training_episode_after_a_validation_is_unchanged(cli, tmp_path, stack) -> None:
    """The one env instance (libsumo: one simulation per process) is reset with validation
    seeds between training episodes: the next training episode is the one without them (no
    state of the env, the safety layer or the MPC carries over from a validation)."""
    argv = ("train", *stack, "--episodes", "3", "--config", json.dumps(FAST))
    assert cli(*argv, "--out", tmp_path / "a")[0] == 0
    code, _, err = cli(
        *argv, "--out", tmp_path / "b", "--eval-every", "1", "--validation-episodes", "1"
    )
    assert code == 0, err
    assert (tmp_path / "a" / "episodes.csv").read_text() == (
        tmp_path / "b" / "episodes.csv"
    ).read_text()
    rows = _rows(tmp_path / "b" / "validation.csv")
    assert [r["episode"] for r in rows] == ["1", "2", "3"]


def test_patience_stops_early_best_pt_is_the_best_and_eval_takes_it(cli, tmp_path) -> None:
    out = tmp_path / "run"
    code, stdout, err = _train(
        cli, out, "--eval-every", "1", "--validation-episodes", "2", "--patience", "2",
        episodes=40,
    )  # fmt: skip
    assert code == 0, err
    rows = _rows(out / "validation.csv")
    episodes = len(_rows(out / "episodes.csv"))
    assert episodes < 40 and "stopped early" in stdout
    assert [r["best"] for r in rows[-2:]] == ["0", "0"]  # two in a row without a new best
    scores = [float(r["score"]) for r in rows]
    best_i = max(i for i, r in enumerate(rows) if r["best"] == "1")
    assert scores[best_i] == max(scores)
    best = load_checkpoint(out / "best.pt")
    assert len(best["rows"]) == int(rows[best_i]["episode"])  # the agent of that validation
    assert best["validation"]["best_episode"] == int(rows[best_i]["episode"])
    # eval takes best.pt as it takes checkpoint.pt
    code, stdout, err = cli(
        "eval", "--checkpoint", out / "best.pt", "--episodes", "2", "--csv", tmp_path / "e.csv"
    )
    assert code == 0, err
    assert f"eval dqn on {TEST_ENV}: 2 episodes" in stdout
    # a run stopped early stays stopped when resumed
    code, stdout, err = _train(cli, out, "--eval-every", "1", "--validation-episodes", "2",
                               "--patience", "2", "--resume", episodes=40)  # fmt: skip
    assert code == 0, err
    assert len(_rows(out / "episodes.csv")) == episodes and _rows(out / "validation.csv") == rows


def test_min_steps_holds_the_patience_until_enough_training(cli, tmp_path) -> None:
    """With --min-steps N the same patience stops no earlier than N training steps: the run
    without it stops early; the run with it trains on past that point, its validations there
    equal the first run's (the same agent), and it stops at the first validation that has
    both the patience used up and N steps behind it."""
    flags = ("--eval-every", "1", "--validation-episodes", "2", "--patience", "2")
    code, _, err = _train(cli, tmp_path / "a", *flags, episodes=60)
    assert code == 0, err
    first = _rows(tmp_path / "a" / "validation.csv")
    stopped_at = int(first[-1]["steps"])
    assert len(_rows(tmp_path / "a" / "episodes.csv")) < 60  # stopped early without the floor
    floor = stopped_at + 200
    code, stdout, err = _train(cli, tmp_path / "b", *flags, "--min-steps", str(floor), episodes=60)
    assert code == 0, err
    rows = _rows(tmp_path / "b" / "validation.csv")
    assert rows[: len(first)] == first  # the same validations up to where the first run stopped
    assert len(rows) > len(first)
    steps = [int(r["steps"]) for r in rows]
    if len(_rows(tmp_path / "b" / "episodes.csv")) < 60:  # stopped early: only past the floor
        assert steps[-1] >= floor and "after at least" in stdout
        assert [r["best"] for r in rows[-2:]] == ["0", "0"]
    # every validation before the last had the patience unused or fewer than N steps behind it
    since = 0
    for r, s in zip(rows[:-1], steps[:-1], strict=True):
        since = 0 if r["best"] == "1" else since + 1
        assert since < 2 or s < floor


VALIDATE = ("--eval-every", "2", "--validation-episodes", "3", "--patience", "3")


@pytest.mark.parametrize(
    ("sigint_at", "in_validation", "validations_left"),
    [
        (70, None, None),  # in an early training episode
        (None, 4, 1),  # in the first episode of the second validation (after episode 4)
        (None, 6, 2),  # in the last episode of the second validation: it is finished
    ],
)
def test_ctrl_c_and_resume_continue_validations_and_patience(
    cli, tmp_path, sigint_at, in_validation, validations_left
) -> None:
    """Interrupted in a training episode or inside a validation, then resumed: the same
    episodes.csv, validation.csv, patience counter and best.pt as an uninterrupted run."""
    assert _train(cli, tmp_path / "a", *VALIDATE, episodes=14)[0] == 0
    _Faults.steps, _Faults.sigint_at, _Faults.validation_resets = 0, sigint_at, 0
    _Faults.sigint_in_validation = in_validation
    code, _, err = _train(cli, tmp_path / "b", *VALIDATE, episodes=14)
    _Faults.sigint_at = _Faults.sigint_in_validation = None
    assert code == 130, err
    assert 0 < len(_rows(tmp_path / "b" / "episodes.csv")) < 14
    if validations_left is not None:
        assert len(_rows(tmp_path / "b" / "validation.csv")) == validations_left
        assert len(_rows(tmp_path / "b" / "episodes.csv")) == 4
    code, _, err = _train(cli, tmp_path / "b", *VALIDATE, "--resume", episodes=14)
    assert code == 0, err
    _assert_same_run(tmp_path / "a", tmp_path / "b")


def test_crash_after_a_validation_resumes_exactly(cli, tmp_path) -> None:
    """A crash after the validation at episode 4 and before the checkpoint at 6: resumed from
    the checkpoint at 3, the validation at 4 runs again, with the same result."""
    assert _train(cli, tmp_path / "a", *VALIDATE, episodes=14)[0] == 0
    _Faults.steps = 0
    assert _train(cli, tmp_path / "probe", *VALIDATE, episodes=5)[0] == 0
    _Faults.steps, _Faults.crash_at = 0, _Faults.steps - 1  # in episode 5's last step
    with pytest.raises(RuntimeError, match="simulated crash"):
        _train(cli, tmp_path / "b", *VALIDATE, episodes=14)
    assert len(_rows(tmp_path / "b" / "validation.csv")) == 2  # the one after 4 is on disk
    assert len(load_checkpoint(tmp_path / "b" / "checkpoint.pt")["validation"]["rows"]) == 1
    _Faults.crash_at = None
    assert _train(cli, tmp_path / "b", *VALIDATE, "--resume", episodes=14)[0] == 0
    _assert_same_run(tmp_path / "a", tmp_path / "b")


def _assert_same_run(a: Path, b: Path) -> None:
    for name in ("episodes.csv", "validation.csv"):
        assert (a / name).read_text() == (b / name).read_text(), name
    va, vb = (load_checkpoint(d / "checkpoint.pt")["validation"] for d in (a, b))
    assert va == vb
    qa, qb = (load_checkpoint(d / "best.pt")["agent"]["q_net"] for d in (a, b))
    assert all(torch.equal(qa[k], qb[k]) for k in qa)


def test_resume_refuses_other_validation_flags(cli, tmp_path) -> None:
    out = tmp_path / "run"
    assert _train(cli, out, "--eval-every", "2", episodes=2)[0] == 0
    code, _, err = _train(cli, out, "--resume", episodes=4)
    assert code == 2 and "--eval-every 2" in err and "no --eval-every" in err
    code, _, err = _train(cli, out, "--eval-every", "2", "--patience", "1", "--resume", episodes=4)
    assert code == 2 and "--patience 0" in err and "--patience 1" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("--eval-every", "-1"), "must be >= 0"),
        (("--eval-every", "x"), "expected an integer"),
        (("--eval-every", "2", "--validation-episodes", "0"), "must be >= 1"),
        (("--eval-every", "2", "--patience", "-3"), "must be >= 0"),
        (("--eval-every", "2", "--select-by", "collisions"), "invalid choice"),
        (("--patience", "3"), "--patience: needs --eval-every"),
        (("--min-steps", "100"), "--min-steps: needs --eval-every"),
        (("--eval-every", "2", "--min-steps", "-1"), "must be >= 0"),
        (("--select-by", "speed"), "--select-by: needs --eval-every"),
        (("--validation-episodes", "5", "--eval-every", "0"), "--validation-episodes: needs"),
    ],
)
def test_bad_validation_flags_are_one_line_exit_2(cli, tmp_path, argv, message) -> None:
    code, _, err = cli("train", "--algo", "dqn", "--env", "CartPole-v1", *argv,
                       "--out", tmp_path / "run")  # fmt: skip
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------------------------------------
# Studies: select = "best"

STUDY = """kind = "train"
episodes = 6
eval_episodes = 2
select = "best"
[grid]
algo = ["dqn"]
env = ["CartPole-v1"]
seed = [0]
eval-every = [2]
validation-episodes = [2]
"""


@pytest.mark.slow  # two subprocesses that import torch: ~10 s alone, more on a busy machine
def test_a_study_cell_with_select_best_evaluates_best_pt(tmp_path, cli) -> None:
    from kdqn_sumo.cli.study_spec import load_spec

    spec = tmp_path / "spec.toml"
    spec.write_text(STUDY, encoding="utf-8")
    (cell,) = load_spec(spec).cells()
    train, evaluate = cell.commands()
    assert train[train.index("--eval-every") + 1] == "2"  # train flags pass through the grid
    assert evaluate[evaluate.index("--checkpoint") + 1] == "best.pt"
    last = load_spec(_write_text(tmp_path, STUDY.replace('select = "best"\n', ""))).cells()[0]
    assert last.commands()[1][last.commands()[1].index("--checkpoint") + 1] == "checkpoint.pt"
    out = tmp_path / "study"
    code, _, err = cli("study", spec, "--out", out, "--no-progress", "--workers", "1")
    assert code == 0, err
    folder = out / "cells" / cell.id
    assert (folder / "validation.csv").is_file() and (folder / "eval.csv").is_file()
    # policy.pt is best.pt's policy: evaluated again, it gives the cell's eval.csv
    best = load_checkpoint(folder / "best.pt")["agent"]["q_net"]
    policy = load_checkpoint(folder / "policy.pt")["agent"]["q_net"]
    assert all(torch.equal(best[k], policy[k]) for k in best)


def _write_text(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "other.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (STUDY.replace("eval-every = [2]\n", "").replace("validation-episodes = [2]\n", ""),
         '"best" needs eval-every >= 1'),
        (STUDY.replace('select = "best"', 'select = "newest"'), 'must be "last" or "best"'),
        (STUDY.replace("eval-every = [2]", "eval-every = [0]"), "--validation-episodes: needs"),
        ('kind = "run"\nepisodes = 2\nselect = "best"\n[grid]\nseed = [0]\n', "only for kind"),
    ],
)  # fmt: skip
def test_a_bad_select_is_one_line_naming_the_key(tmp_path, cli, text, message) -> None:
    spec = _write_text(tmp_path, text)
    code, _, err = cli("study", spec, "--out", tmp_path / "study")
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "study").exists()
