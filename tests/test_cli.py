"""The command line's start-up: building the parser (``--help``, a bad argument) imports none of
the heavy libraries; each command imports what it needs when it runs."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("torch", "pandas", "stable_baselines3", "casadi", "libsumo", "traci", "matplotlib")


def _python(code: str, *argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120
    )


def test_building_the_parser_imports_no_heavy_library() -> None:
    done = _python(
        "import kdqn_sumo.cli, sys; kdqn_sumo.cli.build_parser(); "
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_a_bad_argument_is_one_line_exit_2_without_the_heavy_libraries() -> None:
    # exit status and loaded modules of `kdqn-sumo train --algo nope`, from one process
    done = _python(
        "import sys, kdqn_sumo.cli\n"
        "try:\n"
        "    kdqn_sumo.cli.main(sys.argv[1:])\n"
        "except SystemExit as exc:\n"
        f"    print(exc.code, sorted(m for m in {HEAVY!r} if m in sys.modules))\n",
        "train", "--algo", "nope", "--out", "unused",
    )  # fmt: skip
    assert done.stdout.strip() == "2 []"
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "--algo" in lines[0] and "'nope'" in lines[0]


def test_help_lists_every_command() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "kdqn_sumo.cli", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    for name in ("net", "run", "train", "eval", "report", "bench", "study", "render"):
        assert name in done.stdout


def test_train_algo_names_are_the_learners_and_baselines_ones() -> None:
    from kdqn_sumo.cli import train
    from kdqn_sumo.learning import baselines, learner

    assert train.ALL_ALGOS == (*learner.ALGOS, *baselines.ALGOS)


def test_a_command_imports_only_its_own_module() -> None:
    done = _python(
        "import kdqn_sumo.cli, sys; kdqn_sumo.cli.build_parser(['report', '--help']); "
        "print(sorted(m for m in ('kdqn_sumo.cli.report', 'kdqn_sumo.cli.train', "
        "'kdqn_sumo.cli.study', 'kdqn_sumo.cli.render') if m in sys.modules))"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "['kdqn_sumo.cli.report']"
