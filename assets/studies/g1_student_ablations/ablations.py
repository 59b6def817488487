"""The G1 student's ablations (issue 7; the paper's §8 tables): one definition of the variants, and the
table and plot of what `run.sh` measured.

Every variant is the base training (PPO teacher labels, auxiliary task head, α = 0.5, the 64 px CNN, a
4-step feature stack, full visual randomisation, 2 workers × 2 envs) with a few `--set` overrides,
trained from scratch for the same number of env samples. Groups: α (pure BC against the mixture),
encoder (end to end against the shipped self-supervised one), history (MLP, stack and LSTM at two
lengths), randomisation (none, all, all but one category), and workers (1, 2, 4, 8 with 8 envs in all,
the same updates per sample).

usage: python ablations.py list             one line per run: NAME --set K=V ...  (run.sh reads it)
       python ablations.py table OUT        OUT/ablations.md, OUT/ablations.json, OUT/ablations.png
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

BASE = "base"
SSL_ENCODER = str(Path(__file__).resolve().parents[2] / "policies" / "g1_encoder_ssl.npz")


def _workers(n: int) -> dict[str, str]:
    cpus = {1: "1.0", 2: "0.5", 4: "0.4", 8: "0.2"}[n]  # all of them fit the two-core cluster
    return {
        "num_workers": str(n),
        "envs_per_worker": str(8 // n),
        "worker_cpus": cpus,
        "dagger.updates_per_batch": "32",  # 256 samples per collection: the base's 16 per 128
    }


# group -> variant -> overrides of the base (the base variant appears in every group it belongs to)
GROUPS: dict[str, dict[str, dict[str, str]]] = {
    "alpha": {BASE: {}, "alpha1": {"alpha": "1.0"}},
    "encoder": {
        BASE: {},
        "ssl": {"student.encoder": "pretrained", "student.encoder_path": SSL_ENCODER},
    },
    "history": {
        "mlp": {"student.history": "mlp", "student.history_len": "1"},
        "stack2": {"student.history_len": "2"},
        BASE: {},
        "stack8": {"student.history_len": "8"},
        "lstm4": {"student.history": "lstm", "student.history_len": "4"},
        "lstm8": {"student.history": "lstm", "student.history_len": "8"},
    },
    "randomisation": {
        BASE: {},
        "dr-none": {"dr": "off"},
        "dr-no-material": {"dr": "without:material"},
        "dr-no-lighting": {"dr": "without:lighting"},
        "dr-no-extrinsics": {"dr": "without:extrinsics"},
    },
    "workers": {f"w{n}": _workers(n) for n in (1, 2, 4, 8)},
}
LOOKS = ("full", "rig")  # the training look and the held-out rig look


def variants() -> dict[str, dict[str, str]]:
    """Every distinct run once, in the order of the groups."""
    out: dict[str, dict[str, str]] = {}
    for group in GROUPS.values():
        for name, overrides in group.items():
            if out.setdefault(name, overrides) != overrides:
                raise ValueError(f"variant {name} is defined twice with different overrides")
    return out


def eval_summary(path: Path) -> dict[str, float]:
    """First visits completed and stage reached from a `dexray g1 student eval --json` file."""
    if not path.is_file():
        return {}
    m = json.loads(path.read_text())
    return {
        "first_visits": m["first_visit_success"],
        "stage_reached": m["stage_reached_mean"],
        "cycle_success": m["cycle_success"],
        "episodes": m["episodes"],
    }


def final_loss(run: Path, key: str = "train/loss_student_driven", last: int = 50) -> float:
    """Mean of the last ``last`` logged values of ``key`` (NaN where the run never logged it)."""
    import numpy as np

    from dexray.cluster.errors import UserError
    from dexray.cluster.metrics import read_metrics_columns

    try:
        y = read_metrics_columns(run / "metrics.csv", (key,))[key]
    except UserError:  # no metrics file or no such column: a gap in the table
        return math.nan
    y = y[np.isfinite(y)]
    return float(y[-last:].mean()) if len(y) else math.nan


def collect(out: Path) -> dict[str, dict[str, dict]]:
    """group -> variant -> figures, from OUT/g1-student/*-abl-<variant> and OUT/eval-<variant>-<look>.json."""
    table: dict[str, dict[str, dict]] = {}
    for group, members in GROUPS.items():
        for name in members:
            runs = sorted((out / "g1-student").glob(f"*-abl-{name}"))
            row: dict = {"run": str(runs[-1]) if runs else None}
            if runs:
                row["loss_student_driven"] = final_loss(runs[-1])
                row["loss"] = final_loss(runs[-1], "train/loss")
            for look in LOOKS:
                row[look] = eval_summary(out / f"eval-{name}-{look}.json")
            table.setdefault(group, {})[name] = row
    return table


def _fmt(v) -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.3g}"


def markdown(table: dict) -> str:
    lines = [
        "| group | variant | MSE, student-driven steps | MSE, all steps | first visits (training look) "
        "| stage reached (training) | first visits (rig look) | stage reached (rig) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for group, members in table.items():
        for name, r in members.items():
            full, rig = r["full"], r["rig"]
            lines.append(
                f"| {group} | {name} | {_fmt(r.get('loss_student_driven'))} | {_fmt(r.get('loss'))} "
                f"| {_fmt(full.get('first_visits'))} | {_fmt(full.get('stage_reached'))} "
                f"| {_fmt(rig.get('first_visits'))} | {_fmt(rig.get('stage_reached'))} |"
            )
    return "\n".join(lines) + "\n"


def plot(table: dict, path: Path) -> Path:
    """A panel per group: stage reached in the training and the rig look, per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from dexray.cluster.plots import save_figure

    fig, axes = plt.subplots(1, len(table), figsize=(3.2 * len(table), 3.4), sharey=True)
    for ax, (group, members) in zip(np.atleast_1d(axes), table.items()):
        names = list(members)
        x = np.arange(len(names))
        for dx, look, label in ((-0.2, "full", "training look"), (0.2, "rig", "rig look")):
            y = [members[n][look].get("stage_reached", math.nan) for n in names]
            ax.bar(x + dx, y, width=0.4, label=label)
        ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
        ax.set_title(group, fontsize=10)
    axes[0].set_ylabel("mean stage reached (5: first visit done)")
    axes[0].legend(fontsize=8)
    return save_figure(fig, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list")
    t = sub.add_parser("table")
    t.add_argument("out", type=Path)
    args = ap.parse_args()
    if args.cmd == "list":
        for name, overrides in variants().items():
            print(name, *(f"--set {k}={v}" for k, v in overrides.items()))
        return
    from dexray.cluster.rundir import atomic_write_text

    table = collect(args.out)
    text = markdown(table)
    atomic_write_text(args.out / "ablations.md", text)
    atomic_write_text(args.out / "ablations.json", json.dumps(table, indent=2, default=float) + "\n")
    plot(table, args.out / "ablations.png")
    print(text)


if __name__ == "__main__":
    main()
