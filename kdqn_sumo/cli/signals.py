"""Stopping a long command cleanly on SIGINT (Ctrl-C) and SIGTERM (cluster schedulers, Ray,
``kill``).

``train``, ``eval`` and ``run`` treat both alike: the first signal lets the current episode
finish, the command then writes a whole checkpoint and CSV and exits with the shell's status for
that signal (128 + signum: 130 for SIGINT, 143 for SIGTERM), so a scheduler's stop loses no
finished episode and ``--resume`` continues exactly. A second signal aborts at once
(:class:`Interrupted`); what is on disk is then the last whole write, since every write is atomic.

``study`` uses the same flag, polled by the threads that run its cells: the first signal stops
the cells (each child gets a SIGINT, so a training cell saves its checkpoint), and a second one
changes nothing (``abort_twice=False``), since the cells are already stopping.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)


def exit_status(signum: int) -> int:
    """The status a shell reports for a process ended by ``signum`` (130 for SIGINT)."""
    return 128 + int(signum)


class Interrupted(KeyboardInterrupt):
    """A second stop signal: abort now. A KeyboardInterrupt, so that ``finally`` blocks and
    code that already handles Ctrl-C behave as for Ctrl-C; ``signum`` gives the exit status."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


class GracefulStop:
    """A flag set by the first SIGINT or SIGTERM; checked by the caller between episodes.

    Use as ``with GracefulStop("train", "saving a checkpoint").installed() as stop: ...`` and
    test ``if stop: ...`` (or call ``stop()``, e.g. from another thread: the flag is a
    :class:`threading.Event`). Outside the main thread (signals cannot be caught there) it
    installs nothing and never fires: the default behaviour stays.

    ``then``: what happens after the episode, e.g. "saving a checkpoint"; or ``notice``: the
    whole message after the signal's name, for a command that stops otherwise (``study``).
    ``abort_twice``: a second signal raises :class:`Interrupted` (else it is ignored).
    """

    def __init__(
        self, command: str, then: str = "", *, notice: str = "", abort_twice: bool = True
    ) -> None:
        self.command = command  # for the message: "kdqn-sumo <command>: ..."
        self.notice = notice or (
            f"finishing this episode, then {then} (send it again to abort at once)"
        )
        self.abort_twice = abort_twice
        self.signum = 0
        self._event = threading.Event()

    def __bool__(self) -> bool:
        return self._event.is_set()

    def __call__(self) -> bool:
        return self._event.is_set()

    @property
    def status(self) -> int:
        """The exit status for the signal received (0 if none)."""
        return exit_status(self.signum) if self.signum else 0

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum else ""

    def _handler(self, signum: int, frame: Any) -> None:
        if self._event.is_set():
            if self.abort_twice:
                raise Interrupted(signum)
            return
        self.signum = signum
        self._event.set()
        print(
            f"\nkdqn-sumo {self.command}: {signal.Signals(signum).name}: {self.notice}",
            file=sys.stderr,
        )

    def install(self) -> None:
        """(Re)install the handlers (in the main thread only): ``ray.init`` puts a SIGTERM
        handler of its own in place (one that ends the driver at once), so ``study``'s Ray
        backend installs these again after it."""
        if threading.current_thread() is threading.main_thread():  # only it may set handlers
            for s in STOP_SIGNALS:
                signal.signal(s, self._handler)

    @contextlib.contextmanager
    def installed(self) -> Iterator[GracefulStop]:
        old: dict[signal.Signals, Any] = {}
        if threading.current_thread() is threading.main_thread():
            old = {s: signal.getsignal(s) for s in STOP_SIGNALS}
        self.install()
        try:
            yield self
        finally:
            for s, h in old.items():
                signal.signal(s, h)
