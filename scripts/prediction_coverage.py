"""How well the action inspector's prediction covers what SUMO's HDVs really did (issue 30, 7).

    python scripts/prediction_coverage.py --modes normal hard --episodes 30 --seed 0 \
        --policy faster --out results/prediction_coverage

Runs held-out episodes (``episode_seed(seed, i, held_out=True)``) of a fixed policy through the
whole safety layer (the default env). At every decision, before ``env.step``, it builds the
prediction the layer is about to make (a :class:`~kdqn_sumo.safety.prediction.Forecast` of the
same ego and neighbours with the layer's own configuration: the same neighbours within D_safe,
the same hypotheses, sampled at the same instants) and keeps every neighbour's hypotheses. After
the episodes it reads where those HDVs really were from SUMO's fcd output (every vehicle every
0.1 s step; the episodes run with ``sumo_output_dir`` in a temporary folder) and measures each
(decision, neighbour) pair as :mod:`kdqn_sumo.safety.coverage` defines: covered if at every
instant of the horizon the actual centre lies within the inspector's margin box of some
hypothesis, and by how much it left it.

Writes ``pairs.csv`` (one row a pair) and ``summary.md`` to ``--out`` (each atomically). Nothing
in the env or the layer changes: the measurement only reads.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import gymnasium as gym  # noqa: E402

import kdqn_sumo  # noqa: E402
from kdqn_sumo.cli.run import make_policy  # noqa: E402
from kdqn_sumo.io import atomic_write_text, ensure_writable_dir  # noqa: E402
from kdqn_sumo.learning.learner import episode_seed  # noqa: E402
from kdqn_sumo.safety.config import InspectorConfig  # noqa: E402
from kdqn_sumo.safety.coverage import (  # noqa: E402
    ROAD_PARTS,
    actual_centres,
    headings,
    markdown_table,
    pair_coverage,
    predicted,
    read_tracks,
    road_part,
    summarise,
)
from kdqn_sumo.safety.prediction import Forecast  # noqa: E402
from kdqn_sumo.world.sumo_adapter import EGO_ID  # noqa: E402

POLICIES = ("faster", "keep-right", "random")
FIELDS = (
    "mode", "episode", "episode_seed", "decision", "time_s", "n_neighbours", "vehicle", "part", "lane", "road",
    "speed", "accel", "exit_known", "n_hyps", "kinds", "dist_m", "min_dist_m", "n_instants",
    "complete", "covered", "excess_m", "err_max_m", "err0_m", "worst_t_s", "worst_kind",
    "along_m", "across_m", "first_out_s", "end_reason",
)  # fmt: skip
N_WORST = 12
HORIZONS = (0.5, 1.0, 2.0, 3.0, 4.0)  # [s] coverage up to these instants


def run_mode(
    mode: str, episodes: int, seed: int, policy: str, tmp: Path, leader_reach: float = 0.0
) -> list[dict]:
    """Every (decision, neighbour) pair of ``episodes`` held-out episodes in ``mode``."""
    out_dir = tmp / mode
    out_dir.mkdir()
    _, act, extra, check = make_policy(policy, seed)
    if leader_reach:
        extra = {**extra, "inspector_config": InspectorConfig(leader_reach=leader_reach)}
    env = gym.make(kdqn_sumo.ENV_ID, mode=mode, sumo_output_dir=str(out_dir), **extra)
    check(env)
    u = env.unwrapped
    cfg = u.inspector_config
    margin = (cfg.margin_longitudinal, cfg.margin_lateral)
    kept = []  # per episode: (index, seed, fcd path, end reason, decisions)
    try:
        for i in range(episodes):
            s = episode_seed(seed, i, held_out=True)
            obs, info = env.reset(seed=s)
            decisions = []
            done, d = False, 0
            while not done:
                ego = u.ego_state
                fc = Forecast(ego, u.neighbour_states, u.geo, cfg)  # the layer's, made again
                decisions.append((d, u.adapter.output_time, ego, fc.t, len(fc.nbs), predicted(fc)))
                obs, _, terminated, truncated, step_info = env.step(act(obs, env))
                done = terminated or truncated
                d += 1
            end = step_info.get("end_reason", "")
            kept.append((i, s, Path(f"{info['output_prefix']}_fcd.xml"), end, decisions))
            print(f"{mode} episode {i}: {d} decisions, {end}", file=sys.stderr, flush=True)
    finally:
        env.close()  # (SUMO writes the last episode's fcd file out)

    rows = []
    for i, s, fcd, end, decisions in kept:
        ids = {vid for *_, preds in decisions for vid in preds} | {EGO_ID}
        tracks = read_tracks(fcd, ids)
        ego_track = tracks[EGO_ID]
        for d, t0, ego, t, n_nbs, preds in decisions:
            tq = t0 + t
            ego_u = headings(ego_track, tq)
            ego_c = actual_centres(ego_track, tq, ego, cfg)
            for vid, pred in preds.items():
                nb = pred.vehicle
                track = tracks.get(vid)
                if track is None:
                    raise RuntimeError(f"{fcd}: no track of {vid}")
                actual = actual_centres(track, tq, nb, cfg)
                pc = pair_coverage(pred, t, actual, ego_u, margin)
                gap = np.abs(actual - ego_c)
                rows.append(
                    {
                        "mode": mode, "episode": i, "episode_seed": s, "decision": d,
                        "time_s": round(t0, 2), "n_neighbours": n_nbs, "vehicle": vid,
                        "part": road_part(track.lane_at(t0)), "lane": track.lane_at(t0),
                        "road": str(nb.road), "speed": round(nb.speed, 3),
                        "accel": round(nb.accel, 3), "exit_known": nb.exit_arm is not None,
                        "n_hyps": len(pred.kinds), "kinds": "+".join(pred.kinds),
                        "dist_m": round(ego.distance_to(nb), 3),
                        "min_dist_m": round(float(np.nanmin(gap)), 3) if pc.n_instants else "",
                        "n_instants": pc.n_instants, "complete": pc.n_instants == len(t),
                        "covered": pc.covered, "excess_m": round(pc.excess_m, 3),
                        "err_max_m": round(pc.err_max_m, 3),
                        "err0_m": round(float(np.min(np.abs(actual[0] - pred.z[:, 0]))), 3),
                        "worst_t_s": pc.worst_t_s, "worst_kind": pc.worst_kind,
                        "along_m": round(pc.along_m, 3), "across_m": round(pc.across_m, 3),
                        "first_out_s": pc.first_out_s,
                        "end_reason": end,
                    }
                )  # fmt: skip
        fcd.unlink()  # (a few MB each)
    return rows


def _cause(r: dict, margin: tuple[float, float]) -> str:
    """What the worst instant of an uncovered pair got wrong: the speed along the path, the
    path itself (across it), or both."""
    lon = abs(float(r["along_m"])) > margin[0]
    lat = abs(float(r["across_m"])) > margin[1]
    return "both" if lon and lat else ("along" if lon else "across")


def summary_md(rows: list[dict], modes: list[str], args: argparse.Namespace, margin) -> str:
    cmd = "python scripts/prediction_coverage.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
    except OSError:
        commit = ""
    seeds = [episode_seed(args.seed, i, held_out=True) for i in range(args.episodes)]
    out = [
        "# Prediction coverage: the inspector's hypotheses against what SUMO's HDVs did\n",
        f"Command: `{cmd}`" + (f" (commit {commit})" if commit else "") + "\n",
        f"Policy `{args.policy}`, run seed {args.seed}, held-out episodes 0-{args.episodes - 1}"
        f" (SUMO seeds `episode_seed({args.seed}, i, held_out=True)`: "
        f"{', '.join(map(str, seeds[:5]))}{', ...' if len(seeds) > 5 else ''}), "
        "the whole safety layer (the default env).\n",
        "A pair is one neighbour (within D_safe) at one decision. Covered: at every instant of "
        "the horizon (0-4 s every 0.25 s) the HDV's actual centre is within the inspector's "
        f"margin box ({margin[0]} m along the ego, {margin[1]} m across it) of one of its "
        "hypotheses' predicted centres; excess: how far [m] outside that box at the worst "
        "instant; err: the Euclidean distance to the nearest hypothesis, the largest over the "
        "instants. "
        "Part: where the HDV was at the decision. *Complete*: the pairs whose whole horizon "
        "SUMO's output holds (the episode had not ended, the HDV was still in the network).\n",
    ]
    for mode in modes:
        mine = [r for r in rows if r["mode"] == mode]
        complete = [r for r in mine if r["complete"]]
        close = [r for r in complete if r["min_dist_m"] != "" and float(r["min_dist_m"]) < 15.0]
        n_dec = len({(r["episode"], r["decision"]) for r in mine})
        out.append(f"## {mode}\n")
        out.append(
            f"{len({r['episode'] for r in mine})} episodes with a neighbour, {n_dec} decisions "
            f"with one, {len(mine)} pairs, {len(complete)} complete.\n"
        )
        for title, sel in (
            ("Complete pairs", complete),
            ("Complete pairs that came within 15 m of the ego (centres)", close),
            ("All pairs, the truncated ones included", mine),
        ):
            out.append(f"{title}:\n")
            out.append(markdown_table(summarise(sel)))
        out.append(
            "Complete pairs still covered up to t after the decision (every instant up to t "
            "within the margin):\n"
        )
        out.append("| part | " + " | ".join(f"{h:g} s" for h in HORIZONS) + " |")
        out.append("|---|" + "---:|" * len(HORIZONS))
        for part in (*ROAD_PARTS, "all"):
            sel = [r for r in complete if part == "all" or r["part"] == part]
            if sel:
                pct = [100.0 * sum(float(r["first_out_s"]) > h for r in sel) / len(sel)
                       for h in HORIZONS]  # fmt: skip
                out.append(f"| {part} | " + " | ".join(f"{p:.1f} %" for p in pct) + " |")
        out.append("")
        miss = [r for r in complete if not r["covered"]]
        if miss:
            causes = {}
            for r in miss:
                key = (r["part"], _cause(r, margin), r["worst_kind"])
                causes[key] = causes.get(key, 0) + 1
            out.append(
                "Uncovered complete pairs by part, what the worst instant got wrong (by more "
                "than the margin, along the nearest hypothesis' path: its speed; across it: its "
                "path) and that hypothesis:\n"
            )
            out.append("| part | wrong | nearest hypothesis | pairs |\n|---|---|---|---:|")
            for (part, cause, kind), n in sorted(causes.items(), key=lambda kv: -kv[1]):
                out.append(f"| {part} | {cause} | {kind} | {n} |")
            out.append("")
            out.append(f"The {min(N_WORST, len(miss))} worst (replay: episode seed, decision):\n")
            out.append(
                "| episode | seed | decision | t [s] | vehicle | part | lane | speed | accel "
                "| excess [m] | at [s] | along / across [m] | hypotheses |"
            )
            out.append("|---:|---:|---:|---:|---|---|---|---:|---:|---:|---:|---|---|")
            for r in sorted(miss, key=lambda r: -float(r["excess_m"]))[:N_WORST]:
                out.append(
                    f"| {r['episode']} | {r['episode_seed']} | {r['decision']} | {r['time_s']} "
                    f"| {r['vehicle']} | {r['part']} | {r['lane']} | {r['speed']:.1f} "
                    f"| {r['accel']:.1f} | {r['excess_m']:.2f} | {r['worst_t_s']:.2f} "
                    f"| {r['along_m']:.1f} / {r['across_m']:.1f} | {r['kinds']} |"
                )
            out.append("")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--modes", nargs="+", default=["normal", "hard"])
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--policy", choices=POLICIES, default="faster")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument(
        "--leader-reach",
        type=float,
        default=0.0,
        help="[m] InspectorConfig.leader_reach: HDV hypotheses behind their leader (default 0: off)",
    )
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    ensure_writable_dir(args.out)
    started = time.time()
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="coverage.") as tmp:
        for mode in args.modes:
            rows += run_mode(
                mode, args.episodes, args.seed, args.policy, Path(tmp), args.leader_reach
            )
    cfg = InspectorConfig()  # (the margins: the env aligns only T_n, speeds and braking)
    margin = (cfg.margin_longitudinal, cfg.margin_lateral)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=FIELDS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(args.out / "pairs.csv", buf.getvalue())
    atomic_write_text(args.out / "summary.md", summary_md(rows, args.modes, args, margin))
    bad = [r for r in rows if any(isinstance(v, float) and math.isnan(v) for v in r.values())]
    print(
        f"{len(rows)} pairs ({len(bad)} with NaN) in {time.time() - started:.0f} s: "
        f"{args.out / 'summary.md'}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
