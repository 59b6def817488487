"""`dexray piano ...`: HandelBot — sim PPO, structured refinement and residual TD3 on the simulated rig, eval.

Every command works on one run directory per song (``runs/piano/<date-time>-<song>/``, created by
``train``); ``refine``, ``resrl`` and ``eval`` take it with ``--run``. ``all`` runs the three stages and the
evaluation for several songs in turn.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from dexray.cluster.errors import UserError

app = typer.Typer(
    help="HandelBot piano: PPO in sim → lateral refinement → residual TD3 on a Zenoh-linked simulated rig.",
    no_args_is_help=True,
)

CONFIG = typer.Option(None, "--config", help="YAML file overriding the defaults.")
SET = typer.Option([], "--set", help="Override one key, e.g. --set train.iterations=100.")
ADDRESS = typer.Option(None, "--address", help="Ray cluster; default RAY_ADDRESS, else embedded.")
RUN = typer.Option(..., "--run", help="The song's run directory (made by `dexray piano train`).")


def _run_config(run_dir: Path, config: Path | None, overrides: list[str]):
    """The run's saved config with ``--config`` / ``--set`` applied, and the opened run directory."""
    from dexray.cluster.config import load_config
    from dexray.cluster.piano import PianoConfig
    from dexray.cluster.rundir import RunDir

    run = RunDir.open(run_dir)
    if run.pipeline != "piano":
        raise UserError(f"{run_dir} is a {run.pipeline} run, not a piano run")
    base = config or run.config_path
    if not Path(base).is_file():
        raise UserError(f"{run_dir} has no config.yaml")
    return run, load_config(PianoConfig, base, overrides)


@app.command()
def train(
    song: str = typer.Option(
        "twinkle", "--song", help="twinkle, ode_to_joy, hot_cross_buns, prelude, fur_elise, or a .mid"
    ),
    config: Path = CONFIG,
    set_: list[str] = SET,
    resume: Path = typer.Option(None, "--resume", help="Continue the Stage-0 run in this run directory."),
    run_root: Path = typer.Option(Path("runs"), "--run-root", help="Where run directories are created."),
    max_minutes: float = typer.Option(None, "--max-minutes", help="Stop (and checkpoint) after this long."),
    address: str = ADDRESS,
) -> None:
    """Stage 0: PPO on the cluster's rollout workers; keeps the best-F1 deterministic rollout as τ_sim."""
    from dexray.cluster.config import load_config
    from dexray.cluster.piano import PianoConfig
    from dexray.cluster.piano import train as run_training

    if resume is not None:
        config = config or Path(resume) / "config.yaml"
        if not Path(config).is_file():
            raise UserError(f"{resume} is not a piano run directory (no config.yaml)")
        cfg = load_config(PianoConfig, config, list(set_))
    else:
        cfg = load_config(PianoConfig, config, [*set_, f"song={song}"])
    run = run_training(
        cfg,
        run_root=str(run_root),
        resume=str(resume) if resume else None,
        address=address,
        max_seconds=max_minutes * 60 if max_minutes else None,
    )
    print(f"run directory: {run.path}\ntrajectory: {run.path / 'stage0' / 'trajectory_sim.npz'}")


@app.command()
def refine(run_dir: Path = RUN, config: Path = CONFIG, set_: list[str] = SET) -> None:
    """Stage 1: structured lateral refinement of τ_sim on the rig (counts against the rig budget)."""
    from dexray.cluster.config import save_config
    from dexray.cluster.piano_stages import refine as run_refine
    from dexray.cluster.progress import progress

    run, cfg = _run_config(run_dir, config, set_)
    save_config(cfg, run.config_path)
    with progress(cfg.refine.max_iterations, f"piano refine {cfg.song}") as bar:
        summary = run_refine(cfg, run, bar=bar)
    print(
        f"refined: best F1 {summary['best']['f1']:.3f} at iteration {summary['best_iteration']}, "
        f"{summary['rig_steps']} of {summary['budget_steps']} rig steps"
    )


@app.command()
def resrl(
    run_dir: Path = RUN,
    variant: str = typer.Option(
        "handelbot",
        "--variant",
        help="handelbot (base τ*), resrl_sim (base τ_sim), resrl_scratch; with a suffix: an ablation",
    ),
    config: Path = CONFIG,
    set_: list[str] = SET,
    address: str = ADDRESS,
) -> None:
    """Stage 2: residual TD3 with guided noise on the rig, the learner as a Ray actor."""
    from dexray.cluster.config import save_config
    from dexray.cluster.piano_stages import resrl as run_resrl
    from dexray.cluster.piano_stages import stage2_budget
    from dexray.cluster.progress import progress
    from dexray.cluster.rundir import atomic_write_text

    run, cfg = _run_config(run_dir, config, set_)
    if not set_ and config is None:
        save_config(cfg, run.config_path)
    else:  # an ablation's overrides belong to that variant, not to the run
        out = Path(run.path) / "stage2" / variant
        out.mkdir(parents=True, exist_ok=True)
        save_config(cfg, out / "config.yaml")
        atomic_write_text(out / "overrides.txt", "\n".join(set_) + "\n")
    _, budget = stage2_budget(cfg, run, variant)
    with progress(budget, f"piano resrl {cfg.song} {variant}") as bar:
        summary = run_resrl(cfg, run, variant, address=address, bar=bar)
    print(
        f"{variant}: best eval F1 {summary['best_eval_f1']:.3f} (episode {summary['best_episode']}), "
        f"{summary['total_rig_steps']} of {summary['budget_steps']} rig steps"
    )


@app.command("eval")
def eval_cmd(
    run_dirs: list[Path] = typer.Option(
        ..., "--run", help="Run directories (one per song); repeat the option."
    ),
    json_out: Path = typer.Option(
        None, "--json", help="Write per-song, per-method metrics and the ratio here."
    ),
    methods: list[str] = typer.Option(
        [], "--method", help="Only these methods (repeatable); default: all found."
    ),
    episodes: int = typer.Option(
        None, "--episodes", help="Deterministic rig episodes per method (default 5)."
    ),
    out_dir: Path = typer.Option(
        None, "--out", help="Where the table and rasters go (default: <first run>/eval)."
    ),
) -> None:
    """F1 / precision / recall per song and method on the rig, ratio HandelBot / π_sim, raster PNGs."""
    from dexray.cluster.piano_eval import evaluate_many

    report = evaluate_many(
        run_dirs, json_out=json_out, methods=methods or None, episodes=episodes, out_dir=out_dir
    )
    print(report["table"])
    if json_out is not None:
        print(f"json: {json_out}")


@app.command("all")
def all_cmd(
    songs: list[str] = typer.Option(
        ["twinkle", "ode_to_joy", "hot_cross_buns", "prelude", "fur_elise"],
        "--song",
        help="Songs (repeatable).",
    ),
    set_: list[str] = SET,
    run_root: Path = typer.Option(Path("runs"), "--run-root"),
    minutes_per_song: float = typer.Option(None, "--train-minutes", help="Stage-0 time limit per song."),
    json_out: Path = typer.Option(Path("runs/piano/eval.json"), "--json"),
    address: str = ADDRESS,
) -> None:
    """Stages 0, 1, 2 (HandelBot, residual RL from π_sim and from scratch) and the evaluation, per song."""
    from dexray.cluster.config import load_config
    from dexray.cluster.piano import PianoConfig
    from dexray.cluster.piano import train as run_training
    from dexray.cluster.piano_eval import evaluate_many
    from dexray.cluster.piano_stages import refine as run_refine
    from dexray.cluster.piano_stages import resrl as run_resrl
    from dexray.cluster.piano_stages import stage2_budget
    from dexray.cluster.progress import progress

    runs = []
    for s in songs:
        cfg = load_config(PianoConfig, None, [*set_, f"song={s}"])
        run = run_training(
            cfg, run_root=str(run_root), address=address, max_seconds=(minutes_per_song or 0) * 60 or None
        )
        with progress(cfg.refine.max_iterations, f"piano refine {s}") as bar:
            run_refine(cfg, run, bar=bar)
        for variant in ("handelbot", "resrl_sim", "resrl_scratch"):
            with progress(stage2_budget(cfg, run, variant)[1], f"piano resrl {s} {variant}") as bar:
                run_resrl(cfg, run, variant, address=address, bar=bar)
        runs.append(run.path)
    report = evaluate_many(runs, json_out=json_out)
    print(report["table"])
    print(json.dumps({"ratio_handelbot_over_sim": report["ratio_handelbot_over_sim"]}))
