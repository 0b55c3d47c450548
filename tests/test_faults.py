"""Nothing lost: signals sent to real processes, faults injected into real runs.

* SIGINT and SIGTERM to ``train``, ``eval`` and ``run``: the current episode finishes, a whole
  checkpoint and CSV are written, the exit status is 128 + signum, and ``--resume`` gives the
  rows of an uninterrupted run.
* ``kill -9`` at random moments of a training run: what is on disk is always whole, and
  ``--resume`` continues to the rows of an uninterrupted run.
* Two ``train`` processes on one folder: the second is refused.
* Writes that fail half-way (a full disk at ``fsync``, a file system gone read-only at the
  rename), made to fail at the OS call inside the child process: the previous checkpoint and CSV
  stay whole, the error is one line, ``--resume`` recovers.
* SUMO failing in the middle of a training episode: the episode ends with its reason, training
  goes on, the CSV and the summary count it.

CartPole keeps the training runs fast; each child is a ``python`` process of its own.
"""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import libsumo
import pytest

from kdqn_sumo.learning.learner import load_checkpoint
from kdqn_sumo.world.metrics import CSV_COLUMNS

FAST = json.dumps(
    {
        "learning_starts": 30,
        "train_freq": 1,
        "gradient_steps": 1,
        "target_update_interval": 20,
        "buffer_size": 400,
        "eps_decay_steps": 300,
    }
)


def _train_argv(out: Path, episodes: int, *extra: str) -> list[str]:
    config = () if "--resume" in extra else ("--config", FAST)
    return [
        "train", "--algo", "dqn", "--env", "CartPole-v1", "--episodes", str(episodes),
        "--out", str(out), "--checkpoint-every", "2", *config, *extra,
    ]  # fmt: skip


# The child: the real command line, after an optional fault set up at the OS-call level.
_CHILD = """
import sys
{inject}
from kdqn_sumo.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _spawn(argv: list[str], inject: str = "") -> subprocess.Popen:
    code = _CHILD.format(inject=inject)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-c", code, *argv],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip


def _run(argv: list[str], inject: str = "", timeout: float = 120) -> tuple[int, str, str]:
    proc = _spawn(argv, inject)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def _rows(path: Path) -> list[dict[str, str]]:
    """The CSV's rows; asserts that it is whole (our header, every row complete, in order)."""
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        assert reader.fieldnames == list(CSV_COLUMNS)
    assert all(None not in r and None not in r.values() for r in rows)
    assert [int(r["episode"]) for r in rows] == list(range(len(rows)))
    return rows


def _wait_for(predicate, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not predicate():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout, "timed out"
        time.sleep(0.02)


def _checkpoint_rows(path: Path) -> int:
    try:
        return len(load_checkpoint(path)["rows"])
    except Exception:  # not there yet
        return 0


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted 40-episode training run: what every interrupted one must end up as."""
    out = tmp_path_factory.mktemp("reference") / "run"
    code, _, err = _run(_train_argv(out, 40))
    assert code == 0, err
    return out / "episodes.csv"


# --- signals ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "sig", [signal.SIGTERM, pytest.param(signal.SIGINT, marks=pytest.mark.slow)]
)
def test_train_stops_on_a_signal_with_a_whole_checkpoint_and_resumes_exactly(
    tmp_path: Path, reference: Path, sig: signal.Signals
) -> None:
    out = tmp_path / "run"
    proc = _spawn(_train_argv(out, 40))
    _wait_for(lambda: _checkpoint_rows(out / "checkpoint.pt") >= 2, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert f"interrupted by {sig.name}" in err and "Traceback" not in err
    done = _checkpoint_rows(out / "checkpoint.pt")
    assert 2 <= done < 40  # the episode under way was finished, then the run stopped
    assert len(_rows(out / "episodes.csv")) == done  # the CSV has what the checkpoint has
    code, _, err = _run(_train_argv(out, 40, "--resume"))
    assert code == 0, err
    assert (out / "episodes.csv").read_text() == reference.read_text()


def _cartpole_checkpoint(tmp_path: Path) -> Path:
    out = tmp_path / "trained"
    code, _, err = _run(_train_argv(out, 2))
    assert code == 0, err
    return out / "checkpoint.pt"


@pytest.mark.slow
def test_eval_stops_on_sigint_and_resume_gives_the_uninterrupted_rows(tmp_path: Path) -> None:
    ckpt = _cartpole_checkpoint(tmp_path)
    part, whole = tmp_path / "part.csv", tmp_path / "whole.csv"
    argv = ["eval", "--checkpoint", str(ckpt), "--seed", "3"]
    proc = _spawn([*argv, "--episodes", "100000", "--csv", str(part)])
    _wait_for(part.exists, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    done = len(_rows(part))
    assert done >= 1
    n = done + 3
    assert _run([*argv, "--episodes", str(n), "--csv", str(part), "--resume"])[0] == 0
    assert _run([*argv, "--episodes", str(n), "--csv", str(whole)])[0] == 0
    assert part.read_text() == whole.read_text()


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["random", "idle"])
def test_run_stops_on_sigterm_and_resume_gives_the_uninterrupted_rows(
    tmp_path: Path, policy: str
) -> None:
    """The roundabout (without the safety layer, for speed); ``random`` checks that its
    generator continues where the interrupted run left it."""
    part, whole = tmp_path / "part.csv", tmp_path / "whole.csv"
    argv = ["run", "--policy", policy, "--no-mpc", "--no-inspector", "--seed", "4", "--no-progress"]
    proc = _spawn([*argv, "--episodes", "1000", "--csv", str(part)])
    _wait_for(part.exists, proc, timeout=120)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    done = len(_rows(part))
    n = done + 2
    assert _run([*argv, "--episodes", str(n), "--csv", str(part), "--resume"])[0] == 0
    assert _run([*argv, "--episodes", str(n), "--csv", str(whole)])[0] == 0
    assert part.read_text() == whole.read_text()


# --- kill -9, two processes ---------------------------------------------------------------------


@pytest.mark.slow
def test_kill_9_at_random_moments_leaves_whole_files_and_resume_continues(
    tmp_path: Path, reference: Path
) -> None:
    out = tmp_path / "run"
    rng = random.Random(13)
    kills = 0
    for _ in range(4):
        resume = ("--resume",) if (out / "checkpoint.pt").exists() else ()
        proc = _spawn(_train_argv(out, 40, *resume))
        _wait_for(lambda: (out / "episodes.csv").exists(), proc)
        time.sleep(rng.uniform(0.0, 1.5))  # somewhere in an episode, or in a write
        if proc.poll() is not None:
            break
        proc.kill()
        proc.communicate()
        kills += 1
        if (out / "checkpoint.pt").exists():  # whole, or not there yet
            ckpt = load_checkpoint(out / "checkpoint.pt")
            assert [r["episode"] for r in ckpt["rows"]] == list(range(len(ckpt["rows"])))
        _rows(out / "episodes.csv")
        json.loads((out / "config.json").read_text())
    assert kills >= 2
    resume = ("--resume",) if (out / "checkpoint.pt").exists() else ()
    if not resume:  # killed before the first checkpoint: nothing to resume, start again
        for p in out.iterdir():
            p.unlink()
    code, _, err = _run(_train_argv(out, 40, *resume))
    assert code == 0, err
    assert (out / "episodes.csv").read_text() == reference.read_text()
    assert not list(out.glob(".*.tmp"))  # a killed write's temporary file is cleaned up


def test_a_folder_held_by_another_process_is_refused_and_left_alone(cli, tmp_path: Path) -> None:
    """The fast check of the lock (an open description of the folder, as another process
    holds it); the next test does it with two real processes."""
    from kdqn_sumo.io import exclusive_dir

    out = tmp_path / "run"
    out.mkdir()
    with exclusive_dir(out, "train"):
        code, _, err = cli(*_train_argv(out, 1))
    assert code == 2 and "is in use by another train process" in err
    assert list(out.iterdir()) == []
    assert cli(*_train_argv(out, 1))[0] == 0  # released: the folder is usable again


@pytest.mark.slow
def test_a_second_train_on_the_same_folder_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "run"
    first = _spawn(_train_argv(out, 100000))
    try:
        _wait_for(lambda: _checkpoint_rows(out / "checkpoint.pt") >= 2, first)
        for extra in ((), ("--resume",)):
            code, _, err = _run(_train_argv(out, 100000, *extra))
            assert code == 2
            assert err.strip().splitlines() == [
                f"kdqn-sumo train: error: {out} is in use by another train process; wait for it "
                "or use another folder"
            ]
        assert first.poll() is None  # the first one trains on, undisturbed
    finally:
        first.send_signal(signal.SIGTERM)
        first.communicate(timeout=60)
    assert first.returncode == 143
    rows = _rows(out / "episodes.csv")
    assert len(rows) == _checkpoint_rows(out / "checkpoint.pt")  # one run's rows, not two


# --- writes that fail half-way ------------------------------------------------------------------

# fsync of the n-th temporary checkpoint fails with ENOSPC: the data went to the page cache, the
# disk had no room for it.
_NO_SPACE = """
import errno, os
_fsync, _seen = os.fsync, [0]
def _full(fd):
    if ".checkpoint.pt." in os.readlink(f"/proc/self/fd/{fd}"):
        _seen[0] += 1
        if _seen[0] == 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    return _fsync(fd)
os.fsync = _full
"""

# The rename of the n-th CSV fails with EROFS: the file system went read-only mid-run.
_READ_ONLY = """
import errno, os
_replace, _seen = os.replace, [0]
def _ro(src, dst, *a, **k):
    if str(dst).endswith("episodes.csv"):
        _seen[0] += 1
        if _seen[0] == 3:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))
    return _replace(src, dst, *a, **k)
os.replace = _ro
"""


@pytest.mark.parametrize(
    ("inject", "target", "reason"),
    [
        (_NO_SPACE, "checkpoint.pt", "No space left on device"),
        pytest.param(_READ_ONLY, "episodes.csv", "Read-only file system", marks=pytest.mark.slow),
    ],
    ids=["checkpoint-no-space", "csv-read-only"],
)
def test_a_write_failing_half_way_keeps_the_previous_files_whole(
    tmp_path: Path, reference: Path, inject: str, target: str, reason: str
) -> None:
    out = tmp_path / "run"
    code, _, err = _run(_train_argv(out, 40), inject=inject)
    assert code == 2
    assert err.strip().splitlines()[-1] == (
        f"kdqn-sumo train: error: cannot write {out / target}: {reason}"
    )
    assert "Traceback" not in err
    rows = load_checkpoint(out / "checkpoint.pt")["rows"]  # the previous checkpoint, whole
    assert len(rows) == 2 and len(_rows(out / "episodes.csv")) in (2, 4)
    assert not list(out.glob(".*.tmp"))  # the failed temporary file is gone
    code, _, err = _run(_train_argv(out, 40, "--resume"))
    assert code == 0, err
    assert (out / "episodes.csv").read_text() == reference.read_text()


# --- SUMO failing mid-episode -------------------------------------------------------------------


def test_a_sumo_failure_mid_training_episode_is_recorded_and_training_goes_on(
    cli, tmp_path: Path, monkeypatch
) -> None:
    """libsumo raises in the 150th simulation step (inside the training run's second or third
    episode); that episode ends with ``end_reason`` ``sumo_error: ...``, the next ones run on a
    restarted simulation."""
    real, calls = libsumo.simulationStep, [0]

    def failing_step(*args):
        calls[0] += 1
        if calls[0] == 150:
            raise libsumo.TraCIException("injected failure")
        return real(*args)

    monkeypatch.setattr(libsumo, "simulationStep", failing_step)
    out = tmp_path / "run"
    code, stdout, stderr = cli(
        "train", "--algo", "dqn", "--no-mpc", "--no-inspector", "--episodes", "5",
        "--out", out, "--config", '{"learning_starts": 100000}',
    )  # fmt: skip
    assert code == 0, stderr
    assert calls[0] > 150  # the fault happened, and the simulation went on after it
    rows = _rows(out / "episodes.csv")
    failed = [r for r in rows if r["end_reason"].startswith("sumo_error")]
    assert len(rows) == 5 and len(failed) == 1
    assert "injected failure" in failed[0]["end_reason"] and failed[0]["truncated"] == "1"
    after = rows[rows.index(failed[0]) + 1 :]
    assert after and all(not r["end_reason"].startswith("sumo_error") for r in after)
    assert "1 episode(s) ended by a SUMO error" in stdout
