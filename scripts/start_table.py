"""The table of results/start: one row per folder of scripts/start_check.py, from its summary.json.

python scripts/start_table.py results/start > results/start/summary.md
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

COLUMNS = (
    ("episodes", "episodes"),
    ("HDV-HDV collisions (SUMO's file)", "hdv_collisions_file"),
    ("env count = file", "env_count_equals_file"),
    ("warm-up warnings (braking, stop, collision, teleport)", "warmup"),
    ("HDV fcd records over the limit", "hdv_over_limit"),
    ("ego fcd records over the limit", "ego_over_limit"),
    ("highest HDV speed [m/s]", "hdv_max_speed_mps"),
    ("later: emergency braking", "emergency_braking_later"),
    ("later: collisions", "collision_later"),
    ("ego collisions", "ego_collision"),
    ("start speed median [m/s]", "speed"),
    ("start gap median [m]", "gap"),
    ("commit", "commit"),
)


def row(s: dict) -> list[str]:
    t = s["totals"]
    values = {
        **t,
        **s,
        "warmup": sum(v for k, v in t.items() if k.endswith("_warmup") and k != "other_warmup"),
        "speed": s["start_speed_mps"].get("q50", ""),
        "gap": s["start_gap_m"].get("q50", ""),
        "commit": s["commit"][:8],
    }
    return [str(values[key]) for _, key in COLUMNS]


def main(root: Path) -> str:
    lines = [
        "| check | " + " | ".join(name for name, _ in COLUMNS) + " |",
        "|---" * (len(COLUMNS) + 1) + "|",
    ]
    for path in sorted(root.rglob("summary.json")):
        s = json.loads(path.read_text())
        lines.append(f"| {path.parent.relative_to(root)} | " + " | ".join(row(s)) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(main(Path(sys.argv[1] if len(sys.argv) > 1 else "results/start")))
