"""The quickstart's G1 segment: the shipped teacher, then the shipped vision student, on the simulated
G1 rig.

No training: `assets/policies/g1_teacher_bc.npz` (the BC teacher; assets/policies/README.md) drives the
Zenoh-linked rig through its sim-only privileged channel while the plant renders the head camera in the
held-out look and the recorder writes every channel, images included, to MCAP. Then the shipped student
(`assets/policies/g1_student.npz`) attempts a cycle from the camera frames and proprioception alone, in
the same held-out look, recorded as well. A PNG shows what the student sees: the head camera with the
randomisation off, under three training draws, and in the rig's look. About two minutes on two cores;
``quickstart`` calls ``g1_segment(run_root)``.
"""

from __future__ import annotations

import json
from pathlib import Path

from dexray.cluster.errors import UserError

SHIPPED_TEACHER = Path(__file__).resolve().parents[1] / "assets" / "policies" / "g1_teacher_bc.npz"
SHIPPED_STUDENT = SHIPPED_TEACHER.with_name("g1_student.npz")
HIL_KEYS = ("cycles_attempted", "cycles_succeeded", "consecutive_cycles", "cycle_time_s", "episodes")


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


def _episode_line(i: int, row: dict) -> str:
    how = f" ({row['failure']}{', first visit' if row['bootstrap_failed'] else ''})" if row["failure"] else ""
    return f"- episode {i + 1}: ended by {row['ended_by']} in stage {row['stage']}{how}"


def g1_segment(run_root: str = "runs", cycles: int = 1, seed: int = 0, student: bool = True) -> Path:
    from dexray.cluster.g1_hil import run_g1_hil
    from dexray.cluster.rundir import RunDir, atomic_write_text

    # who, policy, file suffix, what it sees, episodes (None: as many as the cycles need; the student
    # gets one: its first visit to the table, then the counted cycles)
    segments = [("teacher", SHIPPED_TEACHER, "", "BC teacher; sim-only privileged channel", None)]
    if student:
        segments.append(("student", SHIPPED_STUDENT, "-student", "vision student: RGB + proprioception", 1))
    for who, path, *_ in segments:
        if not path.is_file():
            raise UserError(f"the shipped G1 {who} is missing ({path})")
    run = RunDir.create("g1", "quickstart-rig", root=run_root)
    lines = ["# G1 quickstart: the shipped teacher and student on the rig", ""]
    for who, path, suffix, what, episodes in segments:
        record = run.recordings_dir / f"rig{suffix}.mcap"
        print(f"[g1] the shipped {who} attempts {cycles} place–pick cycle(s) on the G1 rig over Zenoh")
        result = run_g1_hil(path, cycles, seed=seed, record=record, max_episodes=episodes)
        atomic_write_text(run.path / f"hil{suffix}.json", json.dumps(result, indent=2) + "\n")
        summary = {k: result[k] for k in HIL_KEYS}
        lines += [
            f"## {who}",
            "",
            f"- policy: `{path}` ({what})",
            *[f"- {k}: {v}" for k, v in summary.items()],
            *[_episode_line(i, r) for i, r in enumerate(result["per_episode"])],
            f"- safety: {result['safety']}",
            f"- recording: `{record}` ({sum(result['channels'].values())} messages on "
            f"{len(result['channels'])} channels, camera frames included; open in Foxglove)",
            "",
        ]
        print(json.dumps(summary, indent=2))
    views = plot_student_views(run.plots_dir / "student_views.png", seed=seed)
    lines += [f"- the student's view: `{views}`", ""]
    atomic_write_text(run.report_path, "\n".join(lines))
    return run.path
