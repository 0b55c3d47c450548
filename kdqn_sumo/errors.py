"""Errors that the command line reports as one line with exit status 2."""

from __future__ import annotations


class UserError(Exception):
    """Bad input from the user: a missing or malformed file, an unknown name, a bad number.

    The CLI prints ``kdqn-sumo: error: <message>`` and exits with status 2, without a traceback.
    """


class SimulationError(RuntimeError):
    """SUMO failed during an episode (libsumo raised). The episode ends with a recorded reason."""
