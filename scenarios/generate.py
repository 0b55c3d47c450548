"""Write the committed route files ``scenarios/normal.rou.xml`` and ``scenarios/hard.rou.xml``.

Run ``python -m scenarios.generate``; a test checks that regenerating gives the committed files.
"""

from __future__ import annotations

import sys
from pathlib import Path

SCENARIO_DIR = Path(__file__).resolve().parent


def route_file(mode: str) -> Path:
    return SCENARIO_DIR / f"{mode}.rou.xml"


def render(mode: str) -> str:
    from kdqn_sumo.env import EnvConfig
    from kdqn_sumo.world.scenario import route_xml, scenario_for

    env = EnvConfig(mode=mode)
    return route_xml(
        scenario_for(mode), env.geometry, env.idm, env.ego_accel_max, env.ego_decel_max
    )


def main() -> int:
    from kdqn_sumo.io import atomic_write_text
    from kdqn_sumo.world.scenario import MODES

    for mode in MODES:
        atomic_write_text(route_file(mode), render(mode))
        print(f"wrote {route_file(mode)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
