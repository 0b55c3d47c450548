from __future__ import annotations

import pytest

import kdqn_sumo  # noqa: F401  (registers the environment id)


@pytest.fixture
def cli(capsys):
    """Run the kdqn-sumo command line in-process: returns (exit status, stdout, stderr)."""
    from kdqn_sumo.cli import main

    def run(*argv: str) -> tuple[int, str, str]:
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse errors
            code = exc.code
        out = capsys.readouterr()
        return code, out.out, out.err

    return run
