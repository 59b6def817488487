"""``dexray piano eval``: the paper's comparison table, the HandelBot / π_sim ratio and note-press rasters.

Per song (run directory) and method: F1, precision and recall over the flattened (step × key) matrices of MIDI
key state against the score (sklearn's binary average, zero_division = 1, as the public code), overall and per
hand (left = keys 0–44), averaged over ``rig.eval_episodes`` (5) deterministic rig episodes that differ only
in the plant's reset and encoder noise. ``sim`` is π_sim's best rollout in simulation (for reference).

``ratio_handelbot_over_sim`` is the mean over songs of F1(HandelBot) / F1(π_sim open loop) — direct deployment
of the simulation's trajectory, which HandelBot adapts; ``ratio_handelbot_over_best_sim`` divides by the
better of π_sim open and closed loop instead (the stricter reading); ``ratio_of_mean_f1`` is the mean F1 of
HandelBot over the mean F1 of π_sim open loop, which one song's near-zero baseline cannot dominate.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dexray.cluster.errors import UserError

LABELS = {
    "sim": "π_sim in simulation",
    "pi_sim_open_loop": "π_sim open loop",
    "pi_sim_closed_loop": "π_sim closed loop",
    "hybrid": "hybrid execution",
    "refined": "refinement only (HandelBot w/o ResRL)",
    "resrl_scratch": "residual RL from scratch",
    "resrl_sim": "residual RL from π_sim",
    "handelbot": "HandelBot (refine + residual RL)",
}


def _label(method: str) -> str:
    if method in LABELS:
        return LABELS[method]
    head, _, tail = method.partition("-")
    return f"{LABELS.get(head, head)} [{tail}]" if tail else method


def _ratio(per_song: dict, num: str, den: list[str]) -> float | None:
    ratios = []
    for methods in per_song.values():
        if num not in methods or not all(d in methods for d in den):
            continue
        d = max(methods[m]["f1"] for m in den)
        ratios.append(methods[num]["f1"] / d if d > 0 else float("inf"))
    return float(np.mean(ratios)) if ratios else None


def _ratio_of_means(per_song: dict, num: str, den: str) -> float | None:
    """mean F1(num) / mean F1(den) over the songs that have both (one near-zero baseline cannot dominate)."""
    both = [m for m in per_song.values() if num in m and den in m]
    if not both:
        return None
    d = float(np.mean([m[den]["f1"] for m in both]))
    return float(np.mean([m[num]["f1"] for m in both])) / d if d > 0 else None


def _best_everywhere(per_song: dict) -> bool:
    """HandelBot's F1 ≥ every other main method's on the rig, on every song (ablations and sim excluded)."""
    if not per_song:
        return False
    for methods in per_song.values():
        rivals = [v["f1"] for k, v in methods.items() if k not in ("sim", "handelbot") and "-" not in k]
        if "handelbot" not in methods or (rivals and methods["handelbot"]["f1"] < max(rivals)):
            return False
    return True


def table(per_song: dict) -> str:
    """Markdown: one row per method, one F1 (P / R) column per song, and the mean F1."""
    songs = list(per_song)
    found: list[str] = []
    for m in per_song.values():
        found += [k for k in m if k not in found]
    main = [k for k in LABELS if k in found]  # the paper's order, then the ablations
    methods = main + sorted(k for k in found if k not in main)
    head = "| method | " + " | ".join(songs) + " | mean F1 |"
    lines = [head, "|" + "---|" * (len(songs) + 2)]
    for method in methods:
        cells, f1s = [], []
        for s in songs:
            r = per_song[s].get(method)
            if r is None:
                cells.append("—")
                continue
            f1s.append(r["f1"])
            cells.append(f"{r['f1']:.3f} ({r['precision']:.2f} / {r['recall']:.2f})")
        mean = f"{np.mean(f1s):.3f}" if f1s else "—"
        lines.append(f"| {_label(method)} | " + " | ".join(cells) + f" | {mean} |")
    return "\n".join(lines)


def evaluate_many(
    run_dirs,
    json_out: Path | None = None,
    methods: list[str] | None = None,
    episodes: int | None = None,
    out_dir: Path | None = None,
) -> dict:
    from dexray.cluster.config import load_config
    from dexray.cluster.piano import PianoConfig
    from dexray.cluster.piano_plots import plot_rasters
    from dexray.cluster.piano_stages import evaluate_run
    from dexray.cluster.progress import progress
    from dexray.cluster.rundir import RunDir, atomic_write_text

    runs = []
    for d in run_dirs:
        run = RunDir.open(d)
        if run.pipeline != "piano":
            raise UserError(f"{d} is a {run.pipeline} run, not a piano run")
        runs.append((run, load_config(PianoConfig, run.config_path)))
    if not runs:
        raise UserError("give at least one --run")
    out_dir = Path(out_dir) if out_dir is not None else Path(runs[0][0].path) / "eval"
    out_dir.mkdir(parents=True, exist_ok=True)
    per_song, rasters = {}, {}
    for run, cfg in runs:
        n = (len(methods) if methods else 8) * (episodes or cfg.rig.eval_episodes)
        with progress(n, f"piano eval {cfg.song}") as bar:
            res = evaluate_run(cfg, run, methods, episodes, bar=bar)
        if res["song"] in per_song:
            raise UserError(f"two runs of the song {res['song']!r}; give one run per song")
        per_song[res["song"]] = res["methods"]
        rasters[res["song"]] = res["rasters"]
        png = out_dir / f"raster_{res['song']}.png"
        plot_rasters(res["song"], res["rasters"], png, labels={m: _label(m) for m in res["rasters"]})
    text = table(per_song)
    report = {
        "songs": per_song,
        "ratio_handelbot_over_sim": _ratio(per_song, "handelbot", ["pi_sim_open_loop"]),
        "ratio_handelbot_over_best_sim": _ratio(
            per_song, "handelbot", ["pi_sim_open_loop", "pi_sim_closed_loop"]
        ),
        "ratio_of_mean_f1": _ratio_of_means(per_song, "handelbot", "pi_sim_open_loop"),
        "ratio_per_song": {
            s: m["handelbot"]["f1"] / m["pi_sim_open_loop"]["f1"]
            for s, m in per_song.items()
            if "handelbot" in m and "pi_sim_open_loop" in m and m["pi_sim_open_loop"]["f1"] > 0
        },
        "handelbot_best_on_every_song": _best_everywhere(per_song),
        "runs": [str(r.path) for r, _ in runs],
        "table": text,
    }
    atomic_write_text(out_dir / "table.md", text + "\n")
    if json_out is not None:
        atomic_write_text(Path(json_out), json.dumps(report, indent=2) + "\n")
    return report
