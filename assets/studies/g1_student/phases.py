"""Learning curves of a student distilled in phases (`--init-student`): each run's metrics.csv continues
the previous one's env-sample axis, so the plot shows what a change of teacher or loss did.

usage: python assets/studies/g1_student/phases.py RUN [RUN ...] --label L [--label L ...] --out PNG
"""

from __future__ import annotations

import argparse

import numpy as np

from dexray.cluster.metrics import read_metrics_columns
from dexray.cluster.plots import save_figure

PANELS = (
    ("episode/student_stage_reached_mean", "student-driven: stage reached (5 = bootstrap visit done)"),
    ("train/loss_student_driven", "MSE to the teacher, student-driven steps"),
    ("train/loss_teacher_driven", "MSE to the teacher, teacher-driven steps"),
)


def smooth(y: np.ndarray, n: int = 50) -> np.ndarray:
    """Trailing mean over the last ``n`` logged values (fewer at the start); NaN rows stay NaN."""
    ok = np.isfinite(y)
    out = np.full_like(y, np.nan)
    c = np.concatenate([[0.0], np.cumsum(y[ok])])
    i = np.arange(1, ok.sum() + 1)
    out[ok] = (c[i] - c[np.maximum(i - n, 0)]) / np.minimum(i, n)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--label", action="append", default=[])
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    labels = args.label or args.runs
    if len(labels) != len(args.runs):
        raise SystemExit("error: give one --label per run")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PANELS), figsize=(4.6 * len(PANELS), 3.4))
    offset = 0.0
    for run, label in zip(args.runs, labels):
        cols = read_metrics_columns(f"{run}/metrics.csv", ("step", *(k for k, _ in PANELS)))
        x = (cols["step"] + offset) / 1e3
        for ax, (key, _) in zip(axes, PANELS):
            ax.plot(x, smooth(cols[key]), lw=1.4, label=label)
        offset += cols["step"][-1]
        for ax in axes:
            ax.axvline(offset / 1e3, color="0.6", lw=0.8, ls=":")
    for ax, (key, title) in zip(axes, PANELS):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("env samples (thousands)")
        ax.grid(alpha=0.3)
        if "loss" in key:
            ax.set_yscale("log")
    axes[0].legend(fontsize=8)
    print(save_figure(fig, args.out))


if __name__ == "__main__":
    main()
