"""A SEARCH (not a result): candidate HDV vType attributes on the paper world, short runs
(warm-up 300 s, measured 1200 s), reduced flow grid, through kdqn_sumo.cli.capacity.run_one
(the capacity command's own run). Scored by the mean |ln(SUMO/HCM)| over flows and lanes
(ratio floored at 0.01 so an entry that carries nothing scores ln(100) = 4.6)."""

from __future__ import annotations

import csv
import json
import math
import sys
from concurrent.futures import ThreadPoolExecutor

from kdqn_sumo.cli import capacity as cli_cap
from kdqn_sumo.world import capacity as cap
from kdqn_sumo.world import scenario

CANDIDATES = json.load(open(sys.argv[1]))
out_runs, out_score = sys.argv[2], sys.argv[3]
seeds = [int(s) for s in sys.argv[4].split(",")] if len(sys.argv) > 4 else [0]
FLOWS = (0.0, 400.0, 800.0, 1200.0, 1600.0)
cfg = cap.CapacityConfig(circulating_veh_h=FLOWS, warmup_s=300.0, measure_s=1200.0, period_s=300.0)
for name, attrs in CANDIDATES.items():
    scenario.HDV_DRIVERS[name] = attrs
jobs = [cli_cap.Job("paper", n, q, s) for n in CANDIDATES for q in FLOWS for s in seeds]
with ThreadPoolExecutor(max_workers=2) as pool:
    results = list(pool.map(lambda j: cli_cap.run_one(j, cfg), jobs))
rows = []
for res in results:
    for r in res:
        hcm = cap.hcm_capacity(r["lane"], r["circulating_veh_h"])
        rat = cap.ratio(r["entry_veh_h"], hcm)
        rows.append(
            {
                "candidate": r["hdv_driver"],
                "attributes": " ".join(f"{k}={v}" for k, v in CANDIDATES[r["hdv_driver"]].items())
                or "-",
                "seed": r["seed"],
                "circulating_demand_veh_h": f"{r['circulating_demand_veh_h']:g}",
                "circulating_veh_h": f"{r['circulating_veh_h']:.0f}",
                "lane": r["lane"],
                "entry_veh_h": f"{r['entry_veh_h']:.0f}",
                "hcm_veh_h": f"{hcm:.0f}",
                "ratio": f"{rat:.3f}",
                "abs_log_ratio": f"{abs(math.log(max(rat, 0.01))):.3f}",
                "collisions": r["collisions"],
                "sumo_warnings": r["sumo_warnings"],
            }
        )
with open(out_runs, "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
with open(out_score, "w", newline="") as f:
    w = csv.writer(f, lineterminator="\n")
    w.writerow(
        [
            "candidate",
            "attributes",
            "seeds",
            "score_mean_abs_log_ratio",
            "worst_abs_log_ratio",
            "collisions",
            "sumo_warnings",
        ]
    )
    for n in CANDIDATES:
        rs = [r for r in rows if r["candidate"] == n]
        sc = [float(r["abs_log_ratio"]) for r in rs]
        # collisions: per run (both lane rows carry the run's count)
        col = sum(int(r["collisions"]) for r in rs if r["lane"] == "left")
        warn = sum(int(r["sumo_warnings"]) for r in rs if r["lane"] == "left")
        w.writerow(
            [
                n,
                rs[0]["attributes"],
                " ".join(map(str, seeds)),
                f"{sum(sc) / len(sc):.3f}",
                f"{max(sc):.3f}",
                col,
                warn,
            ]
        )
print(open(out_score).read())
