"""Where two policies part on the same episodes, and what it costs: the per-episode loss analysis.

Two ``kdqn-sumo run`` outputs made on the same seed (so episode *i* is the same traffic in both),
each with ``--sumo-output`` (so each episode has its decision log)::

    kdqn-sumo run --policy A.pt --seed 0 --episodes 100 --csv a.csv --sumo-output a/
    kdqn-sumo run --policy faster --seed 0 --episodes 100 --csv b.csv --sumo-output b/
    python scripts/divergence.py a.csv b.csv --out DIR [--label-a kdqn --label-b faster]

For every episode: the first decision at which the *applied* actions differ (what was executed,
after the inspector), where the ego was then (approach, ring or exit, from its position and the
ring's radii), the two applied actions, and the difference in trip time and speed it led to.
Two identical policies give no divergence and zero differences.

Writes ``DIR/episodes.csv`` (one row per episode), ``DIR/summary.md`` (the differences summed by
where the policies first parted and how) and ``DIR/speed_difference.png`` (per-episode speed
difference, sorted, coloured by where they first parted).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import pandas as pd

from kdqn_sumo.env import ACTION_NAMES as ACTIONS
from kdqn_sumo.io import atomic_write_text
from kdqn_sumo.world.geometry import RoundaboutGeometry

_GEO = RoundaboutGeometry()
RING_OUTER_RADIUS_M = _GEO.outer_radius  # [m] the committed ring's
# [m] from an arm's axis: the line between its entrance's two lanes (lane 1 nearer the axis)
ENTRANCE_LANE_LINE_M = _GEO.splitter_width / 2 + _GEO.lane_width
RING_MARGIN_M = 1.0  # [m] a front bumper within this of the outer edge counts as on the ring
SAME_SPEED_MPS = 0.1  # [m/s] episodes closer than this count as equal (as in `report --against`)
COLOURS = {"approach": "tab:blue", "ring": "tab:orange", "exit": "tab:green", "none": "tab:gray"}


def regions(log: pd.DataFrame) -> list[str]:
    """Each decision's region: ``approach`` before the ego first reaches the ring, ``ring`` on it,
    ``exit`` once it has left it."""
    on_ring = [
        math.hypot(x, y) <= RING_OUTER_RADIUS_M + RING_MARGIN_M
        for x, y in zip(log.x_m, log.y_m, strict=True)
    ]
    out, seen = [], False
    for r in on_ring:
        seen = seen or r
        out.append("ring" if r else ("exit" if seen else "approach"))
    return out


def entrance_lane(log: pd.DataFrame) -> int:
    """The entrance lane (0 right, 1 left) the ego held at its last decision before the ring,
    from its distance to the arm's axis (the ego approaches radially, on an axis at a multiple of
    90 degrees); -1 when the episode has no decision on the approach."""
    approach = [i for i, r in enumerate(regions(log)) if r == "approach"]
    if not approach:
        return -1
    x, y = float(log.x_m.iloc[approach[-1]]), float(log.y_m.iloc[approach[-1]])
    angle = math.atan2(y, x)
    axis = round(angle / (math.pi / 2)) * (math.pi / 2)
    return 0 if abs(math.hypot(x, y) * math.sin(angle - axis)) > ENTRANCE_LANE_LINE_M else 1


def first_divergence(a: pd.DataFrame, b: pd.DataFrame) -> dict[str, object]:
    """The first decision whose applied actions differ, with where and what; ``region`` "none"
    when the two episodes executed the same actions as long as both lasted."""
    n = min(len(a), len(b))
    differ = (a.action_applied.to_numpy()[:n] != b.action_applied.to_numpy()[:n]).nonzero()[0]
    chosen_differ = int((a.action_chosen.to_numpy()[:n] != b.action_chosen.to_numpy()[:n]).sum())
    if len(differ) == 0:
        return {"decision": -1, "region": "none", "applied_a": "", "applied_b": "",
                "chosen_differ": chosen_differ}  # fmt: skip
    k = int(differ[0])
    return {
        "decision": k,
        "region": regions(a)[k],
        "applied_a": ACTIONS[int(a.action_applied.iloc[k])],
        "applied_b": ACTIONS[int(b.action_applied.iloc[k])],
        "chosen_differ": chosen_differ,
    }


def compare(csv_a: Path, csv_b: Path) -> pd.DataFrame:
    """One row per episode the two runs share."""
    ra, rb = pd.read_csv(csv_a), pd.read_csv(csv_b)
    rows = []
    for (_, ea), (_, eb) in zip(ra.iterrows(), rb.iterrows(), strict=False):
        if ea.episode_seed != eb.episode_seed:
            raise ValueError(f"episode {ea.episode}: the runs' seeds differ (not the same traffic)")
        logs = [
            pd.read_csv(csv.with_suffix("") / f"ep{int(e.episode):05d}_decisions.csv")
            for csv, e in ((csv_a, ea), (csv_b, eb))
        ]
        rows.append(
            {
                "episode": int(ea.episode),
                "episode_seed": int(ea.episode_seed),
                **first_divergence(*logs),
                "time_difference_s": ea.sim_time_s - eb.sim_time_s,
                "speed_difference_mps": ea.avg_speed_mps - eb.avg_speed_mps,
                "end_a": ea.end_reason,
                "end_b": eb.end_reason,
                "overrides_a": int(ea.inspector_overrides),
                "overrides_b": int(eb.inspector_overrides),
                "start_lane": int(entrance_lane(logs[0].iloc[:1])),
                "entrance_lane_a": entrance_lane(logs[0]),
                "entrance_lane_b": entrance_lane(logs[1]),
                "trip_time_a_s": ea.sim_time_s,
                "trip_time_b_s": eb.sim_time_s,
            }
        )
    return pd.DataFrame(rows)


def summary(df: pd.DataFrame, label_a: str, label_b: str) -> str:
    slower = df.speed_difference_mps < -SAME_SPEED_MPS
    faster = df.speed_difference_mps > SAME_SPEED_MPS
    lines = [
        f"# {label_a} against {label_b}, episode for episode ({len(df)} episodes)",
        "",
        f"{label_a} slower in {int(slower.sum())} episodes, faster in {int(faster.sum())} "
        f"(by more than {SAME_SPEED_MPS} m/s); trip time {df.time_difference_s.sum():+.1f} s in "
        f"all; the applied actions differ somewhere in {int((df.region != 'none').sum())}.",
        "",
        f"Where the applied actions first differ ({label_a} / {label_b}), and what followed:",
        "",
        "| region | applied actions | episodes | slower / faster | trip time difference [s] |",
        "|---|---|---|---|---|",
    ]
    df = df.assign(slower=slower, faster=faster, pair=df.applied_a + " / " + df.applied_b)
    groups = df.groupby(["region", "pair"], sort=False)
    for (region, pair), g in sorted(groups, key=lambda kv: kv[1].time_difference_s.sum()):
        lines.append(
            f"| {region} | {pair.strip(' /') or '-'} | {len(g)} | {int(g.slower.sum())} / "
            f"{int(g.faster.sum())} | {g.time_difference_s.sum():+.1f} |"
        )
    worst = df.sort_values("time_difference_s").tail(5)[::-1]
    lines += [
        "",
        "The episodes it loses most (seconds of trip time; `kdqn-sumo render` draws them):",
        "",
        "| episode | first difference at decision | region | applied | time difference [s] |",
        "|---|---|---|---|---|",
    ]
    for _, r in worst.iterrows():
        lines.append(
            f"| {r.episode} | {r.decision} | {r.region} | {r.pair} | {r.time_difference_s:+.1f} |"
        )
    lines += [
        "",
        "Trip time by the entrance lane each run entered the ring from (0 right: joins the outer "
        "ring lane and yields to it alone; 1 left: crosses it onto the inner lane and yields to "
        "both), for the episodes that started on each lane:",
        "",
        "| run | start lane | entrance lane | episodes | mean trip time [s] |",
        "|---|---|---|---|---|",
    ]
    for label, side in ((label_a, "a"), (label_b, "b")):
        for (start, lane), g in df.groupby(["start_lane", f"entrance_lane_{side}"]):
            lines.append(
                f"| {label} | {start} | {lane} | {len(g)} | {g[f'trip_time_{side}_s'].mean():.1f} |"
            )
    return "\n".join(lines) + "\n"


def plot(df: pd.DataFrame, path: Path, label_a: str, label_b: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = df.sort_values("speed_difference_mps").reset_index(drop=True)
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=120)
    ax.bar(d.index, d.speed_difference_mps, color=[COLOURS[r] for r in d.region], width=1.0)
    for region, colour in COLOURS.items():
        ax.bar([], [], color=colour, label=f"first differ: {region}")
    ax.axhline(0.0, color="black", lw=0.6)
    ax.set_xlabel("episode (sorted by the difference)")
    ax.set_ylabel(f"speed, {label_a} - {label_b} [m/s]")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("csv_a", type=Path, help="run CSV of policy A (its --sumo-output beside it)")
    p.add_argument("csv_b", type=Path, help="run CSV of policy B, the same seed")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--label-a", default="A")
    p.add_argument("--label-b", default="B")
    args = p.parse_args(argv)
    for csv in (args.csv_a, args.csv_b):
        if not csv.is_file() or not csv.with_suffix("").is_dir():
            print(f"divergence: need {csv} and its --sumo-output folder {csv.with_suffix('')}",
                  file=sys.stderr)  # fmt: skip
            return 2
    try:
        df = compare(args.csv_a, args.csv_b)
    except (ValueError, OSError) as exc:
        print(f"divergence: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "episodes.csv", df.to_csv(index=False))
    text = summary(df, args.label_a, args.label_b)
    atomic_write_text(args.out / "summary.md", text)
    plot(df, args.out / "speed_difference.png", args.label_a, args.label_b)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
