"""``kdqn-sumo report DIR... --out DIR``: tables (CSV, Markdown) and plots (PNG) from runs.

Every per-episode CSV under the given folders (``kdqn-sumo run``/``train``/``eval`` outputs) is
one row of the summary: episodes, collision and arrival rates, average speed and its per-episode
standard deviation, reward, inspector overrides per episode and the MPC's fallback rate; training
runs also the same figures over their last 100 episodes (``last100_*``, the end of the training
curve). Runs with ``phase == train`` get a plot of their training curves (rolling over 100
episodes, the paper's "collisions per 100 episodes"), and when several training runs share a
mode, one plot overlays them (``compare_<mode>.png``, as the paper's Figs. 8 and 10). With
evaluation runs of two or more run folders (e.g. ``results/comparison/<algo>/<mode>/eval.csv``),
``eval_table.{csv,md}`` puts them side by side per mode: the paper's Table III.

A folder written by ``kdqn-sumo study`` (it holds ``study.json``) is aggregated over its seeds
instead (:mod:`kdqn_sumo.cli.aggregate`: ``summary.csv`` in long form with 95 % intervals,
``summary.md``, plots), into ``--out`` or, without it, into the study's folder; a warning names
cells made by older code than the checkout's. Several studies with ``--out`` make one report
of them side by side (:func:`kdqn_sumo.cli.aggregate.aggregate_studies`: e.g. the density
study's reference rows and the trained policies on one density axis). With ``--against REFERENCE`` (another study, e.g.
the floors) every policy is also compared with every reference policy on the same held-out
episodes (:mod:`kdqn_sumo.cli.paired`: ``paired.csv``, ``paired.md``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from kdqn_sumo.cli.plotting import CURVES, ROLLING, save_png
from kdqn_sumo.errors import UserError
from kdqn_sumo.io import atomic_open, atomic_write_text, ensure_writable_dir
from kdqn_sumo.world.metrics import CSV_COLUMNS

REQUIRED = {"algo", "mode", "phase", "episode", "collision", "arrived", "avg_speed_mps", "reward"}

if TYPE_CHECKING:
    import pandas as pd  # imported where used: `kdqn-sumo --help` needs no pandas


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dirs", nargs="+", type=Path, help="run folders (searched for per-episode CSVs)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for summary.csv, summary.md, *.png (a study: default its own folder)",
    )
    p.add_argument(
        "--against",
        type=Path,
        default=None,
        metavar="STUDY",
        help="a reference study (e.g. results/floors): also write paired.csv and paired.md, "
        "every policy minus every reference policy on the same held-out episodes",
    )


def find_runs(dirs: list[Path]) -> dict[str, pd.DataFrame]:
    """``{run name: per-episode frame}`` for every per-episode CSV under ``dirs``."""
    import pandas as pd

    runs: dict[str, pd.DataFrame] = {}
    for d in dirs:
        if not d.exists():
            raise UserError(f"no such run folder: {d}")
        files = [d] if d.is_file() else sorted(d.rglob("*.csv"))
        for f in files:
            try:
                df = pd.read_csv(f)
            except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
                raise UserError(f"malformed CSV {f}: {str(exc).splitlines()[0]}") from None
            if not REQUIRED <= set(df.columns):
                continue  # not a per-episode CSV (a summary, say)
            base = d if d.is_dir() else d.parent
            name = str(f.relative_to(base).with_suffix("")) if f != d else f.stem
            runs[f"{d.name}/{name}" if len(dirs) > 1 else name] = df
    if not runs:
        raise UserError(f"no per-episode CSV found under {', '.join(map(str, dirs))}")
    return runs


def summarise(name: str, df: pd.DataFrame) -> dict:
    solves = df["mpc_solves"].sum() if "mpc_solves" in df else 0
    row = {
        "run": name,
        "algo": ",".join(sorted(map(str, df["algo"].unique()))),
        "mode": ",".join(sorted(map(str, df["mode"].unique()))),
        "phase": ",".join(sorted(map(str, df["phase"].unique()))),
        "episodes": len(df),
        "collision_rate_pct": 100.0 * df["collision"].mean(),
        "arrival_rate_pct": 100.0 * df["arrived"].mean(),
        "avg_speed_mps": df["avg_speed_mps"].mean(),
        "speed_std_mps": df["speed_std_mps"].mean() if "speed_std_mps" in df else float("nan"),
        "mean_reward": df["reward"].mean(),
        "overrides_per_episode": df["inspector_overrides"].mean()
        if "inspector_overrides" in df
        else 0.0,
        "mpc_fallback_rate_pct": 100.0 * df["mpc_fallbacks"].sum() / solves
        if solves
        else float("nan"),
    }
    if "travel_time_s" in df:
        import pandas as pd

        row["mean_travel_time_s"] = pd.to_numeric(df["travel_time_s"], errors="coerce").mean()
    train = df[df["phase"] == "train"].sort_values("episode").tail(ROLLING)
    if len(train):
        row["last100_reward"] = train["reward"].mean()
        row["last100_collision_rate_pct"] = 100.0 * train["collision"].mean()
        row["last100_avg_speed_mps"] = train["avg_speed_mps"].mean()
    return row


def _label(run: str, mode: str) -> str:
    parts = run.split("/")
    return "/".join(parts[:-2]) if len(parts) >= 3 and parts[-2] == mode else run


def eval_table(table: pd.DataFrame) -> pd.DataFrame | None:
    """The paper's Table III from the evaluation runs: one row per run label (its folder, e.g.
    ``ppo`` or ``ppo-plain``), per mode the collision rate [%], arrival rate [%] and average
    speed [m/s]; None unless there are evaluation runs of at least two labels."""
    ev = table[table["phase"] == "eval"].copy()
    if ev.empty:
        return None
    # "<label>/<mode>/<csv>" (a comparison folder): the modes of one label share a row; any
    # other run is a row of its own. Settings of one algorithm (e.g. with and without the
    # safety layer) are different labels and stay apart.
    ev["label"] = [_label(name, mode) for name, mode in zip(ev["run"], ev["mode"], strict=True)]
    if ev["label"].nunique() < 2:
        return None
    wide = ev.pivot_table(
        index="label",
        columns="mode",
        values=["collision_rate_pct", "arrival_rate_pct", "avg_speed_mps"],
        aggfunc="mean",
    )
    metrics = ("collision_rate_pct", "arrival_rate_pct", "avg_speed_mps")
    modes = sorted(wide.columns.get_level_values(1).unique())
    wide = wide[[(m, mode) for mode in modes for m in metrics]]
    wide.columns = [f"{mode} {metric}" for metric, mode in wide.columns]
    return wide.reset_index()


def markdown(table: pd.DataFrame) -> str:
    cols = list(table.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in table.iterrows():
        cells = [f"{v:.2f}" if isinstance(v, float) else str(v) for v in r]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _curves(runs: dict[str, pd.DataFrame], title: str, path: Path) -> Path:
    """One figure of the rolling training curves of ``runs`` (one line each), saved to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    for label, df in runs.items():
        df = df[df["phase"] == "train"].sort_values("episode")
        roll = df[[c for c, _ in CURVES]].rolling(ROLLING, min_periods=1).mean()
        for ax, (col, _) in zip(axes, CURVES, strict=True):
            ax.plot(df["episode"], roll[col], label=label, linewidth=1.2)
    for ax, (_, name) in zip(axes, CURVES, strict=True):
        ax.set_xlabel("episode")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    if len(runs) > 1:
        axes[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return save_png(fig, path)


def plot_training(name: str, df: pd.DataFrame, out: Path) -> Path:
    return _curves({name: df}, name, out / (name.replace("/", "__") + ".png"))


def plot_comparisons(runs: dict[str, pd.DataFrame], out: Path) -> list[Path]:
    """Per mode with two or more training runs: their curves overlaid, labelled by run."""
    by_mode: dict[str, dict[str, pd.DataFrame]] = {}
    for name, df in runs.items():
        train = df[df["phase"] == "train"]
        for mode in sorted(map(str, train["mode"].unique())):
            by_mode.setdefault(mode, {})[name] = train[train["mode"] == mode]
    return [
        _curves(group, f"training, {mode} mode", out / f"compare_{mode.replace('/', '_')}.png")
        for mode, group in sorted(by_mode.items())
        if len(group) > 1
    ]


def main(args: argparse.Namespace) -> int:
    import pandas as pd

    dirs = list(args.dirs)
    studies = [d for d in dirs if (d / "study.json").is_file()]
    if studies:
        return _report_studies(dirs, studies, args.out, args.against)
    if args.against is not None:
        raise UserError("--against compares studies: give a study folder (with study.json)")
    if args.out is None:
        raise UserError("--out is required unless every folder is a study")
    runs = find_runs(dirs)
    out = ensure_writable_dir(args.out)
    table = pd.DataFrame([summarise(n, df) for n, df in runs.items()])
    with atomic_open(out / "summary.csv", "w", encoding="utf-8", newline="") as fh:
        table.to_csv(fh, index=False, float_format="%.4f")
    atomic_write_text(out / "summary.md", markdown(table))
    plots = [plot_training(n, df, out) for n, df in runs.items() if (df["phase"] == "train").any()]
    plots += plot_comparisons(runs, out)
    compared = eval_table(table)
    if compared is not None:
        with atomic_open(out / "eval_table.csv", "w", encoding="utf-8", newline="") as fh:
            compared.to_csv(fh, index=False, float_format="%.4f")
        atomic_write_text(out / "eval_table.md", markdown(compared))
    print(markdown(table), end="")
    print(f"wrote {out / 'summary.csv'}, {out / 'summary.md'} and {len(plots)} plot(s)")
    return 0


def _report_studies(
    dirs: list[Path], studies: list[Path], out: Path | None, against: Path | None = None
) -> int:
    from kdqn_sumo.cli.aggregate import aggregate_study
    from kdqn_sumo.cli.paired import write_paired

    if against is not None and not (against / "study.json").is_file():
        raise UserError(f"--against {against}: not a study folder (no study.json)")

    if len(studies) != len(dirs):
        others = ", ".join(str(d) for d in dirs if d not in studies)
        raise UserError(f"study folders cannot be mixed with run folders ({others})")
    if out is not None and len(studies) > 1:  # one report of them all, side by side
        from kdqn_sumo.cli.aggregate import aggregate_studies

        if against is not None:
            raise UserError("--against pairs one study with its reference: give one study")
        dest = ensure_writable_dir(out)
        paths = aggregate_studies(studies, dest)
        print((dest / "summary.md").read_text(encoding="utf-8"), end="")
        print(f"wrote {', '.join(str(p) for p in paths)}")
        return 0
    for study in studies:
        dest = ensure_writable_dir(out) if out is not None else study
        paths = aggregate_study(study, dest)
        print((dest / "summary.md").read_text(encoding="utf-8"), end="")
        if against is not None:
            paths += write_paired(study, against, dest)
            print((dest / "paired.md").read_text(encoding="utf-8"), end="")
        print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


__all__ = ["CSV_COLUMNS", "find_runs", "summarise"]
