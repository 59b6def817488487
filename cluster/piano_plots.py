"""Note-press rasters (HandelBot's figure): per method, step × key, coloured correct / wrong / missed.

Rows are the keys the score uses or that were pressed, highest at the top, split by the public code's hand
boundary (right hand: keys 45–87 above the line, left hand below). Drawn headless (matplotlib Agg).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dexray.actors.envs.piano import LEFT_KEYS
from dexray.assets.piano.keyboard import note_name
from dexray.assets.piano.songs import get_song
from dexray.cluster.rundir import atomic_path

COLOURS = {"correct": (0.15, 0.65, 0.2), "wrong": (0.85, 0.15, 0.1), "missed": (0.95, 0.75, 0.1)}


def raster_image(pressed: np.ndarray, goal: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """(len(keys), T, 3) RGB: white background, the three outcome colours; ``keys`` top row first."""
    p, g = np.asarray(pressed, bool)[:, keys].T, np.asarray(goal, bool)[:, keys].T
    img = np.ones((*p.shape, 3))
    img[p & g] = COLOURS["correct"]
    img[p & ~g] = COLOURS["wrong"]
    img[~p & g] = COLOURS["missed"]
    return img


def plot_rasters(song: str, rasters: dict[str, np.ndarray], out_png: str | Path, labels: dict | None = None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    goal = get_song(song).goal()
    used = goal.any(0)
    for p in rasters.values():
        used |= np.asarray(p, bool)[: len(goal)].any(0)
    keys = np.flatnonzero(used)[::-1]  # high keys on top
    if not len(keys):
        keys = np.array([39])
    split = int(np.sum(keys >= LEFT_KEYS))  # rows above the hand boundary
    n = len(rasters)
    fig, axes = plt.subplots(n, 1, figsize=(11, 1.2 + 0.12 * len(keys) * n + 0.5 * n), squeeze=False)
    for ax, (name, pressed) in zip(axes[:, 0], rasters.items()):
        pressed = np.asarray(pressed, bool)[: len(goal)]
        ax.imshow(raster_image(pressed, goal[: len(pressed)], keys), aspect="auto", interpolation="nearest")
        if 0 < split < len(keys):
            ax.axhline(split - 0.5, color="0.3", lw=0.8)
        ax.set_yticks(range(len(keys)))
        ax.set_yticklabels([note_name(int(k)) for k in keys], fontsize=5)
        ax.set_title((labels or {}).get(name, name), fontsize=9, loc="left")
        ax.set_xlabel("step (10 Hz)", fontsize=7)
        ax.tick_params(axis="x", labelsize=7)
    handles = [Patch(color=c, label=k) for k, c in COLOURS.items()]
    fig.legend(handles=handles, loc="upper right", fontsize=7, ncol=3)
    fig.suptitle(f"{song}: right hand above the line, left hand below", fontsize=10, x=0.02, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    out_png = Path(out_png)
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return out_png
