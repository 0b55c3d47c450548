"""``kdqn-sumo capacity``: the roundabout's entry capacity in SUMO beside HCM 2010's curves.

For every world, HDV driver, circulating demand and seed, one run of SUMO's own binary (a
separate process: ``--workers`` run side by side) on HDVs only (:mod:`kdqn_sumo.world.capacity`):
one entrance saturated, the circulating flow in front of it at the demand asked for, E1 loops at
the yield line and on the ring. Written into ``--out`` at the end, atomically (an interrupted or
failed run leaves nothing behind; a full default run takes a few minutes, so there is no
resume):

* ``capacity.csv``: every run and entry lane: the measured circulating flow and the entry flow
  [veh/h], SUMO's collisions, warnings and insertion backlog at the end;
* ``summary.csv`` and ``summary.md``: means and Student-t 95 % intervals over seeds, HCM's
  capacity at the measured circulating flow, the ratio SUMO / HCM;
* ``capacity.png``: entry capacity per lane against circulating flow, beside HCM's curves;
* ``run.json``: the command line, the seeds, the commit, SUMO's version.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

from kdqn_sumo.errors import UserError
from kdqn_sumo.io import (
    atomic_write_bytes,
    atomic_write_text,
    check_creatable_dir,
    ensure_writable_dir,
)
from kdqn_sumo.world import capacity as cap

RUN_COLUMNS = (
    "world", "hdv_driver", "seed", "circulating_demand_veh_h", "circulating_veh_h", "lane",
    "entry_veh_h", "collisions", "sumo_warnings", "insertion_backlog_end",
)  # fmt: skip
RUN_TIMEOUT_S = 600.0  # [s] wall time of one SUMO run before it counts as failed
_WARNING = re.compile(r"^Warning: ", re.MULTILINE)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument(
        "--seeds", type=int, nargs="+", default=[0, 1, 2], metavar="S",
        help="SUMO seeds, one run each per point (default 0 1 2)",
    )  # fmt: skip
    p.add_argument(
        "--world", nargs="+", default=["paper"], metavar="W",
        help="paper (default) and/or physical: the network measured",
    )  # fmt: skip
    p.add_argument(
        "--hdv-driver", nargs="+", default=["paper"], metavar="D",
        help="the HDVs' drivers: paper (default) and/or calibrated (HDV_DRIVERS)",
    )  # fmt: skip
    p.add_argument(
        "--flows", type=float, nargs="+", default=None, metavar="Q",
        help="circulating demands [veh/h] (default 0 200 ... 1800)",
    )  # fmt: skip
    p.add_argument(
        "--warmup", type=float, default=cap.CapacityConfig().warmup_s,
        help="simulated seconds before counting (default 600)",
    )  # fmt: skip
    p.add_argument(
        "--measure", type=float, default=cap.CapacityConfig().measure_s,
        help="simulated seconds counted per run (default 3600)",
    )  # fmt: skip
    p.add_argument(
        "--period", type=float, default=cap.CapacityConfig().period_s,
        help="E1 aggregation period [s]; warm-up and measurement are multiples (default 300)",
    )  # fmt: skip
    p.add_argument("--workers", type=int, default=1, help="SUMO processes at once (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


@dataclass(frozen=True, slots=True)
class Job:
    world: str
    driver: str
    circulating_veh_h: float
    seed: int


def _config(args: argparse.Namespace) -> cap.CapacityConfig:
    kw = {"warmup_s": args.warmup, "measure_s": args.measure, "period_s": args.period}
    if args.flows is not None:
        kw["circulating_veh_h"] = tuple(args.flows)
    try:
        return replace(cap.CapacityConfig(), **kw)
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _check(args: argparse.Namespace) -> None:
    from kdqn_sumo.world.scenario import HDV_DRIVERS
    from sumo_net.generate import WORLDS

    for w in args.world:
        if w not in WORLDS:
            raise UserError(f"unknown world {w!r} (expected one of: {', '.join(WORLDS)})")
    for d in args.hdv_driver:
        if d not in HDV_DRIVERS:
            raise UserError(f"unknown HDV driver {d!r} (expected one of: {', '.join(HDV_DRIVERS)})")
    if args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    if any(s < 0 for s in args.seeds):
        raise UserError("--seeds must be >= 0")
    if len(set(args.seeds)) != len(args.seeds):
        raise UserError("--seeds must differ")


def _check_out(path: Path) -> None:
    """Fail before any run, creating nothing, if ``path`` cannot become a writable folder: the
    nearest existing ancestor must take a new folder (a real probe: ``os.access`` says yes to
    root everywhere, even under /proc)."""
    path = check_creatable_dir(path)
    probe = path
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".probe.", dir=probe))
    except OSError as exc:
        raise UserError(f"cannot create or write {path}: {exc.strerror or exc}") from None


def run_one(job: Job, cfg: cap.CapacityConfig) -> list[dict[str, object]]:
    """One SUMO run: the rows of ``capacity.csv`` for both entry lanes."""
    import sumolib

    from kdqn_sumo.env import EnvConfig
    from kdqn_sumo.world.scenario import HDV_DRIVERS, scenario_for

    env = EnvConfig(world=job.world)
    geo = env.geometry
    net = env.net_path
    lanes = [*cap.entry_lanes(cfg).values(), *cap.circulating_lanes(cfg, geo)]
    with tempfile.TemporaryDirectory(prefix="kdqn_capacity_") as tmp:
        d = Path(tmp)
        routes, adds = d / "capacity.rou.xml", d / "e1.add.xml"
        e1, col, summ = d / "e1.xml", d / "collision.xml", d / "summary.xml"
        routes.write_text(
            cap.demand_xml(
                cfg, job.circulating_veh_h, scenario_for("normal"), geo, env.idm,
                HDV_DRIVERS[job.driver],
            )
        )  # fmt: skip
        adds.write_text(cap.detectors_xml(cfg, geo, cap.lane_lengths(net, lanes), e1.name))
        argv = [
            sumolib.checkBinary("sumo"), "-n", str(net), "-r", str(routes), "-a", str(adds),
            "--begin", "0", "--end", f"{cfg.end_s:g}", "--step-length", f"{cfg.step_length:g}",
            "--step-method.ballistic", "true", "--seed", str(job.seed),
            "--collision.check-junctions", "true", "--collision.action", "warn",
            "--collision.mingap-factor", "0", "--time-to-teleport", "-1",
            "--default.speeddev", "0", "--collision-output", str(col),
            "--summary-output", str(summ), "--summary-output.period", f"{cfg.period_s:g}",
            "--no-step-log", "true", "--duration-log.disable", "true",
            "--xml-validation", "never",
        ]  # fmt: skip
        try:
            proc = subprocess.run(
                argv, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, cwd=d
            )
        except subprocess.TimeoutExpired:
            raise UserError(f"SUMO took over {RUN_TIMEOUT_S:g} s on {job}") from None
        if proc.returncode != 0:
            last = (proc.stderr.strip().splitlines() or ["(no message)"])[-1]
            raise UserError(f"SUMO failed on {job}: {last}")
        counts = cap.e1_counts(e1, cfg.warmup_s, cfg.end_s)
        entry, circ = cap.entry_flows(cfg, geo, counts)
        collisions = len(ET.parse(col).getroot().findall("collision"))
        steps = ET.parse(summ).getroot().findall("step")
        backlog = int(steps[-1].get("waiting")) if steps else 0
    warnings = len(_WARNING.findall(proc.stdout + proc.stderr))
    return [
        {
            "world": job.world,
            "hdv_driver": job.driver,
            "seed": job.seed,
            "circulating_demand_veh_h": job.circulating_veh_h,
            "circulating_veh_h": circ,
            "lane": lane,
            "entry_veh_h": entry[lane],
            "collisions": collisions,
            "sumo_warnings": warnings,
            "insertion_backlog_end": backlog,
        }  # fmt: skip
        for lane in ("left", "right")
    ]


def _csv_text(rows: list[dict[str, object]], columns: tuple[str, ...]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def plot_png(summary: list[dict[str, object]], rows: list[dict[str, object]]) -> bytes:
    """Entry capacity per lane [veh/h] against the measured circulating flow, SUMO's mean and
    interval per point (and every run, faint) beside HCM 2010's curve; one panel per lane."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True)
    series = sorted({(str(r["world"]), str(r["hdv_driver"])) for r in summary})
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:olive"]
    vmax = max(max(float(r["circulating_veh_h"]) for r in rows), 1800.0) * 1.05
    for ax, lane in zip(axes, ("left", "right"), strict=True):
        vc = [vmax * i / 200 for i in range(201)]
        ax.plot(vc, [cap.hcm_capacity(lane, v) for v in vc], "k-", lw=2,
                label=f"HCM 2010: 1130 exp(-{cap.HCM_B[lane]:g} $v_c$)")  # fmt: skip
        for (world, driver), colour in zip(series, colours, strict=False):
            pts = [r for r in summary if (r["world"], r["hdv_driver"], r["lane"]) ==
                   (world, driver, lane)]  # fmt: skip
            runs = [r for r in rows if (r["world"], r["hdv_driver"], r["lane"]) ==
                    (world, driver, lane)]  # fmt: skip
            ax.scatter([float(r["circulating_veh_h"]) for r in runs],
                       [float(r["entry_veh_h"]) for r in runs], s=8, color=colour, alpha=0.3,
                       lw=0)  # fmt: skip
            x = [float(r["circulating_veh_h"]) for r in pts]
            y = [float(r["entry_veh_h"]) for r in pts]
            err = [
                [
                    max(0.0, yi - float(r["entry_ci95_low"]))
                    if math.isfinite(float(r["entry_ci95_low"]))
                    else 0.0
                    for yi, r in zip(y, pts, strict=True)
                ],
                [
                    max(0.0, float(r["entry_ci95_high"]) - yi)
                    if math.isfinite(float(r["entry_ci95_high"]))
                    else 0.0
                    for yi, r in zip(y, pts, strict=True)
                ],
            ]
            ax.errorbar(x, y, yerr=err, fmt="o-", color=colour, ms=4, capsize=3,
                        label=f"SUMO, {world} world, {driver} driver")  # fmt: skip
        ax.set_title(f"{lane} entry lane")
        ax.set_xlabel("circulating flow in front of the entry, measured [veh/h]")
        ax.set_xlim(0, vmax)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[0].set_ylabel("entry capacity [veh/h per lane]")
    n = max(int(r["n_seeds"]) for r in summary)
    fig.suptitle(f"Two-lane entry to a two-lane ring: SUMO (mean and 95 % interval over {n} "
                 "seeds; dots: runs) against HCM 2010", fontsize=11)  # fmt: skip
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def _sumo_version() -> str:
    import sumolib

    try:
        out = subprocess.run([sumolib.checkBinary("sumo"), "--version"], capture_output=True,
                             text=True, timeout=30).stdout  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (out.splitlines() or ["unknown"])[0]


def main(args: argparse.Namespace) -> int:
    cfg = _config(args)
    _check(args)
    _check_out(args.out)
    jobs = [
        Job(w, d, q, s)
        for w in args.world
        for d in args.hdv_driver
        for q in cfg.circulating_veh_h
        for s in args.seeds
    ]
    from tqdm import tqdm

    from kdqn_sumo.cli.provenance import code_version

    commit = code_version()  # of the code as the runs start
    t0 = time.monotonic()
    results: dict[Job, list[dict[str, object]]] = {}
    bar = tqdm(total=len(jobs), unit="run", desc="capacity", disable=args.no_progress,
               file=sys.stderr)  # fmt: skip
    with ThreadPoolExecutor(max_workers=args.workers) as pool:
        futures = {pool.submit(run_one, j, cfg): j for j in jobs}
        try:
            for fut in futures:  # in order; the pool runs them side by side
                results[futures[fut]] = fut.result()
                bar.update(1)
        except BaseException:
            for f in futures:
                f.cancel()
            raise
        finally:
            bar.close()
    rows = [r for j in jobs for r in results[j]]
    summary = cap.summarise(rows)

    record = {
        "argv": shlex.join(["kdqn-sumo", *sys.argv[1:]]) if sys.argv[1:2] == ["capacity"]
        else None,
        "worlds": args.world, "hdv_drivers": args.hdv_driver, "seeds": args.seeds,
        "circulating_demand_veh_h": list(cfg.circulating_veh_h),
        "entry_demand_veh_h_per_lane": cfg.entry_demand_veh_h, "warmup_s": cfg.warmup_s,
        "measure_s": cfg.measure_s, "period_s": cfg.period_s, "step_length_s": cfg.step_length,
        "hcm": {"edition": cap.HCM_EDITION, "A_veh_h": cap.HCM_A, "B_h_per_veh": cap.HCM_B},
        "commit": commit, "sumo": _sumo_version(),
        "wall_seconds": round(time.monotonic() - t0, 1), "runs": len(jobs),
    }  # fmt: skip
    out = ensure_writable_dir(args.out)
    atomic_write_text(out / "capacity.csv", _csv_text(rows, RUN_COLUMNS))
    atomic_write_text(out / "summary.csv", _csv_text(summary, cap.SUMMARY_COLUMNS))
    atomic_write_text(out / "summary.md", cap.summary_markdown(summary))
    atomic_write_bytes(out / "capacity.png", plot_png(summary, rows))
    atomic_write_text(out / "run.json", json.dumps(record, indent=2) + "\n")
    print(cap.summary_markdown(summary), end="")
    total_col = sum(int(r["collisions"]) for r in rows) // 2
    print(f"{len(jobs)} runs, {total_col} collisions in SUMO's output; wrote {out}/capacity.csv, "
          "summary.csv, summary.md, capacity.png, run.json")  # fmt: skip
    return 0
