"""A study's spec: the TOML file of ``kdqn-sumo study`` (INTERFACE.md "Studies"), parsed into
its cells.

Every combination of the ``[grid]`` values, crossed with the optional ``[[variant]]`` tables, is
one :class:`Cell`: one ``kdqn-sumo run`` (``kind = "run"``), or one ``kdqn-sumo train`` and a
greedy ``kdqn-sumo eval`` (``kind = "train"``). Grid and variant keys are the flags of ``run`` /
``train``; :func:`spec_from_dict` checks every cell's command line as its command would parse
it, so that a bad spec is one line before any cell runs.
"""

from __future__ import annotations

import argparse
import itertools
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from kdqn_sumo.errors import UserError

KINDS = ("run", "train")
TOP_KEYS = (
    "kind", "episodes", "eval_episodes", "select", "name", "description", "grid", "variant",
)  # fmt: skip
# select: the checkpoint a train cell's eval takes: "last" (checkpoint.pt, the end of training)
# or "best" (best.pt, the best validation score of `train --eval-every`)
SELECT = {"last": "checkpoint.pt", "best": "best.pt"}
# Flags a cell sets itself: a spec may not sweep them.
RESERVED = {
    "run": {"csv", "episodes", "no-progress", "sumo-output"},
    "train": {"out", "episodes", "resume"},
}
# Flags that take a path: made absolute (relative to where `study` is run), since a cell runs in
# its own folder. On a Ray cluster these files must be readable on every node.
PATH_FLAGS = {"net", "route-file", "config", "inspector-config", "policy"}


@dataclass(frozen=True)
class Cell:
    """One cell of a study: its id, its kind and the flags of its command."""

    id: str
    kind: str  # "run" | "train"
    flags: dict[str, Any]  # grid and variant flags, in spec order (without the variant name)
    variant: str  # "" without [[variant]] tables
    episodes: int
    eval_episodes: int
    select: str = "last"  # SELECT: the checkpoint that eval (and policy.pt) takes

    @property
    def checkpoint(self) -> str:
        """The training run's file that the cell evaluates (and keeps as ``policy.pt``)."""
        return SELECT[self.select]

    @property
    def seed(self) -> int:
        return int(self.flags.get("seed", 0))

    def record_flags(self) -> dict[str, Any]:
        """The flags as study.json records them (the variant name included)."""
        return {**self.flags, **({"variant": self.variant} if self.variant else {})}

    def commands(self, resume: bool = False) -> list[list[str]]:
        """The ``kdqn-sumo`` command lines of this cell, to run in its folder."""
        argv = _flags_argv(self.flags)
        if self.kind == "run":
            return [
                [
                    "run",
                    *argv,
                    "--episodes",
                    str(self.episodes),
                    "--csv",
                    "run.csv",
                    "--no-progress",
                ]
            ]
        train = ["train", *argv, "--episodes", str(self.episodes), "--out", "."]
        if resume:
            train = [*_without_learner_choice(train), "--resume"]
        evaluate = [
            "eval", "--checkpoint", self.checkpoint, "--episodes", str(self.eval_episodes),
            "--seed", str(self.seed), "--csv", "eval.csv",
        ]  # fmt: skip
        return [train, evaluate]


@dataclass(frozen=True)
class Spec:
    kind: str
    episodes: int
    eval_episodes: int
    grid: dict[str, list[Any]]
    variants: tuple[dict[str, Any], ...]
    raw: dict[str, Any] = field(repr=False)  # the parsed TOML, paths made absolute
    select: str = "last"

    def cells(self) -> list[Cell]:
        keys = list(self.grid)
        variants = self.variants or ({"name": ""},)
        cells = []
        for values in itertools.product(*(self.grid[k] for k in keys)):
            for variant in variants:
                grid_flags = dict(zip(keys, values, strict=True))
                flags = {**grid_flags, **{k: v for k, v in variant.items() if k != "name"}}
                flags = {k: fill(v, flags) for k, v in flags.items()}
                grid_flags = {k: flags[k] for k in grid_flags}
                name = str(variant["name"])
                cells.append(
                    Cell(_cell_id(grid_flags, name), self.kind, flags, name, self.episodes,
                         self.eval_episodes, self.select)
                )  # fmt: skip
        ids = [c.id for c in cells]
        if len(set(ids)) != len(ids):  # two values that read the same once made a file name
            cells = [
                Cell(
                    f"{c.id}__{i:03d}",
                    c.kind,
                    c.flags,
                    c.variant,
                    c.episodes,
                    c.eval_episodes,
                    c.select,
                )  # fmt: skip
                for i, c in enumerate(cells)
            ]
        return cells


_FIELD = re.compile(r"\{([A-Za-z0-9_-]+)\}")


def fill(value: Any, flags: Mapping[str, Any]) -> Any:
    """A string flag with ``{name}`` fields filled in from the cell's other flags (e.g. a
    policy checkpoint per seed: ``cells/algo-kdqn__mode-normal__seed-{seed}__layer/...``)."""
    if not isinstance(value, str) or "{" not in value:
        return value

    def one(m: re.Match) -> str:
        key = m.group(1)
        if key not in flags or isinstance(flags[key], bool) or "{" in str(flags[key]):
            raise KeyError(key)
        return str(flags[key])

    return _FIELD.sub(one, value)


def _flags_argv(flags: Mapping[str, Any]) -> list[str]:
    argv: list[str] = []
    for key, value in flags.items():
        if value is True:
            argv.append(f"--{key}")
        elif value is not False:
            argv += [f"--{key}", str(value)]
    return argv


def _without_learner_choice(argv: list[str]) -> list[str]:
    """``train --resume`` takes the learner config from the checkpoint: drop --config/--preset."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in ("--config", "--preset"):
            skip = True
        else:
            out.append(a)
    return out


def _cell_id(flags: Mapping[str, Any], variant: str) -> str:
    parts = []
    for key, value in flags.items():
        if isinstance(value, bool):
            if value:
                parts.append(key)
            continue
        text = str(value)
        if key in PATH_FLAGS and os.sep in text:
            path = Path(text)  # a checkpoint is named by the training cell it comes from
            text = path.parent.name if path.stem in ("checkpoint", "policy") else path.stem
        parts.append(f"{key}-{text}")
    if variant:
        parts.append(variant)
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", "__".join(parts)) or "cell"


def load_spec(path: Path, cwd: Path | None = None) -> Spec:
    """Parse and validate a spec; every cell's command line is checked as its command would.

    Raises:
        UserError: one line naming the key (an unknown key, a bad value, an empty grid).
    """
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise UserError(f"cannot read spec {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise UserError(f"{path}: not a text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML ({exc})") from None
    return spec_from_dict(raw, str(path), cwd or Path.cwd())


def spec_from_dict(raw: dict[str, Any], where: str = "spec", cwd: Path | None = None) -> Spec:
    def bad(key: str, message: str) -> UserError:
        return UserError(f"{where}: {key}: {message}")

    for key in raw:
        if key not in TOP_KEYS:
            raise bad(key, f"unknown key (expected one of: {', '.join(TOP_KEYS)})")
    kind = raw.get("kind")
    if kind not in KINDS:
        raise bad("kind", f'must be "run" or "train", got {kind!r}')
    episodes = _count(raw, "episodes", bad, required=True)
    if kind == "run" and "eval_episodes" in raw:
        raise bad("eval_episodes", 'only for kind = "train"')
    eval_episodes = _count(raw, "eval_episodes", bad, default=100) if kind == "train" else 0
    select = raw.get("select", "last")
    if kind == "run" and "select" in raw:
        raise bad("select", 'only for kind = "train"')
    if select not in SELECT:
        raise bad("select", f'must be "last" or "best", got {select!r}')
    grid = raw.get("grid")
    if not isinstance(grid, dict) or not grid:
        raise bad("grid", "a non-empty table of flag = [values] is required")
    variants = raw.get("variant", [])
    if not isinstance(variants, list) or not all(isinstance(v, dict) for v in variants):
        raise bad("variant", "expected [[variant]] tables")

    cwd = cwd or Path.cwd()
    flag_dests = _flag_dests(kind)
    clean_grid: dict[str, list[Any]] = {}
    for key, values in grid.items():
        values = values if isinstance(values, list) else [values]
        if not values:
            raise bad(f"grid.{key}", "empty list: the grid would have no cell")
        clean_grid[key] = [_check_flag(kind, f"grid.{key}", key, v, flag_dests, bad, cwd)
                           for v in values]  # fmt: skip
    names: set[str] = set()
    clean_variants = []
    for i, variant in enumerate(variants):
        name = variant.get("name")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9._-]+", name):
            raise bad(
                f"variant[{i}].name", "a name of letters, digits, '.', '_' or '-' is required"
            )
        if name in names:
            raise bad(f"variant[{i}].name", f"{name!r} is used twice")
        names.add(name)
        clean = {"name": name}
        for key, value in variant.items():
            if key == "name":
                continue
            if key in clean_grid:
                raise bad(f"variant[{i}].{key}", "is also a grid key")
            clean[key] = _check_flag(kind, f"variant.{name}.{key}", key, value, flag_dests, bad,
                                     cwd)  # fmt: skip
        clean_variants.append(clean)
    if (
        kind == "train"
        and "algo" not in clean_grid
        and not all("algo" in v for v in clean_variants or [{}])
    ):
        raise bad("grid.algo", 'required for kind = "train"')

    normal = {k: v for k, v in raw.items() if k not in ("grid", "variant")} | {
        "grid": clean_grid,
        "variant": clean_variants,
    }
    spec = Spec(kind, episodes, eval_episodes, clean_grid, tuple(clean_variants), normal, select)
    try:
        cells = spec.cells()
    except KeyError as exc:
        raise bad(
            "grid", f"{{{exc.args[0]}}} in a flag's value names no other flag of the cell"
        ) from None
    for cell in cells:  # each command line as its command would parse it
        _check_cell(cell, where)
        if select == "best" and not int(cell.flags.get("eval-every", 0)):
            raise bad(
                "select", f'"best" needs eval-every >= 1 in every cell (cell {cell.id} has none)'
            )
    return spec


def _count(raw, key, bad, required=False, default=0) -> int:
    if key not in raw:
        if required:
            raise bad(key, "required (a positive number of episodes)")
        return default
    value = raw[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise bad(key, f"must be a positive integer, got {value!r}")
    return value


def _check_flag(kind, where, key, value, dests, bad, cwd: Path) -> Any:
    if key in RESERVED[kind]:
        raise bad(where, f"is set by the study itself, not by a spec (kind = {kind!r})")
    if key not in dests:
        raise bad(where, f"not a flag of `kdqn-sumo {kind}`")
    if not isinstance(value, str | int | float | bool):
        raise bad(where, f"expected a string, number or boolean, got {value!r}")
    if dests[key] == "flag" and not isinstance(value, bool):
        raise bad(where, f"is an on/off flag: true or false, got {value!r}")
    if dests[key] != "flag" and isinstance(value, bool):
        raise bad(where, f"takes a value, got {value!r}")
    if key in PATH_FLAGS and isinstance(value, str):
        from kdqn_sumo.cli.run import NAMED_POLICIES

        named = key == "policy" and value in NAMED_POLICIES
        # a JSON object, not a file
        inline = key in ("config", "inspector-config") and value.lstrip().startswith("{")
        if not (named or inline):
            value = str((cwd / value).resolve()) if not Path(value).is_absolute() else value
    return value


class _RaisingParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:
        raise UserError(message)


def _parser(kind: str) -> argparse.ArgumentParser:
    from kdqn_sumo.cli import run, train

    p = _RaisingParser(prog=f"kdqn-sumo {kind}", add_help=False)
    (run if kind == "run" else train).add_arguments(p)
    return p


def _flag_dests(kind: str) -> dict[str, str]:
    """{flag name without dashes: "flag" for on/off flags, else "value"}."""
    out = {}
    for action in _parser(kind)._actions:
        for opt in action.option_strings:
            if opt.startswith("--"):
                out[opt[2:]] = "flag" if action.nargs == 0 else "value"
    return out


def _check_cell(cell: Cell, where: str) -> None:
    from kdqn_sumo.cli import options, run, train

    argv = cell.commands()[0][1:]
    try:
        args = _parser(cell.kind).parse_args(argv)
        if cell.kind == "run":
            options.env_kwargs(args)
            run.check_policy(args.policy)
        else:
            train.resolve_run(args)
            train.resolve_validation(args)
    except UserError as exc:
        raise UserError(f"{where}: cell {cell.id}: {exc}") from None
