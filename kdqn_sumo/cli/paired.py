"""``kdqn-sumo report STUDY --against REFERENCE``: every policy of a study against every reference
policy (the floors, the ceiling) on the same episodes, as paired differences.

A learner evaluated with ``eval --seed s`` and a fixed policy run with ``run --seed s`` meet the
same held-out traffic: episode ``i`` of both is reset with ``episode_seed(s, i, held_out=True)``
and the CSVs carry that seed (``episode_seed``). So a difference between them is not the luck of
the draw, and it is measured per episode:

* per seed, the difference of the pooled speeds (total distance over total time, both on the
  episodes the two share), of the collision and of the arrival rates; then the mean over the seeds
  with its Student-t 95 % interval, as every other figure of a study;
* over all shared episodes, how many the policy drove faster / slower than the reference (by more
  than ``TIE_MPS``), and Wilcoxon's signed-rank test of the per-episode speeds (SciPy), which
  says whether the per-episode differences lean one way beyond chance.

Cells are paired when they agree on every key the two studies share (``mode``, ``world``,
``hdvs``... but not the policy, the algorithm or the variant), on the seed, and on the demand
their flags set (``hdvs``, ``merge-rate``, wherever they come from: a density study's levels are
variants, so the same seed's episodes at another level are not the same traffic). ``paired.csv``
holds one row per (policy group, reference group); ``paired.md`` the same as tables per mode.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from kdqn_sumo.cli.aggregate import cell_table, mean_ci95
from kdqn_sumo.cli.tables import cell_episodes, group_label
from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_open, atomic_write_text

TIE_MPS = 0.1  # [m/s] per-episode speeds closer than this count as a tie
# What identifies a policy inside a study, never a pairing key.
POLICY_KEYS = ("algo", "policy", "variant")
DEMAND_FLAGS = ("hdvs", "merge-rate")  # the traffic a cell's flags set, a pairing condition
COLUMNS = (
    "d_speed_mps", "d_speed_low", "d_speed_high",
    "d_collision_pct", "d_collision_low", "d_collision_high",
    "d_arrival_pct", "d_arrival_low", "d_arrival_high",
    "n_seeds", "episodes", "faster_episodes", "slower_episodes", "wilcoxon_p",
)  # fmt: skip


def _pooled(df: pd.DataFrame) -> float:
    t = float(df["sim_time_s"].sum())
    return float(df["distance_m"].sum()) / t if t > 0 else math.nan


def pair_cells(a: pd.DataFrame, b: pd.DataFrame) -> dict[str, float]:
    """Differences (a - b) of one seed's two cells on the episodes both have."""
    common = a.index.intersection(b.index)
    a, b = a.loc[common], b.loc[common]
    return {
        "d_speed_mps": _pooled(a) - _pooled(b),
        "d_collision_pct": 100.0 * float(a["collision"].mean() - b["collision"].mean()),
        "d_arrival_pct": 100.0 * float(a["arrived"].mean() - b["arrived"].mean()),
        "episodes": len(common),
    }


def _with_demand(cells: pd.DataFrame, record: dict[str, Any]) -> pd.DataFrame:
    """``cells`` with ``_demand``: the demand flags of each cell's record, as text."""
    flags = {c["id"]: c.get("flags", {}) for c in record["cells"]}
    demand = [
        "/".join(str(flags.get(cid, {}).get(k, "")) for k in DEMAND_FLAGS) for cid in cells["cell"]
    ]
    return cells.assign(_demand=demand)


def paired_table(study: Path, reference: Path) -> tuple[pd.DataFrame, list[str], list[str]]:
    """One row per (policy group of ``study``, reference group of ``reference``)."""
    from scipy import stats

    cells_a, keys_a, rec_a = cell_table(study)
    cells_b, keys_b, rec_b = cell_table(reference)
    if cells_a.empty or cells_b.empty:
        raise UserError(f"no finished cell in {study if cells_a.empty else reference}")
    cells_a, cells_b = _with_demand(cells_a, rec_a), _with_demand(cells_b, rec_b)
    match = [k for k in keys_a if k in keys_b and k not in POLICY_KEYS]
    who_a = [k for k in keys_a if k not in match]
    who_b = [k for k in keys_b if k not in match]
    episodes: dict[tuple[str, str], pd.DataFrame] = {}

    def eps(which: Path, row: pd.Series, kind: str) -> pd.DataFrame:
        key = (str(which), row["cell"])
        if key not in episodes:
            episodes[key] = cell_episodes(which, row, kind)
        return episodes[key]

    rows: list[dict[str, Any]] = []
    for ga, fa in cells_a.groupby(who_a + match, sort=False, dropna=False):
        ga = ga if isinstance(ga, tuple) else (ga,)
        id_a = dict(zip(who_a + match, ga, strict=True))
        sel_b = cells_b
        for k in match:
            sel_b = sel_b[sel_b[k] == id_a[k]]
        for gb, fb in sel_b.groupby(who_b, sort=False, dropna=False) if who_b else [((), sel_b)]:
            gb = gb if isinstance(gb, tuple) else (gb,)
            per_seed, va, vb = [], [], []
            for _, ra in fa.iterrows():
                rb = fb[(fb["seed"] == ra["seed"]) & (fb["_demand"] == ra["_demand"])]
                if rb.empty:
                    continue
                ea = eps(study, ra, rec_a["spec"]["kind"])
                eb = eps(reference, rb.iloc[0], rec_b["spec"]["kind"])
                per_seed.append(pair_cells(ea, eb))
                common = ea.index.intersection(eb.index)
                va.extend(ea.loc[common, "speed"])
                vb.extend(eb.loc[common, "speed"])
            if not per_seed:
                continue
            seeds = pd.DataFrame(per_seed)
            row: dict[str, Any] = {
                **id_a, **{f"ref_{k}": v for k, v in zip(who_b, gb, strict=True)}
            }  # fmt: skip
            for name in ("d_speed_mps", "d_collision_pct", "d_arrival_pct"):
                mean, low, high, n = mean_ci95(seeds[name])
                short = name.rsplit("_", 1)[0]
                row.update({name: mean, f"{short}_low": low, f"{short}_high": high})
            diff = np.asarray(va, dtype=float) - np.asarray(vb, dtype=float)
            diff = diff[np.isfinite(diff)]
            row["n_seeds"] = len(seeds)
            row["episodes"] = int(seeds["episodes"].sum())
            row["faster_episodes"] = int((diff > TIE_MPS).sum())
            row["slower_episodes"] = int((diff < -TIE_MPS).sum())
            nonzero = diff[np.abs(diff) > 1e-9]
            row["wilcoxon_p"] = (
                float(stats.wilcoxon(nonzero).pvalue) if len(nonzero) >= 10 else math.nan
            )
            rows.append(row)
    ids = who_a + match + [f"ref_{k}" for k in who_b]
    return pd.DataFrame(rows, columns=[*ids, *COLUMNS]), who_a + match, [f"ref_{k}" for k in who_b]


def _fmt(mean: float, low: float, high: float, digits: int = 2) -> str:
    if not math.isfinite(mean):
        return "-"
    if not math.isfinite(low):
        return f"{mean:+.{digits}f}"
    return f"{mean:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}]"


def paired_markdown(table: pd.DataFrame, ids: list[str], refs: list[str], study: Path,
                    reference: Path) -> str:  # fmt: skip
    """``paired.md``: a table per mode (or one table without a mode key)."""
    lines = [
        f"# {Path(study).name} against {Path(reference).name}, episode for episode",
        "",
        "Each row: a policy of the study minus a reference policy on the same held-out episodes "
        "(the same `episode_seed`). Speed is pooled (distance over time); the differences are the "
        "mean over the seeds [Student-t 95 % interval]. `faster / slower` count the episodes "
        f"whose speeds differ by more than {TIE_MPS} m/s; `p` is Wilcoxon's signed-rank test of "
        "the per-episode speeds.",
        "",
    ]
    by_mode = table.groupby("mode", sort=False) if "mode" in table else [("", table)]
    who = [k for k in ids if k != "mode"]
    for mode, frame in by_mode:
        if mode:
            lines += [f"## {mode} mode", ""]
        head = ["policy", "reference", "speed [m/s]", "collisions [% pts]", "arrivals [% pts]",
                "faster / slower / episodes", "p", "n"]  # fmt: skip
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for _, r in frame.iterrows():
            ref = group_label({k[4:]: r[k] for k in refs}, [k[4:] for k in refs])
            p = "-" if not math.isfinite(r["wilcoxon_p"]) else f"{r['wilcoxon_p']:.2g}"
            lines.append("| " + " | ".join([
                group_label(r, who), ref,
                _fmt(r["d_speed_mps"], r["d_speed_low"], r["d_speed_high"]),
                _fmt(r["d_collision_pct"], r["d_collision_low"], r["d_collision_high"], 1),
                _fmt(r["d_arrival_pct"], r["d_arrival_low"], r["d_arrival_high"], 1),
                f"{r['faster_episodes']} / {r['slower_episodes']} / {r['episodes']}",
                p, str(r["n_seeds"]),
            ]) + " |")  # fmt: skip
        lines.append("")
    return "\n".join(lines)


def write_paired(study: Path, reference: Path, dest: Path) -> list[Path]:
    """Write ``paired.csv`` and ``paired.md`` for ``study`` against ``reference`` into ``dest``."""
    table, ids, refs = paired_table(study, reference)
    if table.empty:
        raise UserError(f"no cell of {study} shares a seed and setting with {reference}")
    csv_path, md_path = dest / "paired.csv", dest / "paired.md"
    with atomic_open(csv_path, "w", encoding="utf-8", newline="") as fh:
        table.to_csv(fh, index=False, float_format="%.4f")
    atomic_write_text(md_path, paired_markdown(table, ids, refs, study, reference))
    return [csv_path, md_path]
