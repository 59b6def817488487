"""`dexray g1 ...`: the G1 loco-manipulation pipeline (VIRAL). `dexray g1 teacher demos|train|eval`."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from dexray.cluster.errors import UserError
from dexray.cluster.g1_hil import hil_cmd
from dexray.cluster.g1_student_cli import student_app
from dexray.cluster.g1_sysid_cli import sysid_cmd

app = typer.Typer(
    help="G1 loco-manipulation (VIRAL): privileged teacher over the WBC command API.", no_args_is_help=True
)
teacher_app = typer.Typer(
    help="The privileged teacher: RSI demonstrations, PPO training, evaluation.", no_args_is_help=True
)
app.add_typer(teacher_app, name="teacher")
app.command("hil")(hil_cmd)
app.add_typer(student_app, name="student")
app.command("sysid")(sysid_cmd)


def _object_pool(objects: str) -> tuple[str, ...]:
    """``--objects a,b,c`` as a tuple of names."""
    return tuple(name.strip() for name in objects.split(",") if name.strip())


@teacher_app.command("demos")
def demos_cmd(
    out: Path = typer.Option(..., "--out", help="Write the RSI demo file here (.npz)."),
    num: int = typer.Option(200, "--num", help="Successful demonstrations to keep."),
    seed: int = typer.Option(0, "--seed", help="Seed of the first fresh start (attempt k uses seed + k)."),
    cycles: int = typer.Option(
        1, "--cycles", help="Counted cycles per demonstration (after the first pick)."
    ),
) -> None:
    """Record scripted demonstrations (privileged state) as RSI snapshots; prints the demonstrator's stats."""
    from dexray.cluster.g1 import record

    if num < 1 or cycles < 1:
        raise UserError("--num and --cycles must be at least 1")
    stats = record(out, num_demos=num, seed=seed, cycles_per_demo=cycles)
    print(json.dumps(stats, indent=2, default=float))
    print(f"demos: {out}")


@teacher_app.command("bcdata")
def bcdata_cmd(
    out: Path = typer.Option(..., "--out", help="Write the BC data file here (.npz)."),
    episodes: int = typer.Option(40, "--episodes", help="Fresh-start episodes."),
    seed: int = typer.Option(0, "--seed", help="Seed of the first episode (episode k uses seed + k)."),
    noise: float = typer.Option(0.0, "--noise", help="DART: Gaussian noise on the executed action."),
    policy: Path = typer.Option(
        None, "--policy", help="DAgger: this teacher.npz acts, the demonstrator labels."
    ),
    beta: float = typer.Option(0.0, "--beta", help="DAgger: fraction of episodes the demonstrator acts."),
    cycles: int = typer.Option(3, "--cycles", help="Cycles per episode."),
    objects: str = typer.Option(
        "",
        "--objects",
        help="Comma-separated object pool (default: the teacher's eight); cylinder,cylinder#2,cylinder#3 "
        "circulates the cylinder alone.",
    ),
) -> None:
    """Record (observation, demonstrator action, reward) data for behaviour cloning."""
    from dexray.cluster.g1 import G1EnvConfig
    from dexray.cluster.g1_bc import record

    if episodes < 1 or cycles < 1 or noise < 0 or not 0 <= beta <= 1:
        raise UserError("--episodes and --cycles must be at least 1, --noise ≥ 0, --beta in [0, 1]")
    env = G1EnvConfig(max_cycles=cycles, max_seconds=30.0 * (cycles + 1))
    if objects:
        env.objects = list(_object_pool(objects))
    stats = record(
        out, episodes, seed=seed, noise=noise, policy=str(policy) if policy else None, beta=beta, env=env
    )
    print(json.dumps(stats, indent=2, default=float))
    print(f"BC data: {out}")


@teacher_app.command("bc")
def bc_cmd(
    data: list[Path] = typer.Option(
        ..., "--data", help="BC data file(s) from `bcdata` (repeat to aggregate)."
    ),
    config: Path = typer.Option(None, "--config", help="YAML file overriding the defaults."),
    set_: list[str] = typer.Option([], "--set", help="Override one key, e.g. --set epochs=20."),
    run_root: Path = typer.Option(Path("runs"), "--run-root", help="Where run directories are created."),
) -> None:
    """Behaviour-clone the demonstrator into the teacher network; writes bc.pt (for `train --init-bc`)."""
    from dexray.cluster.config import load_config
    from dexray.cluster.g1_bc import BCConfig, train_bc

    cfg = load_config(BCConfig, config, list(set_))
    cfg.data = [str(p) for p in data]
    run, init, final = train_bc(cfg, run_root=str(run_root))
    print(json.dumps(final, indent=2, default=float))
    print(
        f"run directory: {run.path}\ninit: {init}\n"
        f"policy: {run.path / 'teacher.npz'}\nreport: {run.report_path}"
    )


@teacher_app.command("train")
def train_cmd(
    config: Path = typer.Option(None, "--config", help="YAML file overriding the defaults."),
    set_: list[str] = typer.Option([], "--set", help="Override one key, e.g. --set num_workers=1."),
    demos: Path = typer.Option(None, "--demos", help="RSI demo file (sets env.demos); none: no RSI."),
    init_bc: Path = typer.Option(None, "--init-bc", help="Start from a `bc` run's bc.pt (sets init_bc)."),
    resume: Path = typer.Option(None, "--resume", help="Continue the run in this run directory."),
    run_root: Path = typer.Option(Path("runs"), "--run-root", help="Where run directories are created."),
    max_minutes: float = typer.Option(None, "--max-minutes", help="Stop (and checkpoint) after this long."),
    address: str = typer.Option(None, "--address", help="Ray cluster; default RAY_ADDRESS, else embedded."),
) -> None:
    """Train the privileged PPO teacher on rollout workers; writes teacher.npz, metrics, plots, report."""
    from dexray.cluster.config import load_config, resume_config_path
    from dexray.cluster.g1 import TeacherTrainConfig, train_teacher

    overrides = (
        list(set_) + ([f"env.demos={demos}"] if demos else []) + ([f"init_bc={init_bc}"] if init_bc else [])
    )
    if resume is not None:
        config = resume_config_path(resume, config, "G1 teacher")
    cfg = load_config(TeacherTrainConfig, config, overrides)
    run, path, final = train_teacher(
        cfg,
        run_root=str(run_root),
        resume=str(resume) if resume else None,
        address=address,
        max_seconds=max_minutes * 60 if max_minutes else None,
    )
    print(json.dumps(final, indent=2, default=float))
    print(f"run directory: {run.path}\npolicy: {path}\nreport: {run.report_path}")


@teacher_app.command("eval")
def eval_cmd(
    policy: str = typer.Option(..., "--policy", help="A teacher.npz, or 'scripted' for the demonstrator."),
    episodes: int = typer.Option(10, "--episodes", help="Fresh-start episodes."),
    cycles: int = typer.Option(3, "--cycles", help="Cycles per episode (one long episode: e.g. 20)."),
    seed: int = typer.Option(10_000, "--seed"),
    json_out: Path = typer.Option(
        None, "--json", help="Write the metrics, with one row per episode, here as JSON."
    ),
    workers: int = typer.Option(
        1, "--workers", help="Ray actors running episodes side by side (1: this process, no Ray)."
    ),
    address: str = typer.Option(None, "--address", help="Ray cluster; default RAY_ADDRESS, else embedded."),
    objects: str = typer.Option(
        "", "--objects", help="Comma-separated object pool the loop draws from (default: the eight)."
    ),
) -> None:
    """Deterministic fresh-start episodes: cycle success, consecutive cycles, cycle time, failures."""
    from dexray.cluster.g1 import TeacherPolicy, evaluate_teacher
    from dexray.cluster.rundir import atomic_write_text

    if episodes < 1 or cycles < 1 or workers < 1:
        raise UserError("--episodes, --cycles and --workers must be at least 1")
    act = "scripted" if policy == "scripted" else TeacherPolicy.load(policy).act
    if workers > 1:
        from dexray.cluster.runtime import connect

        connect(address)
    env_kwargs = None
    if objects:
        from dexray.actors.envs.g1_placepick import G1PlacePickConfig

        env_kwargs = {"objects": _object_pool(objects)}
        G1PlacePickConfig.from_kwargs(**env_kwargs)  # a bad pool is one line here, not a worker traceback
    result = evaluate_teacher(
        act, episodes, cycles, seed=seed, env_kwargs=env_kwargs, per_episode=True, workers=workers
    )
    text = json.dumps(result, indent=2, default=float)
    if json_out is not None:
        atomic_write_text(json_out, text + "\n")
    print(text)


def bench_g1_cmd(
    seconds: float = typer.Option(5.0, help="CPU seconds measured per configuration."),
    policy: str = typer.Option(None, "--policy", help="A teacher.npz to evaluate as well."),
    episodes: int = typer.Option(4, "--episodes", help="Fresh-start episodes per evaluated controller."),
    cycles: int = typer.Option(3, "--cycles", help="Cycles per episode."),
    json_out: Path = typer.Option(None, "--json", help="Write the result here as JSON."),
) -> None:
    """G1 teacher env steps/s per core vs plain mj_step in one run, and cycle metrics (`dexray bench g1`)."""
    from dexray.cluster.bench import write_result
    from dexray.cluster.g1 import bench_g1

    write_result(bench_g1(seconds=seconds, policy=policy, episodes=episodes, max_cycles=cycles), json_out)


def main() -> None:
    """`python -m dexray.cluster.g1_cli ...` (until `dexray g1` is wired): user mistakes exit 2."""
    import sys

    try:
        app()
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
