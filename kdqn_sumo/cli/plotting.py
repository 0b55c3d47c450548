"""What the figures of ``kdqn-sumo report`` and of a study's aggregation share: the training
curves and their rolling window, and writing a figure. A leaf module: it imports no command
module.
"""

from __future__ import annotations

from pathlib import Path

from kdqn_sumo.io import atomic_open

ROLLING = 100  # [episodes] window of the training curves
# (CSV column, panel title) of the training curves
CURVES = (
    ("reward", "reward"),
    ("collision", f"collisions per episode (rolling {ROLLING})"),
    ("avg_speed_mps", "avg speed [m/s]"),
)


def save_png(fig, path: Path) -> Path:
    """Lay out ``fig``, write it atomically as a PNG and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return path
