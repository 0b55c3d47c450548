"""Helpers for the frozen, typed configs that each part of the system defines.

Each part owns one frozen dataclass with units beside every field (``EnvConfig`` in ``env.py``,
``KanConfig`` in ``kan.py``, ...). Variants are made with ``dataclasses.replace``; a dictionary
is turned into a config with :func:`config_from_dict`, where an unknown key is an error; every run
writes its resolved config with :func:`config_to_dict`. The constants several parts share live
here too (:data:`HORIZON_STEPS`, the paper's T_n).
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from enum import Enum
from pathlib import Path
from typing import Any, TypeVar

from kdqn_sumo.errors import UserError

T = TypeVar("T")

# [steps] T_n, the action inspector's prediction horizon: the paper's best (T_n = 8; 0, 3 and 6
# were swept). The one default of EnvConfig.horizon, InspectorConfig.horizon_steps and --horizon.
HORIZON_STEPS = 8


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """A JSON-ready dictionary of a (possibly nested) config dataclass."""

    def convert(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: convert(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, Enum):
            return v.value
        if isinstance(v, tuple | list):
            return [convert(x) for x in v]
        if isinstance(v, Path):
            return str(v)
        return v

    return convert(cfg)


def config_from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Build ``cls`` from a dictionary; nested dataclass fields take nested dictionaries.

    Raises:
        UserError: on a key that ``cls`` does not have.
    """
    if not isinstance(data, dict):
        raise UserError(f"{cls.__name__}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise UserError(f"{cls.__name__}: unknown key(s) {', '.join(unknown)}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        hint = hints.get(key)
        if isinstance(hint, type) and dataclasses.is_dataclass(hint) and isinstance(value, dict):
            value = config_from_dict(hint, value)
        else:
            if hint is not None and not _matches(value, hint):
                raise UserError(
                    f"{cls.__name__}.{key}: expected {_describe(hint)}, got {json.dumps(value)}"
                )
            if isinstance(value, list):
                value = tuple(value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{cls.__name__}: {exc}") from None


def _matches(value: Any, hint: Any) -> bool:
    """Whether a JSON value fits a config field's type (checked before the dataclass sees it,
    so that a wrong type is reported by its key, not by a comparison deep in a validator)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, h) for h in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            return False
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_matches(v, args[0]) for v in value)
        return len(args) == len(value) and all(
            _matches(v, a) for v, a in zip(value, args, strict=True)
        )
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return isinstance(value, hint)
    return True  # a type this check does not know: the dataclass validates it


def _describe(hint: Any) -> str:
    """A type hint in the words of JSON: "a number", "a list of integers", "a number or null"."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(h) for h in typing.get_args(hint))
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_describe(args[0]).removeprefix('a ').removeprefix('an ')}s"
        words = [_describe(a).removeprefix("a ").removeprefix("an ") for a in args]
        if len(set(words)) == 1:
            return f"a list of {len(args)} {words[0]}s"
        return f"a list of {len(args)}: " + ", ".join(words)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return f"an object of {hint.__name__} fields"
    return {
        type(None): "null",
        bool: "true or false",
        int: "an integer",
        float: "a number",
        str: "a string",
    }.get(hint, str(hint))


def write_config(path: Path, **configs: Any) -> None:
    """Write resolved configs as one JSON object ``{name: config}``, atomically."""
    from kdqn_sumo.io import atomic_write_text

    payload = {name: config_to_dict(cfg) for name, cfg in configs.items()}
    atomic_write_text(path, json.dumps(payload, indent=2, sort_keys=True) + "\n")
