"""``kdqn-sumo study SPEC.toml --out DIR``: many runs as one command, resumable, in parallel.

A spec (TOML, INTERFACE.md "Studies") is a grid: every combination of its ``[grid]`` values,
crossed with its optional ``[[variant]]`` tables, is one *cell*. A cell is one ``kdqn-sumo run``
(``kind = "run"``: a fixed policy) or one ``kdqn-sumo train`` followed by a greedy ``kdqn-sumo
eval`` on held-out seeds (``kind = "train"``). Grid and variant keys are the flags of ``run`` /
``train`` (``no-inspector = true``), so anything a user can do by hand can be swept.

A cell is always the same command lines run in the cell's own folder with relative paths, in a
fresh process (libsumo holds one simulation per process): its files depend only on its flags,
never on the backend, the number of workers or the order in which cells ran.

Backends:

* ``local`` (default): ``--workers`` cells at once, each a child process.
* ``ray``: each cell is one Ray core task with one CPU, which runs the same child process in a
  scratch folder on its node and *returns* the cell's files to the driver, which writes them into
  ``DIR``; nothing relies on a shared file system. Ray core tasks rather than Ray Tune: a cell is
  a fixed command, not a trial to schedule or stop early, and the driver must own ``study.json``
  (resume, provenance) as it does locally; Tune would add its own experiment state beside ours.

``DIR/study.json`` records every cell (``id``, ``flags``, ``status``, ``seconds``, ``commit``,
``error``) and is rewritten atomically at each change. Re-running the same command skips finished
cells, resumes an interrupted training cell from its checkpoint and re-runs the rest. Ctrl-C or
SIGTERM stops the cells (a training cell saves a checkpoint first), keeps every finished cell and
exits 130 / 143. A failed cell is recorded with its error line and the others go on; the study
then exits 1 and names the failed cells. At the end the study is aggregated
(:mod:`kdqn_sumo.cli.aggregate`: ``summary.csv``, ``summary.md``, plots).

When the code changes what a cell computes, ``--remake-stale`` re-makes the cells it touches:
each finished cell made by code that behaves differently from the running one
(:func:`kdqn_sumo.cli.aggregate.behaviour_changes`) moves, folder and record, to
``DIR/<its commit>/`` (a study record of its own, which ``kdqn-sumo report`` reads), and runs
again (:func:`set_aside_stale`).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import fnmatch
import itertools
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_write_bytes, atomic_write_text, ensure_writable_dir

STUDY_FORMAT = "kdqn_sumo.study/1"
KINDS = ("run", "train")
TOP_KEYS = ("kind", "episodes", "eval_episodes", "name", "description", "grid", "variant")
# Flags a cell sets itself: a spec may not sweep them.
RESERVED = {
    "run": {"csv", "episodes", "no-progress", "sumo-output"},
    "train": {"out", "episodes", "resume"},
}
# Flags that take a path: made absolute (relative to where `study` is run), since a cell runs in
# its own folder. On a Ray cluster these files must be readable on every node.
PATH_FLAGS = {"net", "route-file", "config", "policy"}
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
CODE_PATHS = ("kdqn_sumo", "sumo_net", "scenarios", "pyproject.toml")  # what makes the results
# ... except the modules that only run, aggregate, time or draw cells: a change to them does not
# make a finished cell stale (git pathspecs). Each at its path now and at the one it had before
# the sub-packages, so that the commits of the cells' history that touched only those still do
# not count.
_NEUTRAL_MODULES = (
    *(f"cli/{m}" for m in ("study", "aggregate", "paired", "report", "bench", "render", "signals")),
    "world/drawing",
)
RESULT_NEUTRAL = (
    *(f":(exclude)kdqn_sumo/{m}.py" for m in _NEUTRAL_MODULES),
    *(f":(exclude)kdqn_sumo/{m.split('/')[1]}.py" for m in _NEUTRAL_MODULES),
    # the dispatcher (kdqn_sumo/cli.py before the sub-packages) hands argv to a command's own
    # add_arguments and main and has no option of its own: it can change no number
    ":(exclude)kdqn_sumo/cli/__init__.py",
    ":(exclude)kdqn_sumo/cli/__main__.py",
    ":(exclude)kdqn_sumo/cli.py",
    # the generator makes the committed networks, which are what the cells read: a change to it
    # that leaves them byte-identical changes no number
    ":(exclude)sumo_net/generate.py",
)
REPO_ROOT = Path(__file__).resolve().parents[2]  # kdqn_sumo/cli/study.py
_INTERRUPTED = 130  # what an interrupted child returns (kdqn-sumo's SIGINT status)
STOP_POLL_S = 1.0  # [s] how often a Ray task asks the driver's stop flag (an RPC each time)


# ------------------------------------------------------------------------------------------------
# The spec


@dataclass(frozen=True)
class Cell:
    """One cell of a study: its id, its kind and the flags of its command."""

    id: str
    kind: str  # "run" | "train"
    flags: dict[str, Any]  # grid and variant flags, in spec order (without the variant name)
    variant: str  # "" without [[variant]] tables
    episodes: int
    eval_episodes: int

    @property
    def seed(self) -> int:
        return int(self.flags.get("seed", 0))

    def record_flags(self) -> dict[str, Any]:
        """The flags as study.json records them (the variant name included)."""
        return {**self.flags, **({"variant": self.variant} if self.variant else {})}

    def commands(self, resume: bool = False) -> list[list[str]]:
        """The ``kdqn-sumo`` command lines of this cell, to run in its folder."""
        argv = _flags_argv(self.flags)
        if self.kind == "run":
            return [
                [
                    "run",
                    *argv,
                    "--episodes",
                    str(self.episodes),
                    "--csv",
                    "run.csv",
                    "--no-progress",
                ]
            ]
        train = ["train", *argv, "--episodes", str(self.episodes), "--out", "."]
        if resume:
            train = [*_without_learner_choice(train), "--resume"]
        evaluate = [
            "eval", "--checkpoint", "checkpoint.pt", "--episodes", str(self.eval_episodes),
            "--seed", str(self.seed), "--csv", "eval.csv",
        ]  # fmt: skip
        return [train, evaluate]


@dataclass(frozen=True)
class Spec:
    kind: str
    episodes: int
    eval_episodes: int
    grid: dict[str, list[Any]]
    variants: tuple[dict[str, Any], ...]
    raw: dict[str, Any] = field(repr=False)  # the parsed TOML, paths made absolute

    def cells(self) -> list[Cell]:
        keys = list(self.grid)
        variants = self.variants or ({"name": ""},)
        cells = []
        for values in itertools.product(*(self.grid[k] for k in keys)):
            for variant in variants:
                grid_flags = dict(zip(keys, values, strict=True))
                flags = {**grid_flags, **{k: v for k, v in variant.items() if k != "name"}}
                flags = {k: _fill(v, flags) for k, v in flags.items()}
                grid_flags = {k: flags[k] for k in grid_flags}
                name = str(variant["name"])
                cells.append(
                    Cell(_cell_id(grid_flags, name), self.kind, flags, name, self.episodes,
                         self.eval_episodes)
                )  # fmt: skip
        ids = [c.id for c in cells]
        if len(set(ids)) != len(ids):  # two values that read the same once made a file name
            cells = [
                Cell(f"{c.id}__{i:03d}", c.kind, c.flags, c.variant, c.episodes, c.eval_episodes)
                for i, c in enumerate(cells)
            ]
        return cells


_FIELD = re.compile(r"\{([A-Za-z0-9_-]+)\}")


def _fill(value: Any, flags: Mapping[str, Any]) -> Any:
    """A string flag with ``{name}`` fields filled in from the cell's other flags (e.g. a
    policy checkpoint per seed: ``cells/algo-kdqn__mode-normal__seed-{seed}__layer/...``)."""
    if not isinstance(value, str) or "{" not in value:
        return value

    def one(m: re.Match) -> str:
        key = m.group(1)
        if key not in flags or isinstance(flags[key], bool) or "{" in str(flags[key]):
            raise KeyError(key)
        return str(flags[key])

    return _FIELD.sub(one, value)


def _flags_argv(flags: Mapping[str, Any]) -> list[str]:
    argv: list[str] = []
    for key, value in flags.items():
        if value is True:
            argv.append(f"--{key}")
        elif value is not False:
            argv += [f"--{key}", str(value)]
    return argv


def _without_learner_choice(argv: list[str]) -> list[str]:
    """``train --resume`` takes the learner config from the checkpoint: drop --config/--preset."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in ("--config", "--preset"):
            skip = True
        else:
            out.append(a)
    return out


def _cell_id(flags: Mapping[str, Any], variant: str) -> str:
    parts = []
    for key, value in flags.items():
        if isinstance(value, bool):
            if value:
                parts.append(key)
            continue
        text = str(value)
        if key in PATH_FLAGS and os.sep in text:
            path = Path(text)  # a checkpoint is named by the training cell it comes from
            text = path.parent.name if path.stem in ("checkpoint", "policy") else path.stem
        parts.append(f"{key}-{text}")
    if variant:
        parts.append(variant)
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", "__".join(parts)) or "cell"


def load_spec(path: Path, cwd: Path | None = None) -> Spec:
    """Parse and validate a spec; every cell's command line is checked as its command would.

    Raises:
        UserError: one line naming the key (an unknown key, a bad value, an empty grid).
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise UserError(f"cannot read spec {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise UserError(f"{path}: not a text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML ({exc})") from None
    return spec_from_dict(raw, str(path), cwd or Path.cwd())


def spec_from_dict(raw: dict[str, Any], where: str = "spec", cwd: Path | None = None) -> Spec:
    def bad(key: str, message: str) -> UserError:
        return UserError(f"{where}: {key}: {message}")

    for key in raw:
        if key not in TOP_KEYS:
            raise bad(key, f"unknown key (expected one of: {', '.join(TOP_KEYS)})")
    kind = raw.get("kind")
    if kind not in KINDS:
        raise bad("kind", f'must be "run" or "train", got {kind!r}')
    episodes = _count(raw, "episodes", bad, required=True)
    if kind == "run" and "eval_episodes" in raw:
        raise bad("eval_episodes", 'only for kind = "train"')
    eval_episodes = _count(raw, "eval_episodes", bad, default=100) if kind == "train" else 0
    grid = raw.get("grid")
    if not isinstance(grid, dict) or not grid:
        raise bad("grid", "a non-empty table of flag = [values] is required")
    variants = raw.get("variant", [])
    if not isinstance(variants, list) or not all(isinstance(v, dict) for v in variants):
        raise bad("variant", "expected [[variant]] tables")

    cwd = cwd or Path.cwd()
    flag_dests = _flag_dests(kind)
    clean_grid: dict[str, list[Any]] = {}
    for key, values in grid.items():
        values = values if isinstance(values, list) else [values]
        if not values:
            raise bad(f"grid.{key}", "empty list: the grid would have no cell")
        clean_grid[key] = [_check_flag(kind, f"grid.{key}", key, v, flag_dests, bad, cwd)
                           for v in values]  # fmt: skip
    names: set[str] = set()
    clean_variants = []
    for i, variant in enumerate(variants):
        name = variant.get("name")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9._-]+", name):
            raise bad(
                f"variant[{i}].name", "a name of letters, digits, '.', '_' or '-' is required"
            )
        if name in names:
            raise bad(f"variant[{i}].name", f"{name!r} is used twice")
        names.add(name)
        clean = {"name": name}
        for key, value in variant.items():
            if key == "name":
                continue
            if key in clean_grid:
                raise bad(f"variant[{i}].{key}", "is also a grid key")
            clean[key] = _check_flag(kind, f"variant.{name}.{key}", key, value, flag_dests, bad,
                                     cwd)  # fmt: skip
        clean_variants.append(clean)
    if (
        kind == "train"
        and "algo" not in clean_grid
        and not all("algo" in v for v in clean_variants or [{}])
    ):
        raise bad("grid.algo", 'required for kind = "train"')

    normal = {k: v for k, v in raw.items() if k not in ("grid", "variant")} | {
        "grid": clean_grid,
        "variant": clean_variants,
    }
    spec = Spec(kind, episodes, eval_episodes, clean_grid, tuple(clean_variants), normal)
    try:
        cells = spec.cells()
    except KeyError as exc:
        raise bad(
            "grid", f"{{{exc.args[0]}}} in a flag's value names no other flag of the cell"
        ) from None
    for cell in cells:  # each command line as its command would parse it
        _check_cell(cell, where)
    return spec


def _count(raw, key, bad, required=False, default=0) -> int:
    if key not in raw:
        if required:
            raise bad(key, "required (a positive number of episodes)")
        return default
    value = raw[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise bad(key, f"must be a positive integer, got {value!r}")
    return value


def _check_flag(kind, where, key, value, dests, bad, cwd: Path) -> Any:
    if key in RESERVED[kind]:
        raise bad(where, f"is set by the study itself, not by a spec (kind = {kind!r})")
    if key not in dests:
        raise bad(where, f"not a flag of `kdqn-sumo {kind}`")
    if not isinstance(value, str | int | float | bool):
        raise bad(where, f"expected a string, number or boolean, got {value!r}")
    if dests[key] == "flag" and not isinstance(value, bool):
        raise bad(where, f"is an on/off flag: true or false, got {value!r}")
    if dests[key] != "flag" and isinstance(value, bool):
        raise bad(where, f"takes a value, got {value!r}")
    if key in PATH_FLAGS and isinstance(value, str):
        from kdqn_sumo.cli.run import NAMED_POLICIES

        named = key == "policy" and value in NAMED_POLICIES
        inline = key == "config" and value.lstrip().startswith("{")  # a JSON object, not a file
        if not (named or inline):
            value = str((cwd / value).resolve()) if not Path(value).is_absolute() else value
    return value


class _RaisingParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        raise UserError(message)


def _parser(kind: str) -> argparse.ArgumentParser:
    from kdqn_sumo.cli import run, train

    p = _RaisingParser(prog=f"kdqn-sumo {kind}", add_help=False)
    (run if kind == "run" else train).add_arguments(p)
    return p


def _flag_dests(kind: str) -> dict[str, str]:
    """{flag name without dashes: "flag" for on/off flags, else "value"}."""
    out = {}
    for action in _parser(kind)._actions:
        for opt in action.option_strings:
            if opt.startswith("--"):
                out[opt[2:]] = "flag" if action.nargs == 0 else "value"
    return out


def _check_cell(cell: Cell, where: str) -> None:
    from kdqn_sumo.cli import options, run, train

    argv = cell.commands()[0][1:]
    try:
        args = _parser(cell.kind).parse_args(argv)
        if cell.kind == "run":
            options.env_kwargs(args)
            run.check_policy(args.policy)
        else:
            train.resolve_run(args)
    except UserError as exc:
        raise UserError(f"{where}: cell {cell.id}: {exc}") from None


# ------------------------------------------------------------------------------------------------
# Running one cell (the same code on every backend)


@dataclass
class CellResult:
    id: str
    status: str  # "done" | "failed" | "pending" (interrupted)
    seconds: float
    commit: str
    error: str = ""
    files: dict[str, bytes] | None = None  # Ray: the cell's files, returned to the driver


def code_version() -> str:
    """The commit of the code that runs (``+dirty`` with uncommitted changes to it)."""
    try:
        head = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "rev-parse", "HEAD"],
            capture_output=True, text=True, check=True, timeout=10,
        ).stdout.strip()  # fmt: skip
        dirty = subprocess.run(
            ["git", "-C", str(REPO_ROOT), "status", "--porcelain", "--", *CODE_PATHS,
             *RESULT_NEUTRAL],
            capture_output=True, text=True, check=True, timeout=10,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        from kdqn_sumo import __version__

        return f"kdqn_sumo-{__version__}"
    return head + ("+dirty" if dirty else "")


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
        for name in ("episodes.csv", "config.json"):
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
        export_policy(folder)
    return CellResult(cell.id, "done", time.monotonic() - t0, commit)


def export_policy(folder: Path) -> Path | None:
    """Write ``folder/policy.pt`` from ``folder/checkpoint.pt`` unless it is there (or there is
    no checkpoint to take it from, as for a cell finished on a machine since wiped)."""
    target, source = folder / POLICY_NAME, folder / "checkpoint.pt"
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


# ------------------------------------------------------------------------------------------------
# The study: state, backends, progress


class StudyState:
    """``DIR/study.json``: the spec and every cell's record, rewritten atomically."""

    def __init__(self, out: Path, spec: Spec) -> None:
        self.out, self.spec = out, spec
        self.path = out / "study.json"
        self.cells = {c.id: c for c in spec.cells()}
        self.records: dict[str, dict[str, Any]] = {
            c.id: {"id": c.id, "flags": c.record_flags(), "status": "pending", "seconds": 0.0,
                   "commit": "", "error": ""}
            for c in spec.cells()
        }  # fmt: skip
        self._lock = threading.Lock()

    @classmethod
    def open(cls, out: Path, spec: Spec) -> StudyState:
        """The state of ``out``: new, or the one it holds if it is the same study.

        Raises:
            UserError: ``out`` holds another study, or files that are not a study.
        """
        state = cls(out, spec)
        if state.path.is_file():
            try:
                old = json.loads(state.path.read_text(encoding="utf-8"))
                same = old["spec"] == _jsonable(spec.raw)
            except (OSError, ValueError, KeyError, TypeError):
                raise UserError(f"{state.path} is not a readable study record") from None
            if not same:
                raise UserError(
                    f"{out} holds another study (its spec differs from this one); use another --out"
                )
            for rec in old["cells"]:
                if rec.get("id") in state.records:
                    state.records[rec["id"]].update(rec)
        elif out.exists() and any(out.iterdir()):
            raise UserError(f"{out} is not empty and holds no study.json; use another --out")
        return state

    def cell_dir(self, cell_id: str) -> Path:
        return self.out / "cells" / cell_id

    def finished(self, cell_id: str) -> bool:
        rec, cell = self.records[cell_id], self.cells[cell_id]
        folder = self.cell_dir(cell_id)
        return rec["status"] == "done" and all(
            (folder / n).is_file() for n in CELL_FILES[cell.kind]
        )

    def update(self, result: CellResult) -> None:
        with self._lock:
            self.records[result.id].update(
                status=result.status, seconds=round(result.seconds, 2), commit=result.commit,
                error=result.error,
            )  # fmt: skip
            self.save()

    def save(self) -> None:
        payload = {
            "format": STUDY_FORMAT,
            "spec": _jsonable(self.spec.raw),
            "cells": list(self.records.values()),
        }
        atomic_write_text(self.path, json.dumps(payload, indent=1) + "\n")


def _run_key(cell: Cell) -> str:
    """What makes two cells the same run: the kind, the episode counts and the flags (in any
    order; the variant's name is only a label)."""
    flags = sorted((k, str(v)) for k, v in cell.flags.items())
    return json.dumps([cell.kind, cell.episodes, cell.eval_episodes, flags])


def reuse_finished(state: StudyState, sources: list[Path], fresh: Sequence[str] = ()) -> list[str]:
    """Adopt the finished cells of other studies that ran the same commands as unfinished cells
    of this one (:func:`_run_key`; e.g. the ablation's ``full`` is the comparison's K-DQN with
    the layer): the folder is copied and the record keeps the source's commit and seconds, with
    ``reused_from`` (the source cell, relative to this study). A cell of this study whose id
    matches a pattern of ``fresh`` adopts only a cell made by code that behaves as the running
    code does (see :func:`set_aside_stale`). Returns the cell ids adopted.

    Raises:
        UserError: a source is not a readable study folder.
    """
    stale = _StaleCheck() if fresh else None
    wanted = {_run_key(c): c for c in state.cells.values() if not state.finished(c.id)}
    adopted: list[str] = []
    for src in sources:
        src = Path(src)
        try:
            old = json.loads((src / "study.json").read_text(encoding="utf-8"))
            cells = spec_from_dict(old["spec"], f"--reuse {src}").cells()
            records = {r["id"]: r for r in old["cells"]}
        except (OSError, ValueError, KeyError, TypeError):
            raise UserError(f"--reuse {src}: not a readable study folder (no study.json)") from None
        for c in cells:
            mine, rec = wanted.get(_run_key(c)), records.get(c.id, {})
            folder = src / "cells" / c.id
            if mine is None or rec.get("status") != "done":
                continue
            if not all((folder / n).is_file() for n in CELL_FILES[c.kind]):
                continue
            if stale is not None and _matches(mine.id, fresh) and stale(rec.get("commit", "")):
                continue
            dest = state.cell_dir(mine.id)
            tmp = dest.with_name(f".{dest.name}.reusing")
            shutil.rmtree(tmp, ignore_errors=True)
            shutil.copytree(folder, tmp)
            shutil.rmtree(dest, ignore_errors=True)  # an interrupted attempt of its own
            tmp.rename(dest)
            state.records[mine.id].update(
                status="done", seconds=rec.get("seconds", 0.0), commit=rec.get("commit", ""),
                error="", reused_from=os.path.relpath(folder, state.out),
            )  # fmt: skip
            del wanted[_run_key(c)]
            adopted.append(mine.id)
    state.save()
    return adopted


class _StaleCheck:
    """Whether a cell made at a commit may compute other numbers than the running code does:
    a commit with behaviour changes since it (:func:`~kdqn_sumo.cli.aggregate.behaviour_changes`),
    uncommitted code (``+dirty``) or none recorded. Asks git once per commit."""

    def __init__(self) -> None:
        self.here = code_version()
        self._known: dict[str, bool] = {}

    def __call__(self, commit: str) -> bool:
        if commit == self.here:
            return False
        if not commit or commit.endswith("+dirty") or commit.startswith("kdqn_sumo-"):
            return True
        if commit not in self._known:
            from kdqn_sumo.cli.aggregate import behaviour_changes

            try:
                self._known[commit] = bool(behaviour_changes(commit))
            except (OSError, subprocess.SubprocessError) as exc:
                raise UserError(
                    f"cannot tell whether the cells made at {commit[:12]} are stale: git: {exc}"
                ) from None
        return self._known[commit]


def _matches(cell_id: str, patterns: Sequence[str]) -> bool:
    return any(fnmatch.fnmatchcase(cell_id, p) for p in patterns)


def archive_name(commit: str) -> str:
    """The folder, inside a study's, that keeps the cells set aside from ``commit``."""
    if not commit:
        return "unknown-commit"
    short = commit.split("+")[0][:7]
    return short + ("-dirty" if commit.endswith("+dirty") else "")


def set_aside_stale(state: StudyState, patterns: Sequence[str]) -> list[tuple[str, Path]]:
    """Set aside the finished cells whose id matches one of ``patterns`` (shell-style, e.g.
    ``*__layer``) and that were made by code that may compute other numbers than the running
    code (:class:`_StaleCheck`), so that the study makes them again.

    Each cell's folder moves to ``OUT/<commit>/cells/<id>`` (:func:`archive_name`) and its record
    to ``OUT/<commit>/study.json``, a study record of the same spec in which only the cells set
    aside are finished: ``kdqn-sumo report OUT/<commit>`` aggregates them. Here the cell becomes
    pending. Every move is a rename, recorded before it is made, so an interruption leaves each
    cell either here or there, never lost. Returns (cell id, where it went) of every cell.

    Raises:
        UserError: git cannot tell, or an archive already holds one of these cells (checked
            before anything moves).
    """
    if not patterns:
        return []
    stale = _StaleCheck()
    chosen = [
        (cid, state.records[cid]["commit"])
        for cid in state.cells
        if _matches(cid, patterns) and state.finished(cid) and stale(state.records[cid]["commit"])
    ]
    for cid, commit in chosen:
        there = state.out / archive_name(commit) / "cells" / cid
        if there.exists():
            raise UserError(
                f"{there} already exists: cell {cid} was set aside from {commit[:12]} before; "
                f"move one of the two away first"
            )
    archives: dict[str, StudyState] = {}
    moved = []
    for cid, commit in chosen:
        name = archive_name(commit)
        if name not in archives:
            archives[name] = StudyState.open(state.out / name, state.spec)
            archives[name].out.mkdir(exist_ok=True)
        archive = archives[name]
        archive.records[cid] = dict(state.records[cid])
        archive.save()
        dest = archive.cell_dir(cid)
        dest.parent.mkdir(parents=True, exist_ok=True)
        state.cell_dir(cid).rename(dest)
        state.records[cid].update(status="pending", seconds=0.0, commit="", error="")
        state.records[cid].pop("reused_from", None)
        state.save()
        moved.append((cid, dest))
    return moved


def _jsonable(obj: Any) -> Any:
    return json.loads(json.dumps(obj, default=str))


class _Stop:
    """Set by SIGINT / SIGTERM; remembers which, for the exit status."""

    def __init__(self) -> None:
        self.signum = 0
        self.event = threading.Event()

    def __call__(self) -> bool:
        return self.event.is_set()

    def _handler(self, signum: int, frame: Any) -> None:
        if not self.event.is_set():
            print(
                f"\nkdqn-sumo study: {signal.Signals(signum).name}: stopping the cells "
                "(training cells save a checkpoint); finished cells are kept",
                file=sys.stderr,
            )
        self.signum = self.signum or signum
        self.event.set()

    def install(self) -> None:
        """(Re)install the handlers: ``ray.init`` puts a SIGTERM handler of its own in place
        (one that ends the driver at once), so the Ray backend installs these again after it."""
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self._handler)

    @contextlib.contextmanager
    def installed(self) -> Iterator[None]:
        old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        self.install()
        try:
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)


def run_local(
    state: StudyState, todo: list[Cell], workers: int, stop: _Stop, on_done: Callable
) -> None:
    def one(cell: Cell) -> CellResult:
        if stop():
            return CellResult(cell.id, "pending", 0.0, "", "interrupted")
        folder = ensure_writable_dir(state.cell_dir(cell.id))
        on_done(None, cell.id)  # running
        return execute_cell(cell, folder, stop)

    with concurrent.futures.ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(one, c): c for c in todo}
        for fut in _as_completed(futures):
            on_done(fut.result(), futures[fut].id)


def _as_completed(futures) -> Iterator[concurrent.futures.Future]:
    """``as_completed`` that wakes up every second, so that signal handlers run promptly."""
    pending = set(futures)
    while pending:
        done, pending = concurrent.futures.wait(
            pending, timeout=1.0, return_when=concurrent.futures.FIRST_COMPLETED
        )
        yield from done


def run_ray(
    state: StudyState,
    todo: list[Cell],
    workers: int,
    address: str | None,
    stop: _Stop,
    on_done: Callable,
) -> None:
    try:
        import ray
    except ImportError:
        raise UserError("--backend ray needs Ray: pip install -e '.[ray]'") from None

    started_here = not ray.is_initialized()
    if started_here:
        try:
            if address:
                ray.init(address=address, log_to_driver=False, include_dashboard=False)
            else:
                ray.init(num_cpus=workers, log_to_driver=False, include_dashboard=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise UserError(f"cannot start or reach Ray ({address or 'local'}): {exc}") from None
        stop.install()  # ray.init replaced the SIGTERM handler with its own
    try:
        flag = ray.remote(num_cpus=0)(_StopFlag).remote()
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_cell)
        refs = {}
        for cell in todo:
            folder = state.cell_dir(cell.id)
            files = (
                {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
                if folder.is_dir()
                else {}
            )
            refs[task.remote(cell, files, flag)] = cell
        pending = list(refs)
        told = False
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=1.0)
            if stop() and not told:
                ray.get(flag.set.remote())  # running tasks stop their cell (and checkpoint)
                for ref in pending:  # tasks not started yet are not started at all
                    ray.cancel(ref, force=False)
                told = True
            for ref in ready:
                cell = refs[ref]
                try:
                    result = ray.get(ref)
                except ray.exceptions.TaskCancelledError:
                    result = CellResult(cell.id, "pending", 0.0, "", "interrupted")
                except ray.exceptions.RayError as exc:
                    msg = str(exc).strip().splitlines()
                    result = CellResult(
                        cell.id, "failed", 0.0, "", f"ray: {msg[-1] if msg else exc}"
                    )
                if result.files:
                    _write_cell_files(state.cell_dir(cell.id), result.files)
                result.files = None
                on_done(result, cell.id)
    finally:
        if started_here:
            ray.shutdown()


class _StopFlag:
    """A Ray actor the driver sets to stop the running tasks (no shared file system needed)."""

    def __init__(self) -> None:
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set


def _ray_cell(cell: Cell, files: dict[str, bytes], flag: Any) -> CellResult:
    import ray

    last = [0.0, False]

    def stop() -> bool:  # ask the driver's flag at most every STOP_POLL_S
        now = time.monotonic()
        if not last[1] and now - last[0] >= STOP_POLL_S:
            last[0], last[1] = now, bool(ray.get(flag.is_set.remote()))
        return last[1]

    return run_cell_in_scratch(cell, files, stop)


def _write_cell_files(folder: Path, files: dict[str, bytes]) -> None:
    ensure_writable_dir(folder)
    for name, data in files.items():
        atomic_write_bytes(folder / name, data)


# ------------------------------------------------------------------------------------------------
# Command line


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", type=Path, help="the study's TOML spec")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="the study's folder")
    p.add_argument(
        "--workers", type=int, default=None,
        help="cells at once (default: the number of cores; ray: CPUs of a local instance)",
    )  # fmt: skip
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--ray-address", default=None, metavar="ADDR", help="join this Ray cluster")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--reuse", type=Path, action="append", default=[], metavar="STUDY",
        help="adopt the finished cells of this study that ran the same commands (repeatable)",
    )  # fmt: skip
    p.add_argument(
        "--remake-stale", action="append", nargs="?", const="*", default=[], metavar="GLOB",
        help="make again the finished cells (those whose id matches GLOB, default all) that "
        "older code made and the code has changed for since; their folders and records move to "
        "DIR/<commit>/ (repeatable)",
    )  # fmt: skip


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def run_study(
    spec_path: Path,
    out: Path,
    workers: int | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    aggregate: bool = True,
    reuse: list[Path] | None = None,
    remake_stale: Sequence[str] = (),
) -> int:
    """Run every unfinished cell of the study; the exit status of ``kdqn-sumo study``.
    ``aggregate=False`` skips the summary at the end (``bench study`` times the cells alone);
    ``reuse``: studies whose finished cells are adopted where they ran the same commands
    (:func:`reuse_finished`); ``remake_stale``: id patterns of the cells to make again where
    older code made them (:func:`set_aside_stale`)."""
    spec = load_spec(spec_path)
    workers = _cores() if workers is None else workers
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    if ray_address and backend != "ray":
        raise UserError("--ray-address needs --backend ray")
    state = StudyState.open(Path(out), spec)
    ensure_writable_dir(state.out)
    spec_copy = state.out / "study.toml"
    if not spec_copy.exists():
        atomic_write_bytes(spec_copy, Path(spec_path).read_bytes())
    state.save()
    for cell_id, dest in set_aside_stale(state, remake_stale):
        print(f"stale   {cell_id}  set aside in {dest.relative_to(state.out)}")
    for cell_id in reuse_finished(state, list(reuse or []), remake_stale):
        print(f"reused  {cell_id}  from {state.records[cell_id]['reused_from']}")

    todo = [c for c in state.cells.values() if not state.finished(c.id)]
    for cell in state.cells.values():  # cells finished by a version that kept no policy.pt
        if cell.kind == "train" and state.finished(cell.id):
            export_policy(state.cell_dir(cell.id))
    total = len(state.cells)
    print(
        f"study {state.out}: {total} cells, {total - len(todo)} finished, {len(todo)} to run "
        f"({backend}, {workers} worker{'s' if workers > 1 else ''})"
    )
    from tqdm import tqdm

    bar = tqdm(total=total, initial=total - len(todo), unit="cell", desc="cells",
               disable=not progress or None, dynamic_ncols=True)  # fmt: skip
    running: set[str] = set()
    failed: list[str] = []
    lock = threading.Lock()

    def on_done(result: CellResult | None, cell_id: str) -> None:
        with lock:
            if result is None:
                running.add(cell_id)
            else:
                running.discard(cell_id)
                state.update(result)
                if result.status == "done":
                    bar.update(1)
                elif result.status == "failed":
                    failed.append(cell_id)
                if result.status != "pending" or result.seconds > 0:
                    tqdm.write(_cell_line(state, result))
            bar.set_postfix(running=len(running), failed=len(failed), refresh=True)

    stop = _Stop()
    with bar, stop.installed():
        if backend == "ray":
            run_ray(state, todo, workers, ray_address, stop, on_done)
        else:
            run_local(state, todo, workers, stop, on_done)

    if stop.signum:
        print(
            f"kdqn-sumo study: stopped; {sum(state.finished(c) for c in state.cells)}/{total} "
            f"cells finished; run the same command to resume",
            file=sys.stderr,
        )
        return 128 + stop.signum
    if aggregate:
        from kdqn_sumo.cli.aggregate import aggregate_study

        written = aggregate_study(state.out)
        print(f"wrote {', '.join(str(p) for p in written)}")
    if failed:
        errors = "; ".join(f"{c} ({state.records[c]['error']})" for c in failed)
        print(f"kdqn-sumo study: {len(failed)} cell(s) failed: {errors}", file=sys.stderr)
        return 1
    return 0


def _cell_line(state: StudyState, result: CellResult) -> str:
    line = f"{result.status:<7} {result.id}  {result.seconds:.1f} s"
    if result.status == "done":
        from kdqn_sumo.cli.aggregate import cell_metrics

        m = cell_metrics(state.cell_dir(result.id), state.cells[result.id].kind)
        line += (
            f"  collisions {m['eval_collision_rate']:.1f} %  arrivals "
            f"{m['eval_arrival_rate']:.1f} %  speed {m['eval_speed_mps']:.2f} m/s"
        )
    elif result.error:
        line += f"  {result.error}"
    return line


def main(args: argparse.Namespace) -> int:
    return run_study(
        args.spec, args.out, args.workers, args.backend, args.ray_address, not args.no_progress,
        reuse=args.reuse, remake_stale=args.remake_stale,
    )  # fmt: skip


__all__ = ["Cell", "Spec", "load_spec", "run_study", "execute_cell", "code_version"]
