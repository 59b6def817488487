"""The quickstart's piano segment: the shipped τ_sim on the simulated rig, then Stage 1 refinement.

No training and no Ray: the open-loop trajectory that ``dexray piano train --song twinkle`` kept (shipped in
``assets/piano/twinkle_tau_sim.npz``) plays on the Zenoh-linked rig with its deliberate gap, and a few
refinement iterations pull its fingers back onto the right keys; a raster and a report show the difference.
``quickstart`` can call ``piano_segment(run_root)``; it takes about a minute on two cores.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from dexray.cluster.errors import UserError

SHIPPED_TAU = Path(__file__).resolve().parents[1] / "assets" / "piano" / "twinkle_tau_sim.npz"


def piano_segment(run_root: str = "runs", iterations: int = 5) -> Path:
    from dexray.cluster.config import save_config
    from dexray.cluster.piano import PianoConfig, load_trajectory
    from dexray.cluster.piano_plots import plot_rasters
    from dexray.cluster.piano_stages import refine
    from dexray.cluster.rundir import RunDir, atomic_write_text

    if not SHIPPED_TAU.is_file():
        raise UserError(f"the shipped piano trajectory is missing ({SHIPPED_TAU})")
    sim = load_trajectory(SHIPPED_TAU)
    cfg = PianoConfig(song="twinkle", name="quickstart-twinkle")
    cfg.refine.max_iterations = iterations
    run = RunDir.create("piano", cfg.name, root=run_root)
    save_config(cfg, run.config_path)
    (run.path / "stage0").mkdir()
    shutil.copyfile(SHIPPED_TAU, run.path / "stage0" / "trajectory_sim.npz")
    print(
        f"[piano] τ_sim (sim F1 {float(sim['f1']):.3f}) open loop on the rig, then {iterations} refinements"
    )
    summary = refine(cfg, run)
    refined = load_trajectory(run.path / "stage1" / "trajectory_refined.npz")
    first, best = summary["history"][0], summary["best"]
    png = plot_rasters(
        "twinkle",
        {"sim": sim["pressed"], "open_loop": refined["pressed_first"], "refined": refined["pressed_best"]},
        run.plots_dir / "raster_twinkle.png",
        labels={
            "sim": "π_sim in simulation",
            "open_loop": "π_sim open loop on the rig",
            "refined": "refined τ*",
        },
    )
    lines = [
        "# piano quickstart: Twinkle on the simulated rig",
        "",
        f"- π_sim in simulation: F1 {float(sim['f1']):.3f}",
        f"- π_sim open loop on the rig: F1 {first['f1']:.3f} (precision {first['precision']:.2f})",
        f"- after Stage 1 refinement: F1 {best['f1']:.3f} (precision {best['precision']:.2f}),"
        f" iteration {summary['best_iteration']}, {summary['rig_steps']} rig steps",
        f"- raster: `{png}`; bus recording: `{run.recordings_dir / 'stage1.mcap'}`",
    ]
    atomic_write_text(run.report_path, "\n".join(lines) + "\n")
    print("\n".join(lines[2:]))
    return run.path
