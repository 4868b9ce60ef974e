"""Figure plumbing shared by every plot the package writes (runs, comparisons, sweeps): pyplot, save, close."""
from __future__ import annotations

from pathlib import Path

#: resolution of every PNG written
DPI = 110


def pyplot():
    """:mod:`matplotlib.pyplot`, on the Agg backend (files, no display) unless a backend was chosen already."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path) -> Path:
    """Write ``fig`` to ``path`` (PNG; its folder made if need be), close the figure and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    pyplot().close(fig)
    return path
