"""Atomic file output: write to a temporary file beside the target, then rename.

A crash or a bad input never leaves a half-written CSV, checkpoint or table behind.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from kdqn_sumo.errors import UserError


def ensure_writable_dir(path: Path) -> Path:
    """Create ``path`` (and parents) if needed; a one-line UserError if that is impossible."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create directory {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK):
        raise UserError(f"directory {path} is not writable")
    _probe_write(path, path)
    return path


def _probe_write(directory: Path, target: Path) -> None:
    """Create and remove a temporary file in ``directory``: the one writability check that also
    holds for root (for whom ``os.access`` says yes everywhere) and on read-only file systems."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".probe.", dir=directory)
    except OSError as exc:
        raise UserError(f"cannot write {target}: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(tmp)


def check_writable_file(path: Path) -> Path:
    """Fail early (before any work) if ``path`` cannot be written later."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{path} is a directory, expected a file path")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        ensure_writable_dir(parent)
    if not os.access(parent, os.W_OK):
        raise UserError(f"cannot write {path}: directory {parent} is not writable")
    if path.exists() and not os.access(path, os.W_OK):
        raise UserError(f"cannot write {path}: file is not writable")
    _probe_write(parent, path)
    return path


def check_creatable_dir(path: Path) -> Path:
    """Fail early, creating nothing, if ``path`` cannot be (or become) a writable directory.

    Commands check their arguments with this before they build anything, so that a bad
    argument leaves no empty output folder behind; they create the folder when they first
    write into it (:func:`ensure_writable_dir`).
    """
    path = Path(path)
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        if probe == path:
            raise UserError(f"{path} is a file, expected a directory")
        raise UserError(f"cannot create directory {path}: {probe} is a file")
    if not os.access(probe, os.W_OK):
        raise UserError(f"cannot create or write directory {path}: {probe} is not writable")
    return path


@contextlib.contextmanager
def exclusive_dir(path: Path, what: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the directory ``path`` itself while the block runs.

    Two processes writing into one run folder would interleave their checkpoints and CSV rows;
    the second one is refused instead. The lock is on the directory's own file descriptor, so it
    leaves no lock file behind, and the kernel drops it when the holder dies (even by
    ``kill -9``): a stale lock never blocks a ``--resume``.
    """
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise UserError(
                    f"{path} is in use by another {what} process; wait for it or use another folder"
                ) from None
            raise UserError(f"cannot lock {path}: {exc.strerror or exc}") from None
        yield
    finally:
        os.close(fd)  # releases the lock


@contextlib.contextmanager
def atomic_open(path: Path, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open a temporary file next to ``path``; on success it replaces ``path`` atomically.

    A write that fails (a full disk, a folder made read-only, a file system error) removes the
    temporary file, leaves ``path`` as it was, and is reported as one line (a UserError).
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise UserError(f"cannot write {path}: {exc.strerror or exc}") from None
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file normal permissions
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise UserError(f"cannot write {path}: {exc.strerror or exc}") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: Path, text: str) -> None:
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    with atomic_open(path, "wb") as fh:
        fh.write(data)
