"""Is the world right from its first step? SUMO's own files, read over many episodes.

    python scripts/start_check.py --mode hard --episodes 1000 --seed 0 --out results/start/hard
    python scripts/start_check.py --mode normal --hdvs 24 --merge-rate 576 --world physical \\
        --episodes 50 --seed 0 --out results/start/L8_physical

Runs the episodes with SUMO's outputs and warnings on (``sumo_output_dir``: collision and fcd
output, SUMO's message log), each episode's files read as it ends and then deleted, and writes to
``--out``:

* ``summary.json``: over all episodes, SUMO's distinct HDV-HDV collisions (from its collision
  files) in the warm-up (up to the ego's first decision) and after, the env's count
  (``info["hdv_collisions"]``, the CSV's column) and whether the two agree episode by episode;
  the highest speed of any HDV and of the ego, and the fcd records over their lane's limit;
  SUMO's warnings (emergency braking, emergency stops, collisions, teleports) in the warm-up and
  after; the quantiles of the circulating HDVs' speeds and gaps at the ego's first decision;
* ``start_states.csv``: every circulating HDV at the ego's first decision: its speed and its
  bumper-to-bumper gap to the vehicle ahead;
* ``episodes.csv``: per episode, the counts above;
* ``warnings.txt``: SUMO's warnings of every kind, prefixed with the episode;
* ``start_states.png``: those speeds against those gaps, beside IDM's equilibrium speed for the
  gap (at 17, 20 and 23 m/s of desired speed: where a ring in steady flow would be).

The ego is SUMO's own driver (``--policy idm``) or always FASTER through the safety layer
(``--policy faster``). Same arguments, same files.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
from tqdm import tqdm

from kdqn_sumo.cli.provenance import code_version
from kdqn_sumo.env import SUMO_LOG_SUFFIX, EnvConfig, RoundaboutEnv
from kdqn_sumo.io import atomic_write_text
from kdqn_sumo.world import sumo_outputs as so
from kdqn_sumo.world.idm import IdmConfig, idm_acceleration
from kdqn_sumo.world.records import Action
from kdqn_sumo.world.scenario import HDV_DRIVERS
from kdqn_sumo.world.sumo_adapter import EGO_ID

QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)


def _quantiles(values: list[float]) -> dict[str, float]:
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return {}
    qs = np.quantile(finite, QUANTILES)
    return {f"q{int(q * 100):02d}": round(float(v), 3) for q, v in zip(QUANTILES, qs, strict=True)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mode", default="hard", choices=("normal", "hard"))
    p.add_argument("--world", default="paper", choices=("paper", "physical"))
    p.add_argument("--hdv-driver", default="paper", choices=tuple(HDV_DRIVERS))
    p.add_argument("--hdvs", type=int, default=None)
    p.add_argument("--merge-rate", type=float, default=None, help="veh/h per entrance")
    p.add_argument("--policy", default="idm", choices=("idm", "faster"))
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    if args.episodes < 1:
        print("error: --episodes must be >= 1", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="start_check_"))
    cfg = EnvConfig(
        mode=args.mode,
        world=args.world,
        hdv_driver=args.hdv_driver,
        hdvs=args.hdvs,
        merge_rate_veh_h=args.merge_rate,
        ego_driver="sumo" if args.policy == "idm" else "agent",
        sumo_output_dir=str(work),
    )
    env = RoundaboutEnv(config=cfg)
    limits = {lid: info.max_speed for lid, info in env.adapter.lanes.items()}
    rng = np.random.default_rng(args.seed)
    seeds = rng.integers(2**31 - 1, size=args.episodes)
    rows, states, warning_lines = [], [], []
    totals = {"hdv_max_speed_mps": 0.0, "ego_max_speed_mps": 0.0}

    def read(ep: int, seed: int, t0: float, info: dict) -> None:
        """Episode ``ep``'s files (complete once SUMO has loaded the next one or closed)."""
        prefix = Path(info["output_prefix"])
        recs = so.collisions(Path(f"{prefix}_collision.xml"))
        fcd = list(so.fcd_records(Path(f"{prefix}_fcd.xml")))
        over = so.over_limit(iter(fcd), limits)
        warns = so.warnings(Path(f"{prefix}{SUMO_LOG_SUFFIX}"))
        hdv_v = max((r.speed for r in fcd if r.id != EGO_ID), default=0.0)
        ego_v = max((r.speed for r in fcd if r.id == EGO_ID), default=0.0)
        totals["hdv_max_speed_mps"] = max(totals["hdv_max_speed_mps"], hdv_v)
        totals["ego_max_speed_mps"] = max(totals["ego_max_speed_mps"], ego_v)
        row = {
            "episode": ep,
            "episode_seed": seed,
            "first_decision_sumo_s": t0,
            "hdv_collisions_file": so.hdv_collisions(recs),
            "hdv_collisions_warmup": so.hdv_collisions(recs, until=t0),
            "hdv_collisions_env": int(info["hdv_collisions"]),
            "ego_collision": int(bool(info["collision"])),
            "hdv_max_speed_mps": round(hdv_v, 3),
            "ego_max_speed_mps": round(ego_v, 3),
            "hdv_over_limit": sum(r.id != EGO_ID for r in over),
            "ego_over_limit": sum(r.id == EGO_ID for r in over),
        }
        for kind in (*so.WARNING_KINDS, "other"):
            row[f"{kind}_warmup"] = sum(w.kind == kind and w.time <= t0 for w in warns)
            row[f"{kind}_later"] = sum(w.kind == kind and not w.time <= t0 for w in warns)
        rows.append(row)
        warning_lines.extend(f"ep{ep:05d} {w.text}" for w in warns)
        for f in work.glob(f"{prefix.name}_*"):
            f.unlink()

    pending = None
    try:
        for ep, seed in enumerate(tqdm(seeds, desc=f"start {args.mode}", unit="ep")):
            _, info = env.reset(seed=int(seed))
            if pending is not None:
                read(*pending)
            t0 = float(info["sumo_time_s"])  # the ego's first decision, in SUMO's time
            prefix = info["output_prefix"]
            for vid in env.adapter.vehicle_ids():
                if vid != EGO_ID and vid.startswith("hdv"):
                    v, gap = env.adapter.speed_and_gap(vid)
                    states.append((ep, vid, round(v, 3), round(gap, 3)))
            done = False
            while not done:
                _, _, term, trunc, info = env.step(int(Action.FASTER))
                done = term or trunc
            pending = (ep, int(seed), t0, {**info, "output_prefix": prefix})
        env.close()  # SUMO writes the last episode's files out
        read(*pending)
    finally:
        env.close()
        shutil.rmtree(work, ignore_errors=True)
    _write(args, rows, states, warning_lines, totals)
    return 0


def _write(args, rows, states, warning_lines, totals) -> None:
    out: Path = args.out
    keys = [k for k in rows[0] if k not in ("episode", "episode_seed", "first_decision_sumo_s")]
    sums = {k: int(sum(r[k] for r in rows)) for k in keys if not k.endswith("_speed_mps")}
    summary = {
        "command": "python scripts/start_check.py " + " ".join(sys.argv[1:]),
        "commit": code_version(),
        "mode": args.mode,
        "world": args.world,
        "hdv_driver": args.hdv_driver,
        "hdvs": args.hdvs,
        "merge_rate_veh_h": args.merge_rate,
        "policy": args.policy,
        "episodes": len(rows),
        "seed": args.seed,
        "env_count_equals_file": all(
            r["hdv_collisions_env"] == r["hdv_collisions_file"] for r in rows
        ),
        "episodes_with_hdv_collisions": sum(r["hdv_collisions_file"] > 0 for r in rows),
        **{k: round(v, 3) for k, v in totals.items()},
        "totals": sums,
        "start_speed_mps": _quantiles([s[2] for s in states]),
        "start_gap_m": _quantiles([s[3] for s in states]),
        "start_time_headway_s": _quantiles([s[3] / s[2] for s in states if s[2] > 0.5]),
        "start_hdvs": len(states),
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    for name, header, data in (
        ("episodes.csv", list(rows[0]), [list(r.values()) for r in rows]),
        ("start_states.csv", ["episode", "id", "speed_mps", "gap_m"], states),
    ):
        buf = [",".join(header)] + [",".join(map(str, r)) for r in data]
        atomic_write_text(out / name, "\n".join(buf) + "\n")
    atomic_write_text(out / "warnings.txt", "".join(f"{w}\n" for w in warning_lines))
    if states:
        _plot(states, out / "start_states.png", f"{args.mode}, {args.world} world, {len(rows)} ep.")
    print(json.dumps(summary, indent=2))


def _equilibrium_speed(gap: float, desired: float, idm: IdmConfig) -> float:
    """IDM's steady-state speed [m/s] at a bumper gap [m]: the root of a(v, gap, v) = 0."""
    lo, hi = 0.0, desired
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if idm_acceleration(mid, desired, gap, mid, idm) > 0 else (lo, mid)
    return lo


def _plot(states: list[tuple], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    idm = IdmConfig()
    speeds = np.array([s[2] for s in states])
    gaps = np.array([s[3] for s in states])
    free = ~np.isfinite(gaps)
    fig, (ax, hx) = plt.subplots(1, 2, figsize=(10, 4), width_ratios=(2, 1))
    ax.scatter(np.minimum(gaps, 150.0), speeds, s=4, alpha=0.3, label="circulating HDVs")
    grid = np.linspace(1.5, 150.0, 200)
    for v0 in (17.0, 20.0, 23.0):
        ax.plot(grid, [_equilibrium_speed(g, v0, idm) for g in grid], lw=1,
                label=f"IDM equilibrium, v0 = {v0:g} m/s")  # fmt: skip
    ax.set_xlabel("gap to the vehicle ahead [m] (bumper to bumper; none within 200 m: 150)")
    ax.set_ylabel("speed [m/s]")
    ax.set_xlim(0, 155)
    ax.set_ylim(0, 25)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(f"at the ego's first decision ({title})", fontsize=9)
    hx.hist(speeds, bins=np.arange(0, 25.5, 1.0), orientation="horizontal")
    hx.set_ylim(0, 25)
    hx.set_xlabel(f"HDVs ({int(free.sum())} with no vehicle ahead within 200 m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
