"""Where a policy differs from a reference (always-FASTER by default), on the same episodes.

Both runs must keep SUMO's outputs and the decision logs (``kdqn-sumo run --sumo-output``), with
the same ``--mode``, ``--seed`` and ``--episodes``, so that episode i is the same traffic::

    kdqn-sumo run --policy lookahead --mode hard --seed 0 --episodes 30 \\
        --csv D/lookahead.csv --sumo-output D/lookahead
    kdqn-sumo run --policy faster --mode hard --seed 0 --episodes 30 \\
        --csv D/faster.csv --sumo-output D/faster
    python scripts/policy_diff.py D/lookahead D/faster --out D/diff

It writes ``D/diff/README.md``: the policy's chosen actions by where the ego was (the approach
by its distance to the ring, the ring, the exit), the episodes it gains and loses most against
the reference (travel time), and ``kdqn-sumo render`` pictures of those episodes, the policy's
and the reference's side by side (``gain_<episode>_<run>.png``, ``loss_<episode>_<run>.png``).
Where the ego was is read from the decision log's position: within the ring's outer radius it
is on the ring; outside it, on the approach until its first decision on the ring, then on the
exit.
"""

from __future__ import annotations

import argparse
import math
import shlex
import subprocess
import sys
from pathlib import Path

import pandas as pd

ACTIONS = ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER")
INITIALS = "LIRFS"  # one letter per action, in ACTIONS' order
APPROACH_BINS = (0.0, 10.0, 20.0, 40.0, math.inf)  # [m] from the ring's outer edge


def where(log: pd.DataFrame, outer_radius: float) -> list[str]:
    """Each decision's place: 'approach d1-d2 m', 'ring' or 'exit'."""
    r = (log.x_m**2 + log.y_m**2) ** 0.5
    on_ring = r <= outer_radius
    seen_ring = on_ring.cummax()
    out = []
    for dist, ring, after in zip(r - outer_radius, on_ring, seen_ring, strict=True):
        if ring:
            out.append("ring")
        elif after:
            out.append("exit")
        else:
            lo = max(b for b in APPROACH_BINS if b <= dist)
            hi = min(b for b in APPROACH_BINS if b > dist)
            out.append(f"approach {lo:g}-{hi:g} m" if math.isfinite(hi) else f"approach >{lo:g} m")
    return out


def episodes(run_dir: Path) -> pd.DataFrame:
    csv = run_dir.with_suffix(".csv")
    if not csv.exists():
        sys.exit(
            f"policy_diff: {csv} not found (the --csv of the run whose --sumo-output is {run_dir})"
        )
    return pd.read_csv(csv)


def decisions(run_dir: Path, episode: int) -> pd.DataFrame:
    return pd.read_csv(run_dir / f"ep{episode:05d}_decisions.csv")


def render(run_dir: Path, episode: int, png: Path) -> None:
    cmd = [sys.executable, "-m", "kdqn_sumo.cli", "render", str(run_dir), "--episode", str(episode)]
    subprocess.run([*cmd, "--out", str(png)], check=True, capture_output=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("policy_dir", type=Path, help="--sumo-output folder of the policy's run")
    p.add_argument("reference_dir", type=Path, help="--sumo-output folder of the reference's run")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--outer-radius", type=float, default=28.0, help="[m] the ring's outer edge")
    p.add_argument("--pictures", type=int, default=2, help="episodes rendered each way")
    args = p.parse_args(argv)
    pol, ref = episodes(args.policy_dir), episodes(args.reference_dir)
    m = pol.merge(ref, on="episode_seed", suffixes=("", "_ref"))
    if len(m) != len(pol) or len(m) != len(ref):
        sys.exit("policy_diff: the two runs do not hold the same episodes (seed, mode, count)")
    label, ref_label = str(pol.algo.iloc[0]), str(ref.algo.iloc[0])

    rows = []
    for ep in m.episode:
        log = decisions(args.policy_dir, int(ep))
        log["where"] = where(log, args.outer_radius)
        rows.append(log[["where", "action_chosen", "action_applied"]])
    d = pd.concat(rows, ignore_index=True)
    places = sorted(d["where"].unique(), key=lambda w: (w != "ring", w.startswith("exit"), w))
    table = pd.crosstab(d["where"], d.action_chosen).reindex(places).fillna(0).astype(int)
    table.columns = [ACTIONS[int(a)] for a in table.columns]

    m["time_gain_s"] = m.sim_time_s_ref - m.sim_time_s  # > 0: the policy's episode was shorter
    m["speed_gain_mps"] = m.avg_speed_mps - m.avg_speed_mps_ref
    both = m[(m.arrived == 1) & (m.arrived_ref == 1)]
    order = both.sort_values("time_gain_s")
    losses = order[order.time_gain_s < 0].head(args.pictures)
    gains = order[order.time_gain_s > 0].tail(args.pictures)[::-1]

    args.out.mkdir(parents=True, exist_ok=True)
    lines = [
        f"# {label} against {ref_label}, decision by decision",
        "",
        f"Made by `python scripts/{Path(__file__).name} {shlex.join(sys.argv[1:] if argv is None else argv)}`",
        f"from `{args.policy_dir}` and `{args.reference_dir}` ({len(m)} episodes, mode "
        f"{pol['mode'].iloc[0]}, seed {pol.seed.iloc[0]}).",
        "",
        f"- Mean speed {m.avg_speed_mps.mean():.2f} m/s against {m.avg_speed_mps_ref.mean():.2f}; "
        f"collisions {int(m.collision.sum())} against {int(m.collision_ref.sum())}; "
        f"arrivals {int(m.arrived.sum())} against {int(m.arrived_ref.sum())}.",
        f"- Episodes faster / slower by more than 0.1 s: {(m.time_gain_s > 0.1).sum()} / "
        f"{(m.time_gain_s < -0.1).sum()} of {len(m)}; mean time saved "
        f"{both.time_gain_s.mean():.2f} s over the {len(both)} both arrive in.",
        f"- {label}'s chosen actions, by where the ego was ({len(d)} decisions; "
        f"{(d.action_chosen != 3).sum()} not FASTER):",
        "",
        "| where | " + " | ".join(table.columns) + " |",
        "|---|" + "---|" * len(table.columns),
        *(f"| {w} | " + " | ".join(str(v) for v in table.loc[w]) + " |" for w in table.index),
        "",
        "## The episodes it gains and loses most (travel time, both arriving)",
        "",
        f"| | episode | seed | time saved [s] | {label} actions |",
        "|---|---|---|---|---|",
    ]
    for kind, sel in (("gain", gains), ("loss", losses)):
        for _, row in sel.iterrows():
            ep = int(row.episode)
            acts = "".join(INITIALS[int(a)] for a in decisions(args.policy_dir, ep).action_chosen)
            lines.append(
                f"| {kind} | {ep} | {int(row.episode_seed)} | {row.time_gain_s:+.1f} | `{acts}` |"
            )
            for run_dir, name in ((args.policy_dir, label), (args.reference_dir, ref_label)):
                png = args.out / f"{kind}_{ep}_{name}.png"
                render(run_dir, ep, png)
    lines += [
        "",
        "Actions, one letter each: L LANE_LEFT, I IDLE, R LANE_RIGHT, F FASTER, S SLOWER.",
        "",
        "Pictures: `<gain|loss>_<episode>_<run>.png` (`kdqn-sumo render`), the ego's path coloured",
        "by its speed, the inspector's overrides marked.",
        "",
    ]
    text = "\n".join(lines)
    (args.out / "README.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
