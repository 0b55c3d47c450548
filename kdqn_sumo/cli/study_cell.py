"""Running one cell of a study, the same on every backend: its commands in its own folder, each
in a fresh process (libsumo holds one simulation per process), with relative paths, so that its
files depend only on its flags.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from kdqn_sumo.cli.provenance import REPO_ROOT, code_version
from kdqn_sumo.cli.signals import exit_status
from kdqn_sumo.cli.study_spec import Cell

CELL_FILES = {
    "run": ("run.csv", "run.config.json"),
    "train": ("episodes.csv", "config.json", "eval.csv"),
}
LOG_NAME = "cell.log"
# A finished training cell's greedy policy, without the replay memory and optimizer state that
# only `train --resume` needs: small enough to commit beside the results (checkpoint.pt, ~10 MB
# with its replay memory, is not), so that later studies can evaluate the policy again.
POLICY_NAME = "policy.pt"
CHILD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
_INTERRUPTED = exit_status(signal.SIGINT)  # what an interrupted child returns (130)


@dataclass
class CellResult:
    id: str
    status: str  # "done" | "failed" | "pending" (interrupted)
    seconds: float
    commit: str
    error: str = ""
    files: dict[str, bytes] | None = None  # Ray: the cell's files, returned to the driver


def child_env() -> dict[str, str]:
    """The environment of a cell's commands: this process's, one thread per library, and the
    package of this process first on ``PYTHONPATH``, so that a cell runs the code whose commit
    :func:`code_version` records (an editable install elsewhere, e.g. the main checkout while
    the study runs from a worktree, would otherwise be imported instead)."""
    paths = [str(REPO_ROOT), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    return {**os.environ, **CHILD_ENV, "PYTHONPATH": os.pathsep.join(dict.fromkeys(paths))}


def execute_cell(
    cell: Cell,
    folder: Path,
    stop: Callable[[], bool],
    started: Callable[[subprocess.Popen], None] | None = None,
) -> CellResult:
    """Run ``cell``'s commands in ``folder``; ``stop()`` polled once a second interrupts it.

    An interrupted command gets one SIGINT (a training run then saves its checkpoint) and the
    cell stays ``pending``. A command that fails ends the cell ``failed`` with its last line.
    """
    t0 = time.monotonic()
    commit = code_version()
    resume = cell.kind == "train" and (folder / "checkpoint.pt").is_file()
    if cell.kind == "train" and not resume:  # a half-started run without its checkpoint
        for name in ("episodes.csv", "config.json", "validation.csv", "best.pt"):
            with contextlib.suppress(FileNotFoundError):
                (folder / name).unlink()
    env = child_env()
    with open(folder / LOG_NAME, "ab") as log:
        for argv in cell.commands(resume=resume):
            if stop():
                return CellResult(cell.id, "pending", time.monotonic() - t0, commit, "interrupted")
            log.write(("$ kdqn-sumo " + " ".join(argv) + "\n").encode())
            log.flush()
            proc = subprocess.Popen(
                [sys.executable, "-m", "kdqn_sumo.cli", *argv], cwd=folder, env=env,
                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.PIPE,
                start_new_session=True,  # a terminal's Ctrl-C reaches the study, which relays it
            )  # fmt: skip
            if started is not None:
                started(proc)
            stderr = _wait(proc, stop)
            log.write(stderr)
            if proc.returncode == 0:
                continue
            seconds = time.monotonic() - t0
            if proc.returncode in (_INTERRUPTED, -signal.SIGINT) and stop():
                return CellResult(cell.id, "pending", seconds, commit, "interrupted")
            return CellResult(cell.id, "failed", seconds, commit, _error_line(stderr, proc))
    if cell.kind == "train":
        export_policy(folder, cell.checkpoint)
    return CellResult(cell.id, "done", time.monotonic() - t0, commit)


def export_policy(folder: Path, checkpoint: str = "checkpoint.pt") -> Path | None:
    """Write ``folder/policy.pt`` from ``folder/checkpoint`` (the checkpoint the cell evaluates:
    ``checkpoint.pt``, or ``best.pt`` for a spec's ``select = "best"``) unless it is there (or
    there is no checkpoint to take it from, as for a cell finished on a machine since wiped)."""
    target, source = folder / POLICY_NAME, folder / checkpoint
    if target.is_file() or not source.is_file():
        return None
    from kdqn_sumo.learning.learner import export_policy as write

    write(source, target)
    return target


def _wait(proc: subprocess.Popen, stop: Callable[[], bool]) -> bytes:
    chunks: list[bytes] = []
    reader = threading.Thread(target=lambda: chunks.append(proc.stderr.read()), daemon=True)
    reader.start()
    signalled = False
    while True:
        try:
            proc.wait(timeout=1.0)
            break
        except subprocess.TimeoutExpired:
            if stop() and not signalled:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGINT)
                signalled = True
    reader.join()
    return b"".join(chunks)


def _error_line(stderr: bytes, proc: subprocess.Popen) -> str:
    lines = [ln.strip() for ln in stderr.decode(errors="replace").splitlines() if ln.strip()]
    lines = [ln for ln in lines if not ln.startswith(("Warning:", "Step #"))] or lines
    return lines[-1][:500] if lines else f"exit status {proc.returncode}"


def run_cell_in_scratch(
    cell: Cell, files_in: dict[str, bytes], stop: Callable[[], bool]
) -> CellResult:
    """Run a cell in a scratch folder seeded with ``files_in`` and return its files (Ray)."""
    with tempfile.TemporaryDirectory(prefix="kdqn_cell_") as tmp:
        folder = Path(tmp)
        for name, data in files_in.items():
            (folder / name).write_bytes(data)
        result = execute_cell(cell, folder, stop)
        result.files = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
        return result
