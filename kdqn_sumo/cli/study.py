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
(:func:`kdqn_sumo.cli.provenance.behaviour_changes`) moves, folder and record, to
``DIR/<its commit>/`` (a study record of its own, which ``kdqn-sumo report`` reads), and runs
again (:func:`~kdqn_sumo.cli.study_state.set_aside_stale`).

This module is the command: its options, the two backends and the progress. The parts it puts
together: :mod:`~kdqn_sumo.cli.study_spec` (the spec and its cells),
:mod:`~kdqn_sumo.cli.study_cell` (running one cell), :mod:`~kdqn_sumo.cli.study_state`
(``study.json``, ``--reuse``, ``--remake-stale``), :mod:`~kdqn_sumo.cli.provenance` (commits and
staleness) and :mod:`~kdqn_sumo.cli.signals` (the stop on SIGINT / SIGTERM).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from kdqn_sumo.cli.provenance import REPO_ROOT, code_version
from kdqn_sumo.cli.signals import GracefulStop
from kdqn_sumo.cli.study_cell import (
    CellResult,
    child_env,
    execute_cell,
    export_policy,
    run_cell_in_scratch,
)
from kdqn_sumo.cli.study_spec import Cell, Spec, load_spec, spec_from_dict
from kdqn_sumo.cli.study_state import StudyState, reuse_finished, set_aside_stale
from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_write_bytes, ensure_writable_dir, exclusive_dir

STOP_POLL_S = 1.0  # [s] how often a Ray task asks the driver's stop flag (an RPC each time)


# ------------------------------------------------------------------------------------------------
# Backends


def run_local(
    state: StudyState, todo: list[Cell], workers: int, stop: GracefulStop, on_done: Callable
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
    stop: GracefulStop,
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
    # One driver per study folder: a second one would run the same cells at once, each
    # writing the same files. It is refused in one line (exit 2) while the first runs.
    with exclusive_dir(ensure_writable_dir(Path(out)), "study"):
        return _run_locked(
            spec, spec_path, Path(out), workers, backend, ray_address, progress, aggregate,
            reuse, remake_stale,
        )  # fmt: skip


def _run_locked(
    spec: Spec,
    spec_path: Path,
    out: Path,
    workers: int,
    backend: str,
    ray_address: str | None,
    progress: bool,
    aggregate: bool,
    reuse: list[Path] | None,
    remake_stale: Sequence[str],
) -> int:
    """:func:`run_study`'s work, with the study folder locked."""
    state = StudyState.open(out, spec)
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
            export_policy(state.cell_dir(cell.id), cell.checkpoint)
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

    stop = GracefulStop(
        "study",
        notice="stopping the cells (training cells save a checkpoint); finished cells are kept",
        abort_twice=False,  # the cells are stopping already
    )
    with bar, stop.installed():
        if backend == "ray":
            run_ray(state, todo, workers, ray_address, stop, on_done)
        else:
            run_local(state, todo, workers, stop, on_done)

    if stop:
        print(
            f"kdqn-sumo study: stopped; {sum(state.finished(c) for c in state.cells)}/{total} "
            f"cells finished; run the same command to resume",
            file=sys.stderr,
        )
        return stop.status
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


# What tests and scripts import from here, whose homes are the modules split out of this one.
__all__ = [
    "REPO_ROOT",
    "Cell",
    "CellResult",
    "Spec",
    "StudyState",
    "child_env",
    "code_version",
    "execute_cell",
    "export_policy",
    "load_spec",
    "reuse_finished",
    "run_cell_in_scratch",
    "run_study",
    "set_aside_stale",
    "spec_from_dict",
]
