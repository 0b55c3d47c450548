"""Helpers for the frozen, typed configs that each part of the system defines.

Each part owns one frozen dataclass with units beside every field (``EnvConfig`` in ``env.py``,
``KanConfig`` in ``kan.py``, ...). Variants are made with ``dataclasses.replace``; a dictionary
is turned into a config with :func:`config_from_dict`, where an unknown key is an error; every run
writes its resolved config with :func:`config_to_dict`.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from enum import Enum
from pathlib import Path
from typing import Any, TypeVar

from kdqn_sumo.errors import UserError

T = TypeVar("T")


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
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{cls.__name__}: {exc}") from None


def write_config(path: Path, **configs: Any) -> None:
    """Write resolved configs as one JSON object ``{name: config}``, atomically."""
    from kdqn_sumo.io import atomic_write_text

    payload = {name: config_to_dict(cfg) for name, cfg in configs.items()}
    atomic_write_text(path, json.dumps(payload, indent=2, sort_keys=True) + "\n")
