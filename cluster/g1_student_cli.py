"""`dexray g1 student ...`: the VIRAL vision student (issue 7): encoder pretraining, DAgger+BC, evaluation."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import typer

from dexray.cluster.errors import UserError

student_app = typer.Typer(
    help="The RGB + proprioception student distilled from the G1 teacher.", no_args_is_help=True
)


def _command() -> str:
    """The command line that is running, recorded in the files it writes."""
    return (
        shlex.join(["dexray", *sys.argv[1:]]) if sys.argv and sys.argv[0].endswith("dexray") else "python API"
    )


@student_app.command("pretrain-encoder")
def pretrain_encoder_cmd(
    out: Path = typer.Option(..., "--out", help="Write the encoder file here (.npz)."),
    frames: int = typer.Option(2000, "--frames", help="Rendered demonstrator states (two looks each)."),
    epochs: int = typer.Option(60, "--epochs", help="Passes over the training states."),
    seed: int = typer.Option(0, "--seed", help="Seed of episodes, looks, augmentations and weights."),
    batch: int = typer.Option(128, "--batch", help="States per contrastive batch."),
    plot: Path = typer.Option(None, "--plot", help="Loss-curve PNG; default OUT's stem + _loss.png."),
    frames_file: Path = typer.Option(
        None, "--frames-file", help="Cache of the rendered views: read if it exists, else written."
    ),
) -> None:
    """Self-supervised (SimCLR over two randomised looks of a state) pretraining of the student's encoder;
    prints the loss and a held-out probe against the random-init encoder."""
    from dexray.learners.encoder_pretrain import PretrainConfig, run_pretraining

    if frames < 20 or epochs < 1 or batch < 2:
        raise UserError("--frames must be at least 20, --epochs at least 1, --batch at least 2")
    cfg = PretrainConfig(frames=frames, epochs=epochs, seed=seed, batch=batch)
    metrics = run_pretraining(out, cfg, _command(), plot=plot, frames_file=frames_file)
    print(json.dumps(metrics, indent=2, default=float))
    print(f"encoder: {out}")


@student_app.command("train")
def train_cmd(
    teacher: Path = typer.Option(None, "--teacher", help="The teacher.npz that labels (sets teacher)."),
    config: Path = typer.Option(None, "--config", help="YAML file overriding the defaults."),
    set_: list[str] = typer.Option([], "--set", help="Override one key, e.g. --set alpha=1.0."),
    init_student: Path = typer.Option(
        None, "--init-student", help="Start from this student.npz's weights (sets init_student)."
    ),
    resume: Path = typer.Option(None, "--resume", help="Continue the run in this run directory."),
    run_root: Path = typer.Option(Path("runs"), "--run-root", help="Where run directories are created."),
    max_minutes: float = typer.Option(None, "--max-minutes", help="Stop (and checkpoint) after this long."),
    address: str = typer.Option(None, "--address", help="Ray cluster; default RAY_ADDRESS, else embedded."),
) -> None:
    """DAgger + BC distillation of the teacher on rendering rollout workers; writes student.npz, metrics,
    plots and report.md in the run directory."""
    from dexray.cluster.config import load_config, resume_config_path
    from dexray.cluster.g1_student import StudentTrainConfig, train_student

    overrides = list(set_) + ([f"teacher={teacher}"] if teacher else [])
    overrides += [f"init_student={init_student}"] if init_student else []
    if resume is not None:
        config = resume_config_path(resume, config, "G1 student")
    cfg = load_config(StudentTrainConfig, config, overrides)
    run, path, final = train_student(
        cfg,
        run_root=str(run_root),
        resume=str(resume) if resume else None,
        address=address,
        max_seconds=max_minutes * 60 if max_minutes else None,
        command=_command(),
    )
    if final:
        print(json.dumps(final, indent=2, default=float))
    print(f"run directory: {run.path}\nstudent: {path}\nreport: {run.report_path}")


@student_app.command("eval")
def eval_cmd(
    policy: Path = typer.Option(..., "--policy", help="A student.npz from `dexray g1 student train`."),
    episodes: int = typer.Option(10, "--episodes", help="Fresh-start episodes."),
    cycles: int = typer.Option(3, "--cycles", help="Cycles per episode (one long episode: e.g. 20)."),
    dr: str = typer.Option(
        "rig",
        "--dr",
        help="Visual look: rig (held out), full, off, without:<category>[,...] (training look without those) "
        "or rig-without:<category>[,...] (the rig's look with those nominal: where a look gap comes from).",
    ),
    seed: int = typer.Option(10_000, "--seed", help="Seed of the first episode (episode k uses seed + k)."),
    json_out: Path = typer.Option(None, "--json", help="Write the metrics here as JSON."),
) -> None:
    """Deterministic fresh-start episodes of a student in the vision env: cycle success, cycle time."""
    from dexray.cluster.g1_student import evaluate_student, vision_config
    from dexray.cluster.progress import progress
    from dexray.cluster.rundir import atomic_write_text
    from dexray.learners.student_nets import load_student

    if episodes < 1 or cycles < 1:
        raise UserError("--episodes and --cycles must be at least 1")
    student = load_student(policy)
    vision = vision_config(dr, student.cfg.image_size)
    with progress(episodes, "G1 student evaluation") as bar:
        metrics = evaluate_student(student, episodes, cycles, seed=seed, vision=vision, bar=bar)
    metrics = {"policy": str(policy), "dr": dr, **metrics}
    text = json.dumps(metrics, indent=2, default=float)
    if json_out is not None:
        atomic_write_text(json_out, text + "\n")
    print(text)
