"""Stopping a long command cleanly on SIGINT (Ctrl-C) and SIGTERM (cluster schedulers, Ray,
``kill``).

``train``, ``eval`` and ``run`` treat both alike: the first signal lets the current episode
finish, the command then writes a whole checkpoint and CSV and exits with the shell's status for
that signal (128 + signum: 130 for SIGINT, 143 for SIGTERM), so a scheduler's stop loses no
finished episode and ``--resume`` continues exactly. A second signal aborts at once
(:class:`Interrupted`); what is on disk is then the last whole write, since every write is atomic.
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
    test ``if stop: ...``. Outside the main thread (signals cannot be caught there) it installs
    nothing and never fires: the default behaviour stays.
    """

    def __init__(self, command: str, then: str) -> None:
        self.command = command  # for the message: "kdqn-sumo <command>: ..."
        self.then = then  # what happens after the episode, e.g. "saving a checkpoint"
        self.signum = 0

    def __bool__(self) -> bool:
        return self.signum != 0

    @property
    def status(self) -> int:
        """The exit status for the signal received (0 if none)."""
        return exit_status(self.signum) if self.signum else 0

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum else ""

    def _handler(self, signum: int, frame: Any) -> None:
        if self.signum:
            raise Interrupted(signum)
        self.signum = signum
        print(
            f"\nkdqn-sumo {self.command}: {signal.Signals(signum).name}: finishing this episode, "
            f"then {self.then} (send it again to abort at once)",
            file=sys.stderr,
        )

    @contextlib.contextmanager
    def installed(self) -> Iterator[GracefulStop]:
        old: dict[signal.Signals, Any] = {}
        if threading.current_thread() is threading.main_thread():  # only it may set handlers
            for s in STOP_SIGNALS:
                old[s] = signal.signal(s, self._handler)
        try:
            yield self
        finally:
            for s, h in old.items():
                signal.signal(s, h)
