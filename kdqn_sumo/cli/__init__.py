"""The ``kdqn-sumo`` command line (INTERFACE.md).

Each sub-command lives in a module of this package (``COMMANDS``; ``net`` in ``sumo_net``) and
exposes ``add_arguments(parser)`` and ``main(args) -> int``. Bad input raises
:class:`~kdqn_sumo.errors.UserError`, reported here as one line with exit status 2 and no
traceback. Beside the commands, what only they use: the leaf modules that several commands share
and that import no command (``options``: the env flags and their resolution; ``signals``: the
stop on SIGINT / SIGTERM; ``provenance``: code versions and staleness; ``tables`` and
``plotting``: reading a study's CSVs, the shared figure helpers), the study runner's parts
(``study_spec``, ``study_cell``, ``study_state``), the aggregation and paired comparison, and the
decision log.

Imports: everything (the top level, ``world``, ``safety``, ``learning``, the environment); nothing
imports it but the console script (``kdqn-sumo = kdqn_sumo.cli:main``) and ``python -m
kdqn_sumo.cli`` (``tests/test_layers.py`` checks it). Each command imports what it needs when it
runs, so that ``kdqn-sumo --help`` loads neither torch nor SUMO.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
from collections.abc import Sequence

from kdqn_sumo.cli.signals import exit_status
from kdqn_sumo.errors import SimulationError, UserError

# sub-command -> (module, help)
COMMANDS: dict[str, tuple[str, str]] = {
    "net": ("sumo_net.generate", "(re)generate the roundabout network"),
    "run": ("kdqn_sumo.cli.run", "headless episodes with a policy (idm, random or a checkpoint)"),
    "train": ("kdqn_sumo.cli.train", "train an agent and write checkpoints, config and CSV"),
    "eval": ("kdqn_sumo.cli.evaluate", "greedy evaluation of a checkpoint on held-out seeds"),
    "report": ("kdqn_sumo.cli.report", "tables and plots from run folders"),
    "bench": ("kdqn_sumo.cli.bench", "performance figures (env, kan, mpc, train, study, soak)"),
    "study": (
        "kdqn_sumo.cli.study",
        "run every cell of a study spec, resumably, then aggregate it",
    ),
    "render": (
        "kdqn_sumo.cli.render",
        "a picture (PNG, GIF) of one episode from SUMO's fcd output",
    ),
    "capacity": (
        "kdqn_sumo.cli.capacity",
        "the roundabout's entry capacity in SUMO beside HCM 2010's curves",
    ),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse's own status)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; only the module of the command named in ``argv`` is imported (all without).

    ``kdqn-sumo --help`` needs only the help texts, and ``kdqn-sumo run ...`` only ``run``'s
    arguments: importing every command module would load what the others need for nothing.
    """
    parser = _Parser(prog="kdqn-sumo", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    wanted = None if argv is None else next((a for a in argv if not a.startswith("-")), "")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if wanted is not None and name != wanted:
            continue  # never parsed: its arguments are not needed
        mod = importlib.import_module(module)
        mod.add_arguments(p)
        p.set_defaults(_main=mod.main)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except UserError as exc:
        print(f"kdqn-sumo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except SimulationError as exc:  # SUMO failed outside an episode (e.g. while resetting)
        print(f"kdqn-sumo {args.command}: SUMO error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:  # a second SIGINT/SIGTERM (signals.Interrupted), or Ctrl-C
        signum = getattr(exc, "signum", signal.SIGINT)
        print(
            f"kdqn-sumo {args.command}: interrupted ({signal.Signals(signum).name})",
            file=sys.stderr,
        )
        return exit_status(signum)
