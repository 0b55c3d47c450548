"""Provenance: which code made a result, and whether the running code would make it again.

A cell, a capacity run or a check records :func:`code_version` (the commit, ``+dirty`` with
uncommitted changes to the code that makes results). A result made at another commit is *stale*
when a commit since then touches that code (:data:`CODE_PATHS`, less the :data:`RESULT_NEUTRAL`
modules that only run, aggregate, time or draw) and does not declare itself behaviour-neutral
with the commit-message trailer ``Behaviour: unchanged`` (:func:`behaviour_changes`).
``kdqn-sumo report`` warns about stale cells (:func:`stale_warnings`); ``kdqn-sumo study
--remake-stale`` and ``--reuse`` ask :class:`StaleCheck`.

A leaf module: it imports no command module.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

from kdqn_sumo.errors import UserError

CODE_PATHS = ("kdqn_sumo", "sumo_net", "scenarios", "pyproject.toml")  # what makes the results
# ... except the modules that only run, aggregate, time or draw cells: a change to them does not
# make a finished cell stale (git pathspecs). Each at its path now and at the one it had before
# the sub-packages, so that the commits of the cells' history that touched only those still do
# not count. The modules split out of them since (the study runner's parts, this one, the
# tables and figures that report and aggregate share) count at their paths only.
_NEUTRAL_MODULES = (
    *(f"cli/{m}" for m in ("study", "aggregate", "paired", "report", "bench", "render", "signals")),
    "world/drawing",
)
_SPLIT_NEUTRAL_MODULES = (
    *(f"cli/{m}" for m in ("study_spec", "study_cell", "study_state", "provenance", "tables",
                           "plotting")),
)  # fmt: skip
RESULT_NEUTRAL = (
    *(f":(exclude)kdqn_sumo/{m}.py" for m in _NEUTRAL_MODULES),
    *(f":(exclude)kdqn_sumo/{m.split('/')[1]}.py" for m in _NEUTRAL_MODULES),
    *(f":(exclude)kdqn_sumo/{m}.py" for m in _SPLIT_NEUTRAL_MODULES),
    # the dispatcher (kdqn_sumo/cli.py before the sub-packages) hands argv to a command's own
    # add_arguments and main and has no option of its own: it can change no number
    ":(exclude)kdqn_sumo/cli/__init__.py",
    ":(exclude)kdqn_sumo/cli/__main__.py",
    ":(exclude)kdqn_sumo/cli.py",
    # the generator makes the committed networks, which are what the cells read: a change to it
    # that leaves them byte-identical changes no number
    ":(exclude)sumo_net/generate.py",
)
REPO_ROOT = Path(__file__).resolve().parents[2]  # kdqn_sumo/cli/provenance.py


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


NEUTRAL_TRAILER = "Behaviour"  # `Behaviour: unchanged` in a commit message: see below
NEUTRAL_VALUE = "unchanged"


def behaviour_changes(commit: str, repo: Path | None = None) -> list[str]:
    """The commits between ``commit`` and HEAD that may change a cell's numbers.

    A commit counts if it touches the code that makes the results (:data:`CODE_PATHS` less
    ``RESULT_NEUTRAL``) and does not declare itself behaviour-neutral with the trailer
    ``Behaviour: unchanged`` (a refactor, a file move: made only after the fixed-seed CSVs were
    checked byte-identical, and the message says how). When ``commit`` is not an ancestor of HEAD
    the two trees are compared instead: ``["<commit>..HEAD"]`` if they differ. Raises
    ``subprocess.SubprocessError`` / ``OSError`` if git cannot answer.
    """

    def git(*argv: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            ["git", "-C", str(repo or REPO_ROOT), *argv],
            capture_output=True, text=True, timeout=10,
        )  # fmt: skip

    paths = ("--", *CODE_PATHS, *RESULT_NEUTRAL)
    if git("merge-base", "--is-ancestor", commit, "HEAD").returncode != 0:
        differ = git("diff", "--quiet", commit, "HEAD", *paths).returncode != 0
        return [f"{commit}..HEAD"] if differ else []
    fmt = f"--format=%H %(trailers:key={NEUTRAL_TRAILER},valueonly,separator=%x2C)"
    log = git("log", fmt, f"{commit}..HEAD", *paths)
    if log.returncode != 0:
        raise subprocess.SubprocessError(log.stderr.strip())
    out = []
    for line in log.stdout.splitlines():
        sha, _, value = line.partition(" ")
        if sha and value.strip().lower() != NEUTRAL_VALUE:
            out.append(sha)
    return out


class StaleCheck:
    """Whether a cell made at a commit may compute other numbers than the running code does:
    a commit with behaviour changes since it (:func:`behaviour_changes`), uncommitted code
    (``+dirty``) or none recorded. Asks git once per commit."""

    def __init__(self) -> None:
        self.here = code_version()
        self._known: dict[str, bool] = {}

    def __call__(self, commit: str) -> bool:
        if commit == self.here:
            return False
        if not commit or commit.endswith("+dirty") or commit.startswith("kdqn_sumo-"):
            return True
        if commit not in self._known:
            try:
                self._known[commit] = bool(behaviour_changes(commit))
            except (OSError, subprocess.SubprocessError) as exc:
                raise UserError(
                    f"cannot tell whether the cells made at {commit[:12]} are stale: git: {exc}"
                ) from None
        return self._known[commit]


def stale_warnings(study: dict[str, Any]) -> list[str]:
    """One line per commit whose code differs from the checkout's (results that may be stale).

    Only the code that makes a cell's numbers counts: a change to the study runner, the
    aggregation, the report, the benchmarks or the drawing does not make a cell stale, nor a
    commit marked ``Behaviour: unchanged`` (:func:`behaviour_changes`).
    """
    here = code_version()
    commits: dict[str, int] = {}
    for rec in study["cells"]:
        if rec["status"] == "done" and rec.get("commit"):
            commits[rec["commit"]] = commits.get(rec["commit"], 0) + 1
    out = []
    for commit, n in sorted(commits.items()):
        if commit.endswith("+dirty"):
            out.append(f"{n} cell(s) were made by uncommitted code (on {commit[:12]}+dirty)")
            continue
        if commit == here:
            continue
        try:
            same = not behaviour_changes(commit)
        except (OSError, subprocess.SubprocessError):
            same = False
        if not same:
            out.append(
                f"{n} cell(s) were made by older code ({commit[:12]}; the checkout is "
                f"{here[:12]}): the results may be stale"
            )
    return out
