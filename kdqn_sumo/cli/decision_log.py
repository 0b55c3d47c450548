"""The per-decision log written beside SUMO's outputs: what SUMO's fcd file cannot say.

SUMO's fcd output (``<prefix>_fcd.xml``) holds every vehicle's position at every step, but not
what our controller did: where the action inspector replaced the policy's action and where the
MPC fell back to its PID. ``<prefix>_decisions.csv`` holds that, one row per decision, so that
``kdqn-sumo render`` can mark them along the ego's path.

The log is written by the runner from the ``info`` of ``reset`` and ``step`` (never by the
environment itself): :meth:`DecisionLog.for_episode` starts one when the environment announces an
output prefix (``info["output_prefix"]``, set when ``sumo_output_dir`` is on), and
:meth:`DecisionLog.write` writes it atomically when the episode ends.

Columns: ``decision`` (0, 1, ...), ``sumo_time_s`` (SUMO's clock at the start of the decision,
that of the fcd file), ``episode_time_s`` (the episode's clock), ``x_m``, ``y_m`` (the ego's
position when the decision was taken: SUMO's, its front bumper), ``action_chosen`` (the
policy's), ``action_applied`` (the executed one), ``inspector_override``, ``follow_idm`` (0/1),
``mpc_fallbacks``, ``mpc_solves`` (counts within the decision), ``reward``, ``end_reason`` (on the
last row only).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_write_text

COLUMNS: tuple[str, ...] = (
    "decision",
    "sumo_time_s",
    "episode_time_s",
    "x_m",
    "y_m",
    "action_chosen",
    "action_applied",
    "inspector_override",
    "follow_idm",
    "mpc_fallbacks",
    "mpc_solves",
    "reward",
    "end_reason",
)


def decision_log_path(output_prefix: Path | str) -> Path:
    """Where an episode's decision log lies, beside SUMO's ``<prefix>_<kind>.xml`` files."""
    return Path(f"{output_prefix}_decisions.csv")


@dataclass(frozen=True, slots=True)
class Decision:
    """One row of the log."""

    decision: int
    sumo_time_s: float  # [s]
    episode_time_s: float  # [s]
    x_m: float  # [m] (nan when the ego's position was unknown)
    y_m: float  # [m]
    action_chosen: int
    action_applied: int
    inspector_override: bool
    follow_idm: bool
    mpc_fallbacks: int
    mpc_solves: int
    reward: float
    end_reason: str


class DecisionLog:
    """Collects one episode's decisions from ``info`` and writes them as CSV."""

    def __init__(self, path: Path, reset_info: Mapping[str, Any]) -> None:
        self.path = Path(path)
        self.rows: list[dict[str, Any]] = []
        self._start = self._where(reset_info, episode_time_s=0.0)

    @classmethod
    def for_episode(cls, reset_info: Mapping[str, Any]) -> DecisionLog | None:
        """A log for the episode that ``reset`` just started, or None when the environment
        keeps no outputs (no ``output_prefix`` in its reset info)."""
        prefix = reset_info.get("output_prefix")
        if not prefix:
            return None
        return cls(decision_log_path(prefix), reset_info)

    @staticmethod
    def _where(info: Mapping[str, Any], episode_time_s: float) -> tuple[float, float, float, float]:
        xy = info.get("ego_xy") or (math.nan, math.nan)
        return (float(info.get("sumo_time_s", math.nan)), episode_time_s, *map(float, xy))

    def step(self, reward: float, info: Mapping[str, Any]) -> None:
        """Record the decision that ``step`` just executed."""
        sumo_t, ep_t, x, y = self._start
        chosen = int(info.get("action_chosen", -1))
        self.rows.append(
            {
                "decision": len(self.rows),
                "sumo_time_s": round(sumo_t, 3),
                "episode_time_s": round(ep_t, 3),
                "x_m": round(x, 3),
                "y_m": round(y, 3),
                "action_chosen": chosen,
                "action_applied": int(info.get("action_applied", chosen)),
                "inspector_override": int(bool(info.get("inspector_override", False))),
                "follow_idm": int(bool(info.get("follow_idm", False))),
                "mpc_fallbacks": int(info.get("mpc_fallbacks_step", 0)),
                "mpc_solves": int(info.get("mpc_solves_step", 0)),
                "reward": round(float(reward), 6),
                "end_reason": str(info.get("end_reason", "")),
            }
        )
        self._start = self._where(info, float(info.get("sim_time_s", math.nan)))

    def write(self) -> Path:
        """Write the log atomically (never a half-written file); returns its path."""
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(COLUMNS), lineterminator="\n")
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_text(self.path, buf.getvalue())
        return self.path


def read_decision_log(path: Path) -> list[Decision]:
    """The rows of a decision log.

    Raises:
        UserError: the file is missing, or not a decision log.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise UserError(f"cannot read decision log {path}: {exc.strerror or exc}") from None
    reader = csv.DictReader(io.StringIO(text))
    missing = set(COLUMNS) - set(reader.fieldnames or ())
    if missing:
        raise UserError(f"{path} is not a decision log (missing {', '.join(sorted(missing))})")
    out = []
    try:
        for r in reader:
            out.append(
                Decision(
                    decision=int(r["decision"]),
                    sumo_time_s=float(r["sumo_time_s"]),
                    episode_time_s=float(r["episode_time_s"]),
                    x_m=float(r["x_m"]),
                    y_m=float(r["y_m"]),
                    action_chosen=int(r["action_chosen"]),
                    action_applied=int(r["action_applied"]),
                    inspector_override=r["inspector_override"] == "1",
                    follow_idm=r["follow_idm"] == "1",
                    mpc_fallbacks=int(r["mpc_fallbacks"]),
                    mpc_solves=int(r["mpc_solves"]),
                    reward=float(r["reward"]),
                    end_reason=r["end_reason"],
                )
            )
    except (TypeError, ValueError) as exc:
        raise UserError(f"malformed decision log {path} (row {len(out) + 1}): {exc}") from None
    return out
