"""A study's folder: ``DIR/study.json`` (the spec and every cell's record, rewritten atomically
at each change), the cells adopted from other studies (``--reuse``) and the stale cells set
aside to be made again (``--remake-stale``).
"""

from __future__ import annotations

import fnmatch
import json
import os
import shutil
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from kdqn_sumo.cli.provenance import StaleCheck
from kdqn_sumo.cli.study_cell import CELL_FILES, CellResult
from kdqn_sumo.cli.study_spec import Cell, Spec, spec_from_dict
from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_write_text

STUDY_FORMAT = "kdqn_sumo.study/1"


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
    """What makes two cells the same run: the kind, the episode counts, the flags (in any
    order; the variant's name is only a label) and the checkpoint evaluated (``select``)."""
    flags = sorted((k, str(v)) for k, v in cell.flags.items())
    best = ["best"] if cell.select == "best" else []  # the keys of "last" cells as before
    return json.dumps([cell.kind, cell.episodes, cell.eval_episodes, flags, *best])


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
    stale = StaleCheck() if fresh else None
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
    code (:class:`~kdqn_sumo.cli.provenance.StaleCheck`), so that the study makes them again.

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
    stale = StaleCheck()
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
