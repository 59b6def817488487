"""The `dexray` command line: one sub-command per pipeline, `dexray bench ...` for benchmarks.

Every pipeline command runs on the embedded local two-core Ray cluster unless `--address` or
RAY_ADDRESS names an existing one, and each is a valid `ray job submit` entrypoint.
"""

from __future__ import annotations

import os
import sys
from importlib.metadata import version as _dist_version
from pathlib import Path

import typer

from dexray.cluster.errors import UserError

app = typer.Typer(
    help="dexray: distributed sim-to-real robot learning on Ray, MuJoCo and PyTorch.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
bench_app = typer.Typer(
    help="Benchmarks: JSON results with baselines measured in the same run.", no_args_is_help=True
)
app.add_typer(bench_app, name="bench")


def _register_subapps() -> None:
    from dexray.cluster.cluster_cli import app as cluster_app
    from dexray.cluster.ctr_cli import app as ctr_app
    from dexray.cluster.ctr_cli import bench_ctr_cmd
    from dexray.cluster.g1_cli import app as g1_app
    from dexray.cluster.g1_cli import bench_g1_cmd
    from dexray.cluster.g1_render_bench import bench_g1_render_cmd
    from dexray.cluster.grasp_cli import app as grasp_app
    from dexray.cluster.pendubot_cli import app as pendubot_app
    from dexray.cluster.piano_cli import app as piano_app

    app.add_typer(cluster_app, name="cluster", help="A local two-core Ray head: up, down, status.")
    app.add_typer(pendubot_app, name="pendubot")
    app.add_typer(grasp_app, name="grasp")
    app.add_typer(g1_app, name="g1")
    app.add_typer(piano_app, name="piano")
    app.add_typer(ctr_app, name="ctr")
    bench_app.command("g1")(bench_g1_cmd)
    bench_app.command("g1-render")(bench_g1_render_cmd)
    bench_app.command("ctr")(bench_ctr_cmd)


_register_subapps()

ADDRESS = typer.Option(
    None, "--address", help="Ray cluster address; default: RAY_ADDRESS, else an embedded local one."
)


def __version__() -> str:
    return _dist_version("dexray")


def _version(value: bool) -> None:
    if value:
        print(f"dexray {__version__()}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version."
    ),
) -> None:
    """dexray: distributed sim-to-real robot learning on Ray, MuJoCo and PyTorch."""


@bench_app.command("rollout")
def bench_rollout_cmd(
    env: str = typer.Option("pendubot", help="Env id, or 'pendubot' for dexray/Pendubot-v0."),
    num_envs: int = typer.Option(16, help="Envs per worker and in the SyncVectorEnv."),
    workers: int = typer.Option(2, help="Rollout workers on the cluster."),
    seconds: float = typer.Option(10.0, help="Seconds measured per configuration."),
    json_out: Path = typer.Option(None, "--json", help="Write the result here as JSON."),
    address: str = ADDRESS,
) -> None:
    """Env-steps/s: a plain loop, gymnasium SyncVectorEnv and dexray rollout workers, in one run."""
    from dexray.cluster.bench import bench_rollout, write_result
    from dexray.cluster.runtime import connect

    connect(address)
    env_id = "dexray/Pendubot-v0" if env == "pendubot" else env
    write_result(bench_rollout(env_id, num_envs=num_envs, num_workers=workers, seconds=seconds), json_out)


@bench_app.command("tqc")
def bench_tqc_cmd(
    env: str = typer.Option("pendubot", help="Env id, or 'pendubot' for dexray/Pendubot-v0."),
    quick: bool = typer.Option(
        False, "--quick", help="Only update throughput; skip the train-to-solve part."
    ),
    net: str = typer.Option("seed", help="'seed' (actor 2x400, critics 3x512) or 'small' (2x256 both)."),
    solve_env_steps: int = typer.Option(200_000, help="Env-step budget of each train-to-solve run."),
    solve_env: str = typer.Option(
        None,
        help="Env of the train-to-solve part (default: --env). 'pendubot' is solved by holding every target "
        "within 0.05 rad; any other env (e.g. Pendulum-v1) by a mean deterministic return ≥ --solve-return.",
    ),
    solve_return: float = typer.Option(-200.0, help="Mean return that counts as solved (non-pendubot envs)."),
    solve_seeds: int = typer.Option(
        3, help="Train-to-solve runs per learner (seeds 0..N-1); medians reported."
    ),
    json_out: Path = typer.Option(None, "--json", help="Write the result here as JSON."),
) -> None:
    """TQC updates/s against sb3-contrib's TQC configured identically, and env steps to solve."""
    from dexray.cluster.bench import bench_tqc, write_result

    if net not in ("seed", "small"):
        raise UserError(f"--net must be 'seed' or 'small', not {net!r}")
    ids = {"pendubot": "dexray/Pendubot-v0"}
    result = bench_tqc(
        ids.get(env, env),
        quick=quick,
        net=net,
        solve_env_steps=solve_env_steps,
        solve_env=ids.get(solve_env, solve_env),
        solve_return=solve_return,
        solve_seeds=solve_seeds,
    )
    write_result(result, json_out)


@bench_app.command("grasp")
def bench_grasp_cmd(
    seconds: float = typer.Option(30.0, help="Seconds of synthesis per (hand, object) pair."),
    baseline_seconds: float = typer.Option(30.0, help="Seconds of the baseline."),
    workers: int = typer.Option(2, help="Grasp workers (one per core)."),
    validate: int = typer.Option(40, "--validate", help="Grasps per pair validated in MuJoCo."),
    json_out: Path = typer.Option(None, "--json", help="Write the result here as JSON."),
    address: str = ADDRESS,
) -> None:
    """Valid grasps/s (Allegro and Shadow on the capsule) on the cluster, and a DexGraspNet-style baseline."""
    from dexray.cluster.bench import write_result
    from dexray.cluster.grasp_bench import bench_grasp
    from dexray.cluster.runtime import connect

    connect(address)
    write_result(bench_grasp(seconds=seconds, workers=workers, validate_n=validate,
                             baseline_seconds=baseline_seconds), json_out)  # fmt: skip


@app.command()
def compare(
    runs: list[Path] = typer.Argument(..., help="Run directories (each with a metrics.csv)."),
    key: str = typer.Option(
        "episode/return_mean",
        "--key",
        help="The metrics.csv column to compare, e.g. episode/cycle_success (G1: over the last 50 episodes).",
    ),
    label: list[str] = typer.Option([], "--label", help="One per run, in order; default: the run's name."),
    out: Path = typer.Option(None, "--out", help="Write the two-panel PNG (vs samples, vs wall-clock) here."),
    json_out: Path = typer.Option(None, "--json", help="Write the summary here as JSON."),
) -> None:
    """One metric of several runs against environment samples and wall-clock (scaling, ablations)."""
    import json

    from dexray.cluster.compare import compare_runs, markdown_table, run_label
    from dexray.cluster.rundir import atomic_write_text

    if label and len(label) != len(runs):
        raise UserError(f"--label was given {len(label)} times for {len(runs)} runs")
    labels = label or [run_label(r) for r in runs]
    if len(set(labels)) != len(labels):
        raise UserError(f"the runs' labels repeat ({', '.join(labels)}); name them with --label")
    result = compare_runs(dict(zip(labels, runs, strict=True)), key, out)
    if json_out is not None:
        atomic_write_text(json_out, json.dumps(result, indent=2) + "\n")
    print(markdown_table(result))
    if out is not None:
        print(f"plot: {out}")


@app.command()
def quickstart(
    run_root: Path = typer.Option(Path("runs"), "--run-root", help="Where the run directory is created."),
    train_steps: int = typer.Option(30_000, "--train-steps", help="Env steps of the short training."),
    address: str = ADDRESS,
    piano: bool = typer.Option(True, "--piano/--no-piano", help="Also run the piano rig segment (~1 min)."),
    g1: bool = typer.Option(True, "--g1/--no-g1", help="Also run the G1 rig segment (~1 min)."),
) -> None:
    """The main job: short TQC training, the shipped pendubot policy on the Zenoh rig, MCAP, plots, report;
    then the shipped piano trajectory on the piano rig with Stage 1 refinement, and the shipped G1 teacher
    through a place–pick cycle on the G1 rig."""
    from dexray.cluster.quickstart import quickstart as run_quickstart

    run_quickstart(str(run_root), train_steps, address, piano=piano, g1=g1)


def prefer_egl_without_display() -> None:
    """Without a display MuJoCo's default GL backend (GLFW) cannot render, so offscreen rendering (the G1
    head camera, grasp renders) uses EGL unless MUJOCO_GL says otherwise; rigs and Ray workers inherit it.
    Call before mujoco is imported."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"


def main() -> None:
    """Entry point: user mistakes end in one line on stderr and exit status 2."""
    prefer_egl_without_display()
    try:
        app()
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
