"""Runs side by side: one metric against environment samples and against wall-clock time.

A scaling study (the same training on 1, 2, 4 and 8 rollout workers) or an ablation (RSI or not) is a
handful of run directories of one pipeline that differ in one setting. Plotted against samples, the
curves of a scaling study should coincide (the algorithm is the same); against wall-clock they show
what the extra workers buy. ``dexray compare RUN... --key K --out PNG`` draws both panels and prints a
row per run: samples, minutes, overall env steps/s and the metric's last and best logged values.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from dexray.cluster.errors import UserError
from dexray.cluster.metrics import read_metrics_columns

SAMPLES = "env_steps"


def run_label(run_dir: str | Path) -> str:
    """The run's configured name (run directories are ``<date>-<time>-<name>``)."""
    parts = Path(run_dir).name.split("-", 2)
    return parts[2] if len(parts) == 3 and parts[0].isdigit() and parts[1].isdigit() else Path(run_dir).name


def run_curve(run_dir: str | Path, key: str) -> dict[str, np.ndarray]:
    """``samples``, ``minutes`` (from the start of the first iteration) and ``value`` of ``key``.

    Wall-clock starts when the first iteration starts: its own sampling and update time is added back
    to the first logged row (set-up, such as starting Ray, is not counted)."""
    cols = read_metrics_columns(Path(run_dir) / "metrics.csv", (SAMPLES, key))
    _, first = np.unique(cols[SAMPLES], return_index=True)  # a resumed run may log a step twice
    cols = {k: v[np.sort(first)] for k, v in cols.items()}
    wall = cols["wall_time"] - cols["wall_time"][0]
    first_iteration = sum(
        float(np.nan_to_num(cols[k][0])) for k in ("time/sample_s", "time/update_s") if k in cols
    )
    return {"samples": cols[SAMPLES], "minutes": (wall + first_iteration) / 60.0, "value": cols[key]}


def summarise(curve: dict[str, np.ndarray]) -> dict:
    """Samples, minutes, overall env steps/s, and the metric's last and best logged values."""
    ok = np.isfinite(curve["value"])
    samples, minutes = float(curve["samples"][-1]), float(curve["minutes"][-1])
    return {
        "env_steps": int(samples),
        "minutes": minutes,
        "env_steps_per_s": samples / (60.0 * minutes) if minutes > 0 else float("nan"),
        "last": float(curve["value"][ok][-1]) if ok.any() else float("nan"),
        "best": float(curve["value"][ok].max()) if ok.any() else float("nan"),
    }


def compare_runs(runs: Mapping[str, str | Path], key: str, out_png: str | Path | None = None) -> dict:
    """A summary row per labelled run; with ``out_png``, the two-panel plot of ``key``."""
    if not runs:
        raise UserError("compare needs at least one run directory")
    curves = {label: run_curve(d, key) for label, d in runs.items()}
    if out_png is not None:
        _plot(curves, key, out_png)
    return {"key": key, "runs": {label: summarise(c) for label, c in curves.items()}}


def _plot(curves: Mapping[str, dict], key: str, out_png: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from dexray.cluster.plots import save_figure

    fig, (by_samples, by_time) = plt.subplots(1, 2, figsize=(10.0, 3.6), sharey=True)
    for label, c in curves.items():
        ok = np.isfinite(c["value"])
        by_samples.plot(c["samples"][ok], c["value"][ok], lw=1.4, label=label)
        by_time.plot(c["minutes"][ok], c["value"][ok], lw=1.4, label=label)
    by_samples.xaxis.set_major_formatter(matplotlib.ticker.EngFormatter(sep=""))  # 100k, not 100000
    by_samples.set_xlabel("environment samples")
    by_time.set_xlabel("wall-clock (min)")
    by_samples.set_ylabel(key)
    for ax in (by_samples, by_time):
        ax.grid(alpha=0.3)
    by_time.legend(fontsize=8)
    return save_figure(fig, out_png)


def markdown_table(result: dict) -> str:
    """The summary as a Markdown table (what the CLI prints)."""
    key = result["key"]
    lines = [
        f"| run | env steps | minutes | env steps/s | {key} last | best |",
        "|---|---|---|---|---|---|",
    ]
    for label, r in result["runs"].items():
        lines.append(
            f"| {label} | {r['env_steps']} | {r['minutes']:.1f} | {r['env_steps_per_s']:.0f} "
            f"| {r['last']:.3f} | {r['best']:.3f} |"
        )
    return "\n".join(lines)
