"""`dexray quickstart` (what `make demo` runs): the pipelines end to end in a few minutes.

1. starts (or joins) a Ray cluster, 2. trains TQC briefly with rollout workers and a progress bar,
3. runs the shipped policy through the rig scenario on the Zenoh bus, recording every channel to
MCAP, 4. writes plots and a report, 5. plays the shipped piano trajectory on the piano rig and refines
it (about a minute; ``piano=False`` skips it), 6. runs the shipped G1 teacher through a place–pick cycle
on the G1 rig (about a minute; ``g1=False`` skips it), and prints where everything is.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from dexray.cluster.errors import UserError

SHIPPED = Path(__file__).resolve().parents[1] / "assets" / "policies" / "pendubot_tqc.npz"


def quickstart(
    run_root: str = "runs",
    train_steps: int = 30_000,
    address: str | None = None,
    piano: bool = True,
    g1: bool = True,
) -> Path:
    import ray

    from dexray.actors.hardware.pendubot_metrics import metrics_json
    from dexray.actors.hardware.pendubot_plots import plot_hil_recording
    from dexray.actors.hardware.pendubot_rig import run_hil_scenario
    from dexray.cluster.pendubot import PendubotTrainConfig, evaluate_accel, plot_evaluation_traces, train
    from dexray.cluster.rundir import atomic_write_text
    from dexray.cluster.runtime import connect
    from dexray.learners.bundle import PolicyBundle

    if not SHIPPED.is_file():
        raise UserError(f"the shipped policy is missing ({SHIPPED}); see assets/policies/README.md")
    start = time.monotonic()
    conn = connect(address)
    resources = ray.cluster_resources()
    print(
        f"[1/6] Ray cluster at {conn.address} ({'embedded' if conn.embedded else 'existing'}): "
        f"{resources.get('CPU', 0):g} CPUs"
    )

    print(f"[2/6] a short TQC training ({train_steps} env steps; the shipped policy took far more)")
    cfg = PendubotTrainConfig(name="quickstart")
    cfg.train.total_env_steps = train_steps
    cfg.train.warmup_env_steps = min(cfg.train.warmup_env_steps, train_steps // 3)
    cfg.train.eval_every_steps = max(train_steps // 3, 1)
    run, short_policy = train(cfg, run_root=run_root, command="dexray quickstart")

    print(f"[3/6] the shipped policy on the simulated rig over Zenoh ({SHIPPED.name}, 23 s of rig time)")
    shipped = PolicyBundle.load(SHIPPED)
    record = run.recordings_dir / "hil.mcap"
    metrics = run_hil_scenario(str(SHIPPED), record=record)
    summary = {
        k: metrics[k]
        for k in (
            "swingup_time_s",
            "hold_error_rad",
            "recovered",
            "cmd_latency_p50_ms",
            "cmd_latency_p99_ms",
            "missed_deadlines",
        )
    }
    atomic_write_text(run.path / "hil.json", metrics_json(metrics) + "\n")

    print("[4/6] plots and report")
    plot_hil_recording(record, run.plots_dir / "hil_traces.png")
    plot_evaluation_traces(shipped.controller(), run.plots_dir / "shipped_eval_traces.png")
    sim = evaluate_accel(shipped.controller())
    report = run.report_path.read_text() + "\n".join(
        [
            "",
            "## The shipped policy",
            f"- `{SHIPPED}`: {shipped.meta.get('command', '?')}",
            f"- nominal sim, hold error (worst target): {sim['hold_error_rad']:.4f} rad",
            "- rig scenario (swing-up → 0 → −30° → +30° → 0 → push → recovery):",
            *[f"  - {k}: {v}" for k, v in summary.items()],
            f"- recording: `{record}` (open in Foxglove)",
            "",
        ]
    )
    atomic_write_text(run.report_path, report)
    print(json.dumps(summary, indent=2, default=float))
    piano_run = None
    if piano:
        from dexray.cluster.piano_quickstart import piano_segment

        print("[5/6] piano: the shipped Twinkle trajectory on the simulated piano rig, then refinement")
        piano_run = piano_segment(run_root)
    g1_run = None
    if g1:
        from dexray.cluster.g1_quickstart import g1_segment

        print("[6/6] G1: the shipped teacher, then the vision student, on the simulated G1 rig")
        g1_run = g1_segment(run_root)
    print(f"\ndone in {time.monotonic() - start:.0f} s. Everything is in {run.path}:")
    for path in (
        run.report_path,
        record,
        run.path / "hil.json",
        short_policy,
        *sorted(run.plots_dir.glob("*.png")),
    ):
        print(f"  {path}")
    if piano_run is not None:
        print(f"  {piano_run} (piano: report.md, plots/raster_twinkle.png, recordings/stage1.mcap)")
    if g1_run is not None:
        print(f"  {g1_run} (G1: report.md, hil.json, hil-student.json, plots/student_views.png, recordings/)")
    return run.path
