"""What every plot module shares: the non-interactive back end and how a figure is saved."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: no display on CI machines or robots
import matplotlib.pyplot as plt
from matplotlib.figure import Figure


def save_figure(fig: Figure, path: Path) -> Path:
    """Write ``fig`` to ``path`` as PNG (110 dpi), close it and return the path."""
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
