"""Reading a study's per-episode CSVs and naming its groups: what the aggregation
(:mod:`kdqn_sumo.cli.aggregate`), the paired comparison (:mod:`kdqn_sumo.cli.paired`) and the
result scripts share. A leaf module: it imports no command module.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from kdqn_sumo.errors import UserError


def read_csv(path: Path) -> pd.DataFrame:
    """A CSV as a frame.

    Raises:
        UserError: it cannot be read or parsed (one line naming the file).
    """
    try:
        return pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise UserError(f"cannot read {path}: {str(exc).splitlines()[0]}") from None


def cell_episodes(study: Path, row: pd.Series, kind: str) -> pd.DataFrame:
    """The evaluation episodes of one cell (``row["cell"]`` of a study of ``kind``), with a
    per-episode speed, indexed by their ``episode_seed``."""
    name = "run.csv" if kind == "run" else "eval.csv"
    df = read_csv(Path(study) / "cells" / row["cell"] / name)
    if "episode_seed" not in df:
        raise UserError(f"{study}/cells/{row['cell']}/{name} has no episode_seed column")
    time_s = df["sim_time_s"].astype(float)
    df = df.assign(speed=np.where(time_s > 0, df["distance_m"].astype(float) / time_s, np.nan))
    return df.set_index("episode_seed")


def group_label(row: pd.Series | dict, keys: list[str]) -> str:
    """A group's name from its ``keys``: an on/off flag by its name when on, a policy, algorithm
    or variant by its value, any other key as ``key=value`` ("all" without keys)."""
    parts = []
    for k in keys:
        v = row[k]
        if isinstance(v, bool | np.bool_):
            if v:
                parts.append(k)
        elif k in ("policy", "algo", "variant"):
            parts.append(str(v))
        else:
            parts.append(f"{k}={v}")
    return " ".join(parts) or "all"
