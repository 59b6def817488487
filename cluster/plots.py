"""Learning-curve PNGs from a run's metrics.csv, drawn headless (matplotlib Agg)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dexray.cluster.errors import UserError
from dexray.cluster.metrics import read_metrics_columns
from dexray.cluster.rundir import atomic_path


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Lay out, write `fig` as a PNG atomically (never half a file) and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    return path


def plot_learning_curves(
    metrics_csv: str | Path, out_png: str | Path, keys: Sequence[str], x: str = "step"
) -> Path:
    """One panel per metric in `keys` against column `x`; rows where a metric is empty are skipped."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = read_metrics_columns(metrics_csv, (x, *keys))
    if not keys:
        raise UserError("plot_learning_curves needs at least one metric key")

    ncols = min(len(keys), 3)
    nrows = math.ceil(len(keys) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.2 * nrows), squeeze=False)
    for ax, key in zip(axes.flat, keys):
        ok = np.isfinite(cols[key]) & np.isfinite(cols[x])
        ax.plot(cols[x][ok], cols[key][ok], lw=1.4)
        ax.set_title(key, fontsize=10)
        ax.set_xlabel(x)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(keys) :]:
        ax.set_visible(False)
    return save_figure(fig, out_png)
