"""The quickstart's G1 segment: the shipped teacher runs a place–pick cycle on the simulated G1 rig.

No training: `assets/policies/g1_teacher_bc.npz` (the BC teacher; assets/policies/README.md) drives the
Zenoh-linked rig through its sim-only privileged channel while the plant renders the head camera in the
held-out look and the recorder writes every channel, images included, to MCAP. A PNG shows what the
vision student sees: the head camera with the randomisation off, under three training draws, and in the
rig's look. About a minute on two cores; ``quickstart`` calls ``g1_segment(run_root)``.
"""

from __future__ import annotations

import json
from pathlib import Path

from dexray.cluster.errors import UserError

SHIPPED_TEACHER = Path(__file__).resolve().parents[1] / "assets" / "policies" / "g1_teacher_bc.npz"


def plot_student_views(path: Path, seed: int = 0) -> Path:
    """Head-camera frames of one fresh start under the looks the student trains and is tested in."""
    import matplotlib.pyplot as plt

    from dexray.actors.envs.g1_vision import G1VisionEnv, VisionConfig
    from dexray.cluster.plots import save_figure

    looks = [("randomisation off", "off", seed)]
    looks += [(f"training draw {k + 1}", "full", seed + k) for k in range(3)]
    looks += [("rig (held out)", "rig", seed)]
    fig, axes = plt.subplots(1, len(looks), figsize=(2.4 * len(looks), 2.7))
    for ax, (title, dr, s) in zip(axes, looks):
        env = G1VisionEnv(VisionConfig.from_any({"image_size": 96, "dr": dr}))
        obs, _ = env.reset(seed=s)
        env.close()
        ax.imshow(obs["rgb"], interpolation="nearest")
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    fig.suptitle("G1 head camera, 96 × 96 (the student trains at 64 × 64)", fontsize=10)
    return save_figure(fig, path)


def g1_segment(run_root: str = "runs", cycles: int = 1, seed: int = 0) -> Path:
    from dexray.cluster.g1_hil import run_g1_hil
    from dexray.cluster.rundir import RunDir, atomic_write_text

    if not SHIPPED_TEACHER.is_file():
        raise UserError(f"the shipped G1 teacher is missing ({SHIPPED_TEACHER})")
    run = RunDir.create("g1", "quickstart-rig", root=run_root)
    record = run.recordings_dir / "rig.mcap"
    print(f"[g1] the shipped teacher attempts {cycles} place–pick cycle(s) on the G1 rig over Zenoh")
    result = run_g1_hil(SHIPPED_TEACHER, cycles, seed=seed, record=record)
    atomic_write_text(run.path / "hil.json", json.dumps(result, indent=2) + "\n")
    views = plot_student_views(run.plots_dir / "student_views.png", seed=seed)
    keys = ("cycles_attempted", "cycles_succeeded", "consecutive_cycles", "cycle_time_s", "episodes")
    summary = {k: result[k] for k in keys}
    atomic_write_text(
        run.report_path,
        "\n".join(
            [
                "# G1 quickstart: the shipped teacher on the rig",
                "",
                f"- policy: `{SHIPPED_TEACHER}` (BC teacher; sim-only privileged channel)",
                *[f"- {k}: {v}" for k, v in summary.items()],
                f"- safety: {result['safety']}",
                f"- recording: `{record}` ({sum(result['channels'].values())} messages on "
                f"{len(result['channels'])} channels, camera frames included; open in Foxglove)",
                f"- the student's view: `{views}`",
                "",
            ]
        ),
    )
    print(json.dumps(summary, indent=2))
    return run.path
