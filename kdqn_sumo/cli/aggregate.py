"""A study's results: per-cell metrics, their mean and 95 % interval over seeds, tables, plots.

Per cell (one seed), from its per-episode CSVs (``run.csv``; or ``eval.csv`` and the training
``episodes.csv``):

* the held-out greedy evaluation, the figure that counts (for a run cell: the run's episodes):
  ``eval_collision_rate`` and ``eval_arrival_rate`` [% of episodes], ``eval_speed_mps`` (pooled:
  total ground distance over total time on the road, sum ``distance_m`` / sum ``sim_time_s``),
  ``eval_mean_speed_mps`` (the mean of the per-episode average speeds, which favours short fast
  episodes that end in a crash), ``eval_travel_time_s`` (mean over arrived episodes),
  ``eval_speed_std_mps`` (the mean of the per-episode speed standard deviations: smoothness),
  ``eval_overrides_per_episode``, ``eval_mpc_fallback_rate`` [% of MPC solves], ``eval_reward``,
  ``eval_hdv_collisions_per_episode`` (SUMO's distinct HDV-HDV collisions, where the CSV has them);
  with emergency vehicles in the demand (``--emergency-rate``; CSVs without the columns have
  none) ``eval_emergency_vehicles_per_episode`` and ``eval_emergency_time_lost_s`` (their time
  lost in the episodes, SUMO's timeLoss, per emergency vehicle: summed over the episodes, over
  their number);
* the paper's reading, during training: ``train_collisions_per_100`` (over all of training) and
  ``train_last100_collisions_per_100``, ``train_last100_speed_mps`` (pooled),
  ``train_last100_reward``.

Per group (every flag but the seed, and the variant): the mean over its seeds, a Student-t 95 %
confidence interval (empty with one seed; clipped to the metric's range, e.g. 0-100 % for a
rate, since with three seeds the t interval of a rare event reaches below zero) and the number
of seeds. ``summary.csv`` is the long
form of INTERFACE.md, ``summary.md`` a table per mode, ``metrics_<mode>.png`` the metrics as bars
with their intervals, ``training_<mode>.png`` the training curves (mean over seeds, the seeds'
range shaded).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from kdqn_sumo.cli.plotting import CURVES, ROLLING, save_png
from kdqn_sumo.cli.provenance import stale_warnings
from kdqn_sumo.cli.study_spec import fill
from kdqn_sumo.cli.tables import group_label, read_csv
from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_open, atomic_write_text
from kdqn_sumo.world.metrics import TRAFFIC_COLUMNS

# metric -> (table heading, unit); the order of the tables.
METRICS: dict[str, tuple[str, str]] = {
    "eval_collision_rate": ("collisions", "%"),
    "eval_arrival_rate": ("arrivals", "%"),
    "eval_speed_mps": ("speed (pooled)", "m/s"),
    "eval_mean_speed_mps": ("speed (episode mean)", "m/s"),
    "eval_travel_time_s": ("travel time", "s"),
    "eval_speed_std_mps": ("speed std in an episode", "m/s"),
    "eval_overrides_per_episode": ("overrides / episode", ""),
    "eval_mpc_fallback_rate": ("MPC fallbacks", "% of solves"),
    "eval_reward": ("reward", ""),
    "eval_hdv_collisions_per_episode": ("HDV-HDV collisions / episode", ""),
    "eval_emergency_vehicles_per_episode": ("emergency vehicles / episode", ""),
    "eval_emergency_time_lost_s": ("emergency time lost / vehicle", "s"),
    "ring_density_veh_per_km": ("ring density", "veh/km"),
    "ring_flow_veh_per_h": ("ring flow", "veh/h"),
    "ring_speed_mps": ("ring speed", "m/s"),
    "entry_wait_s": ("entry wait", "s"),
    "train_collisions_per_100": ("train collisions / 100", ""),
    "train_last100_collisions_per_100": ("last-100 train collisions / 100", ""),
    "train_last100_speed_mps": ("last-100 train speed (pooled)", "m/s"),
    "train_last100_reward": ("last-100 train reward", ""),
}
_PERCENT = (0.0, 100.0)
_NON_NEGATIVE = (0.0, math.inf)
# metric -> the range its interval is clipped to (rewards are unbounded)
RANGES: dict[str, tuple[float, float]] = {
    "eval_collision_rate": _PERCENT,
    "eval_arrival_rate": _PERCENT,
    "eval_speed_mps": _NON_NEGATIVE,
    "eval_mean_speed_mps": _NON_NEGATIVE,
    "eval_travel_time_s": _NON_NEGATIVE,
    "eval_speed_std_mps": _NON_NEGATIVE,
    "eval_overrides_per_episode": _NON_NEGATIVE,
    "eval_mpc_fallback_rate": _PERCENT,
    "eval_hdv_collisions_per_episode": _NON_NEGATIVE,
    "eval_emergency_vehicles_per_episode": _NON_NEGATIVE,
    "eval_emergency_time_lost_s": _NON_NEGATIVE,
    "ring_density_veh_per_km": _NON_NEGATIVE,
    "ring_flow_veh_per_h": _NON_NEGATIVE,
    "ring_speed_mps": _NON_NEGATIVE,
    "entry_wait_s": _NON_NEGATIVE,
    "train_collisions_per_100": _PERCENT,
    "train_last100_collisions_per_100": _PERCENT,
    "train_last100_speed_mps": _NON_NEGATIVE,
}
BAR_METRICS = ("eval_collision_rate", "eval_arrival_rate", "eval_speed_mps", "eval_travel_time_s")
LAST = 100  # [episodes] the end of a training curve


def _pooled_speed(df: pd.DataFrame) -> float:
    time_s = df["sim_time_s"].astype(float).sum()
    if "distance_m" not in df or time_s <= 0:
        return math.nan
    return float(df["distance_m"].astype(float).sum() / time_s)


def episode_metrics(df: pd.DataFrame) -> dict[str, float]:
    """The ``eval_*`` metrics of a per-episode frame."""
    if df.empty:
        return {k: math.nan for k in METRICS if k.startswith("eval_")}
    travel = pd.to_numeric(df["travel_time_s"], errors="coerce")
    solves = float(df["mpc_solves"].sum()) if "mpc_solves" in df else 0.0
    return {
        "eval_collision_rate": 100.0 * float(df["collision"].mean()),
        "eval_arrival_rate": 100.0 * float(df["arrived"].mean()),
        "eval_speed_mps": _pooled_speed(df),
        "eval_mean_speed_mps": float(df["avg_speed_mps"].mean()),
        "eval_travel_time_s": float(travel[df["arrived"] == 1].mean()),
        "eval_speed_std_mps": float(df["speed_std_mps"].mean())
        if "speed_std_mps" in df
        else math.nan,
        "eval_overrides_per_episode": float(df["inspector_overrides"].mean()),
        "eval_mpc_fallback_rate": 100.0 * float(df["mpc_fallbacks"].sum()) / solves
        if solves
        else math.nan,
        "eval_reward": float(df["reward"].mean()),
        # SUMO's HDV-HDV collisions (CSVs made before the column have none to show)
        **(
            {"eval_hdv_collisions_per_episode": float(df["hdv_collisions"].mean())}
            if "hdv_collisions" in df
            else {}
        ),
        **_emergency_metrics(df),
        # SUMO's traffic measures (--traffic-measures), the mean over the episodes
        **{
            k: float(pd.to_numeric(df[k], errors="coerce").mean())
            for k in TRAFFIC_COLUMNS
            if k in df and pd.to_numeric(df[k], errors="coerce").notna().any()
        },
    }


def _emergency_metrics(df: pd.DataFrame) -> dict[str, float]:
    """The emergency vehicles' metrics, where the CSV has their columns (an emergency rate > 0;
    older CSVs and those without emergency vehicles have none)."""
    if "emergency_vehicles" not in df or "emergency_time_lost_s" not in df:
        return {}
    n = pd.to_numeric(df["emergency_vehicles"], errors="coerce")
    lost = pd.to_numeric(df["emergency_time_lost_s"], errors="coerce")
    if not n.notna().any():
        return {}
    total = float(n.sum())
    return {
        "eval_emergency_vehicles_per_episode": float(n.mean()),
        "eval_emergency_time_lost_s": float(lost.sum()) / total if total > 0 else math.nan,
    }


def train_metrics(df: pd.DataFrame) -> dict[str, float]:
    """The ``train_*`` metrics of a training run's per-episode frame."""
    df = df.sort_values("episode")
    tail = df.tail(LAST)
    return {
        "train_collisions_per_100": 100.0 * float(df["collision"].mean()),
        "train_last100_collisions_per_100": 100.0 * float(tail["collision"].mean()),
        "train_last100_speed_mps": _pooled_speed(tail),
        "train_last100_reward": float(tail["reward"].mean()),
    }


def cell_metrics(folder: Path, kind: str) -> dict[str, float]:
    """Every metric of one finished cell."""
    if kind == "run":
        return episode_metrics(read_csv(folder / "run.csv"))
    return {
        **episode_metrics(read_csv(folder / "eval.csv")),
        **train_metrics(read_csv(folder / "episodes.csv")),
    }


def mean_ci95(values: Iterable[float]) -> tuple[float, float, float, int]:
    """(mean, low, high, n) of the finite ``values``: Student's t interval at 95 %; the interval
    is NaN with fewer than two values."""
    from scipy import stats

    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    n = len(x)
    if n == 0:
        return math.nan, math.nan, math.nan, 0
    mean = float(x.mean())
    if n < 2:
        return mean, math.nan, math.nan, 1
    half = float(stats.t.ppf(0.975, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return mean, mean - half, mean + half, n


# ------------------------------------------------------------------------------------------------
# A study folder


def load_study(out: Path) -> dict[str, Any]:
    path = Path(out) / "study.json"
    try:
        study = json.loads(path.read_text(encoding="utf-8"))
        study["spec"], study["cells"]  # noqa: B018  (both must be there)
    except OSError as exc:
        raise UserError(f"cannot read {path}: {exc.strerror or exc}") from None
    except (ValueError, KeyError, TypeError):
        raise UserError(f"{path} is not a study record") from None
    return study


def group_keys(spec: dict[str, Any]) -> list[str]:
    """Every grid key but the seed, and the variant's name (which stands for its flags)."""
    keys = [k for k in spec["grid"] if k != "seed"]
    return keys + (["variant"] if spec.get("variant") else [])


def _template_of(values: list[Any], filled: Any, flags: dict[str, Any]) -> Any:
    """The grid value with ``{name}`` fields (e.g. ``.../seed-{seed}__.../policy.pt``) that a
    cell's ``filled`` value came from, so that the seeds of one template form one group."""
    for v in values:
        if isinstance(v, str) and "{" in v:
            try:
                if fill(v, flags) == filled:
                    return v
            except KeyError:
                continue
    return filled


def cell_table(out: Path) -> tuple[pd.DataFrame, list[str], dict[str, Any]]:
    """One row per finished cell: its group keys, seed and metrics."""
    study = load_study(out)
    spec = study["spec"]
    keys = group_keys(spec)
    rows = []
    for rec in study["cells"]:
        if rec["status"] != "done":
            continue
        flags = rec["flags"]
        row = {k: flags.get(k, False if k != "variant" else "") for k in keys}
        for k in keys:  # a templated value (a checkpoint per seed) groups as its template
            row[k] = _template_of(spec["grid"].get(k, ()), row[k], flags)
        if isinstance(row.get("policy"), str) and "/" in row["policy"]:
            row["policy"] = _checkpoint_label(row["policy"])
        row["seed"] = int(flags.get("seed", 0))
        row["cell"] = rec["id"]
        row.update(cell_metrics(Path(out) / "cells" / rec["id"], spec["kind"]))
        rows.append(row)
    return pd.DataFrame(rows), keys, study


def summary_long(cells: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """INTERFACE.md's long form: one row per group and metric."""
    rows = []
    metrics = [m for m in METRICS if m in cells and cells[m].notna().any()]
    for group, frame in cells.groupby(keys, sort=False, dropna=False) if keys else [((), cells)]:
        group = group if isinstance(group, tuple) else (group,)
        for metric in metrics:
            mean, low, high, n = mean_ci95(frame[metric])
            lo_bound, hi_bound = RANGES.get(metric, (-math.inf, math.inf))
            if n > 1:
                low, high = max(low, lo_bound), min(high, hi_bound)
            rows.append({**dict(zip(keys, group, strict=True)), "metric": metric, "mean": mean,
                         "ci95_low": low, "ci95_high": high, "n_seeds": n})  # fmt: skip
    return pd.DataFrame(rows, columns=[*keys, "metric", "mean", "ci95_low", "ci95_high", "n_seeds"])


def _fmt(mean: float, low: float, high: float) -> str:
    if not math.isfinite(mean):
        return "-"
    if not math.isfinite(low):
        return f"{mean:.2f}"
    return f"{mean:.2f} [{low:.2f}, {high:.2f}]"


def summary_markdown(
    long: pd.DataFrame, keys: list[str], study: dict[str, Any], warnings: list[str] = ()
) -> str:
    cells = study["cells"]
    done = sum(c["status"] == "done" for c in cells)
    lines = [
        f"# Study summary ({study['spec']['kind']} cells: {done} of {len(cells)} finished)",
        "",
        "Each entry: the mean over seeds [Student-t 95 % interval] (n = seeds). `speed (pooled)`",
        "is total distance over total time; `speed (episode mean)` the mean of per-episode",
        "averages. Evaluation metrics are over held-out episodes (a run cell: its own episodes).",
        "",
        *(f"**Warning:** {w}." for w in warnings),
        *([""] if warnings else []),
    ]
    by_mode = "mode" in keys
    row_keys = [k for k in keys if k != "mode"]
    metrics = [m for m in METRICS if m in set(long["metric"])]
    for mode, frame in long.groupby("mode", sort=False) if by_mode else [("", long)]:
        if by_mode:
            lines += [f"## {mode} mode", ""]
        heads = [*row_keys, *(f"{METRICS[m][0]}" + (f" [{METRICS[m][1]}]" if METRICS[m][1] else "")
                              for m in metrics), "n"]  # fmt: skip
        lines += ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
        groups = frame.groupby(row_keys, sort=False, dropna=False) if row_keys else [((), frame)]
        for group, g in groups:
            group = group if isinstance(group, tuple) else (group,)
            by_metric = g.set_index("metric")
            cells_ = [str(v) for v in group]
            for m in metrics:
                r = by_metric.loc[m] if m in by_metric.index else None
                cells_.append("-" if r is None else _fmt(r["mean"], r["ci95_low"], r["ci95_high"]))
            cells_.append(str(int(by_metric["n_seeds"].max())))
            lines.append("| " + " | ".join(cells_) + " |")
        lines.append("")
    return "\n".join(lines)


def _checkpoint_label(path: str) -> str:
    """A checkpoint policy's group name: the training cell it comes from without its seed
    (``.../cells/seed-{seed}__mode-hard__algo-kdqn__layer/policy.pt`` ->
    ``mode-hard__algo-kdqn__layer``), not a path that only this machine has."""
    p = Path(path)
    name = p.parent.name if p.stem in ("checkpoint", "policy") else p.stem
    return "__".join(x for x in name.split("__") if not x.startswith("seed-")) or name


def plot_metrics(long: pd.DataFrame, keys: list[str], out: Path) -> list[Path]:
    """Per mode: each of the main metrics as bars per group, with the 95 % intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    row_keys = [k for k in keys if k != "mode"]
    modes = long.groupby("mode", sort=False) if "mode" in keys else [("all", long)]
    for mode, frame in modes:
        metrics = [m for m in BAR_METRICS if m in set(frame["metric"])]
        if not metrics:
            continue
        fig, axes = plt.subplots(1, len(metrics), figsize=(3.6 * len(metrics), 3.6), squeeze=False)
        for ax, metric in zip(axes[0], metrics, strict=True):
            f = frame[frame["metric"] == metric].reset_index(drop=True)
            labels = [group_label(r, row_keys) for _, r in f.iterrows()]
            low = (f["mean"] - f["ci95_low"]).fillna(0.0).clip(lower=0.0)
            high = (f["ci95_high"] - f["mean"]).fillna(0.0).clip(lower=0.0)
            ax.bar(range(len(f)), f["mean"], yerr=[low, high], capsize=3, color="#4c72b0")
            ax.set_xticks(range(len(f)), labels, rotation=60, ha="right", fontsize=7)
            name, unit = METRICS[metric]
            ax.set_title(f"{name}" + (f" [{unit}]" if unit else ""), fontsize=9)
            ax.grid(axis="y", alpha=0.3)
        fig.suptitle(f"{mode} mode: mean over seeds, 95 % interval", fontsize=10)
        paths.append(save_png(fig, out / f"metrics_{mode}.png"))
    return paths


def plot_training(cells: pd.DataFrame, keys: list[str], study: Path, out: Path) -> list[Path]:
    """Per mode: the training curves of each group, mean over seeds, the seeds' range shaded.

    The first key that varies (e.g. the algorithm) is the line, one colour per value in every
    row; the other varying keys (e.g. with the layer or plain) are the rows of panels, so that
    curves on different scales do not share an axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    row_keys = [k for k in keys if k != "mode"]
    modes = cells.groupby("mode", sort=False) if "mode" in keys else [("all", cells)]
    for mode, frame in modes:
        varying = [k for k in row_keys if frame[k].nunique(dropna=False) > 1]
        line_keys, panel_keys = varying[:1], varying[1:]
        colours = {}
        if line_keys:
            for v in frame[line_keys[0]].drop_duplicates():
                colours[v] = f"C{len(colours) % 10}" if len(colours) < 10 else None
        panels = frame.groupby(panel_keys, sort=False) if panel_keys else [((), frame)]
        panels = list(panels)
        fig, grid = plt.subplots(len(panels), 3, figsize=(13, 3.2 * len(panels) + 0.4),
                                 squeeze=False)  # fmt: skip
        for axes, (_, pframe) in zip(grid, panels, strict=True):
            lines = pframe.groupby(line_keys, sort=False) if line_keys else [((), pframe)]
            for _, g in lines:
                curves = []
                for _, cell in g.iterrows():
                    df = read_csv(study / "cells" / cell["cell"] / "episodes.csv").sort_values(
                        "episode"
                    )
                    curves.append(df[[c for c, _ in CURVES]].rolling(ROLLING, min_periods=1).mean())
                n = min(len(c) for c in curves)
                label = group_label(g.iloc[0], line_keys or row_keys)
                colour = colours.get(g.iloc[0][line_keys[0]]) if line_keys else None
                for ax, (col, _) in zip(axes, CURVES, strict=True):
                    stack = np.stack([c[col].to_numpy()[:n] for c in curves])
                    x = np.arange(n)
                    (line,) = ax.plot(x, stack.mean(axis=0), linewidth=1.2, label=label,
                                      color=colour)  # fmt: skip
                    if len(curves) > 1:
                        ax.fill_between(x, stack.min(axis=0), stack.max(axis=0), alpha=0.2,
                                        color=line.get_color(), linewidth=0)  # fmt: skip
            where = group_label(pframe.iloc[0], panel_keys) if panel_keys else ""
            for ax, (_, name) in zip(axes, CURVES, strict=True):
                ax.set_xlabel("episode")
                ax.set_title(f"{name}, {where}" if where else name, fontsize=9)
                ax.grid(alpha=0.3)
            axes[0].legend(fontsize=7)
        fig.suptitle(f"training, {mode} mode: mean over seeds, range shaded", fontsize=10)
        paths.append(save_png(fig, out / f"training_{mode}.png"))
    return paths


DEMAND_KEYS = ("variant", "hdvs", "merge-rate")  # what a density study sweeps


def plot_density(long: pd.DataFrame, keys: list[str], out: Path) -> list[Path]:
    """With SUMO's traffic measures: the ring's fundamental diagram (flow against density) and
    the ego's pooled speed and collision rate against the ring's density, one line per policy
    (every key but the demand's), each point a demand level with its 95 % intervals."""
    if "ring_density_veh_per_km" not in set(long["metric"]):
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demand = [k for k in keys if k in DEMAND_KEYS]
    # one line per value of every other key that varies (a key with one value says nothing)
    series = [k for k in keys if k not in DEMAND_KEYS and long[k].nunique(dropna=False) > 1]
    wide = long.pivot_table(index=[*series, *demand] or keys, columns="metric",
                            values=["mean", "ci95_low", "ci95_high"], dropna=False).reset_index()  # fmt: skip
    panels = (  # the traffic (SUMO's measures), then the ego's figures; the legend top right
        ("ring_flow_veh_per_h", "ring flow [veh/h]"),
        ("ring_speed_mps", "ring speed [m/s]"),
        ("entry_wait_s", "wait at the entries per vehicle [s]"),
        ("eval_speed_mps", "ego speed, pooled [m/s]"),
        ("eval_collision_rate", "ego collisions [%]"),
        ("eval_arrival_rate", "ego arrivals within the time limit [%]"),
        ("eval_travel_time_s", "ego travel time, arrivals [s]"),
    )
    fig, grid = plt.subplots(2, 4, figsize=(16.8, 7.6))
    axes = [*grid[0, :3], *grid[1, :]]
    grid[0, 3].axis("off")
    groups = wide.groupby(series, sort=False) if series else [((), wide)]
    for name, g in groups:
        name = name if isinstance(name, tuple) else (name,)
        label = group_label(dict(zip(series, name, strict=True)), series)
        g = g.dropna(subset=[("mean", "ring_density_veh_per_km")])
        if g.empty:  # a combination of keys no cell has (e.g. a study run in one world only)
            continue
        g = g.sort_values(("mean", "ring_density_veh_per_km"))
        x = g[("mean", "ring_density_veh_per_km")]
        for ax, (metric, title) in zip(axes, panels, strict=True):
            if ("mean", metric) not in g:
                continue
            y = g[("mean", metric)]
            err = [(y - g[("ci95_low", metric)]).fillna(0).clip(lower=0),
                   (g[("ci95_high", metric)] - y).fillna(0).clip(lower=0)]  # fmt: skip
            ax.errorbar(x, y, yerr=err, marker="o", markersize=3, capsize=2, label=label)
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("ring density [veh/km]")
            ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    grid[0, 3].legend(handles, labels, fontsize=8, loc="center")
    fig.suptitle(
        f"demand levels ({', '.join(demand) or 'cells'}): mean over seeds, 95 % interval",
        fontsize=10,
    )
    return [save_png(fig, out / "density.png")]


def collision_table(out: Path) -> pd.DataFrame:
    """Every evaluation episode of the study's finished cells that ended in an ego collision,
    counted per group, SUMO's role of the ego (``collider`` / ``victim``) and SUMO's collision
    type (``collision`` on a lane, ``side``, ``junction``...); empty roles (CSVs made before the
    columns existed) read ``unknown``."""
    cells, keys, study = cell_table(out)
    name = "run.csv" if study["spec"]["kind"] == "run" else "eval.csv"
    frames = []
    for _, row in cells.iterrows():
        df = read_csv(Path(out) / "cells" / row["cell"] / name)
        hit = df[df["collision"].astype(int) == 1]
        if hit.empty:
            continue
        role = hit.get("collision_role", pd.Series("", index=hit.index)).fillna("")
        kind = hit.get("collision_type", pd.Series("", index=hit.index)).fillna("")
        frames.append(pd.DataFrame({**{k: row[k] for k in keys}, "seed": row["seed"],
                                    "collision_role": role.replace("", "unknown"),
                                    "collision_type": kind.replace("", "unknown")}))  # fmt: skip
    cols = [*keys, "collision_role", "collision_type"]
    if not frames:
        return pd.DataFrame(columns=[*cols, "episodes"])
    hits = pd.concat(frames, ignore_index=True)
    return hits.groupby(cols, sort=False, dropna=False).size().reset_index(name="episodes")


def collision_markdown(table: pd.DataFrame, keys: list[str]) -> list[str]:
    """The summary's "Ego collisions" section: one line per group, role and type."""
    lines = ["## Ego collisions (SUMO's record)", ""]
    if table.empty:
        return [*lines, "No evaluation episode ended in a collision of the ego.", ""]
    head = [*keys, "role", "SUMO type", "episodes"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, r in table.iterrows():
        lines.append("| " + " | ".join(str(r[k]) for k in [*keys, "collision_role",
                                                             "collision_type", "episodes"]) + " |")  # fmt: skip
    return [*lines, ""]


def aggregate_studies(outs: list[Path], dest: Path) -> list[Path]:
    """Several studies in one report in ``dest``: their groups side by side in ``summary.csv``,
    ``summary.md``, ``collisions.csv`` and the plots (e.g. ``results/density`` and
    ``results/density_kdqn``: the reference rows and the trained policies on one density axis).
    A key one study lacks reads "" in its rows. Returns the paths written."""
    tables = [(Path(o), *cell_table(Path(o))) for o in outs]
    keys = list(dict.fromkeys(k for _, _, ks, _ in tables for k in ks))
    frames, collisions, warnings, records = [], [], [], []
    for out, cells, _, study in tables:
        if cells.empty:
            raise UserError(f"{out}: no finished cell to aggregate")
        frames.append(cells.assign(**{k: "" for k in keys if k not in cells}))
        hits = collision_table(out)
        collisions.append(hits.assign(**{k: "" for k in keys if k not in hits}))
        warnings += [f"{out}: {w}" for w in stale_warnings(study)]
        records += study["cells"]
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    kinds = sorted({study["spec"]["kind"] for *_, study in tables})
    merged = {"spec": {"kind": " and ".join(kinds)}, "cells": records}
    long = summary_long(pd.concat(frames, ignore_index=True), keys)
    hits = pd.concat(collisions, ignore_index=True)[[*keys, "collision_role", "collision_type",
                                                     "episodes"]]  # fmt: skip
    paths = [dest / "summary.csv", dest / "summary.md", dest / "collisions.csv"]
    with atomic_open(paths[0], "w", encoding="utf-8", newline="") as fh:
        long.to_csv(fh, index=False, float_format="%.6g")
    with atomic_open(paths[2], "w", encoding="utf-8", newline="") as fh:
        hits.to_csv(fh, index=False)
    sources = ", ".join(f"`{o}`" for o, *_ in tables)
    md = summary_markdown(long, keys, merged, warnings)
    md = md.replace("\n", f"\n\nStudies: {sources}.\n", 1)
    atomic_write_text(paths[1], md + "\n".join(["", *collision_markdown(hits, keys)]))
    paths += plot_metrics(long, keys, dest)
    paths += plot_density(long, keys, dest)
    return paths


def aggregate_study(out: Path, dest: Path | None = None) -> list[Path]:
    """Write ``summary.csv``, ``summary.md`` and the plots of the study in ``out`` into ``dest``
    (default ``out``); returns the paths written."""
    out = Path(out)
    dest = Path(dest) if dest is not None else out
    cells, keys, study = cell_table(out)
    if cells.empty:
        raise UserError(f"{out}: no finished cell to aggregate")
    long = summary_long(cells, keys)
    paths = [dest / "summary.csv", dest / "summary.md"]
    with atomic_open(paths[0], "w", encoding="utf-8", newline="") as fh:
        long.to_csv(fh, index=False, float_format="%.6g")
    warnings = stale_warnings(study)
    for w in warnings:
        print(f"warning: {out}: {w}", file=sys.stderr)
    collisions = collision_table(out)
    paths.append(dest / "collisions.csv")
    with atomic_open(paths[-1], "w", encoding="utf-8", newline="") as fh:
        collisions.to_csv(fh, index=False)
    md = summary_markdown(long, keys, study, warnings)
    atomic_write_text(paths[1], md + "\n".join(["", *collision_markdown(collisions, keys)]))
    paths += plot_metrics(long, keys, dest)
    paths += plot_density(long, keys, dest)
    if study["spec"]["kind"] == "train":
        paths += plot_training(cells, keys, out, dest)
    return paths
