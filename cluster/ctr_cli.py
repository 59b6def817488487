"""`dexray ctr ...`: Contact-Trust-Region planning; `dexray ctr roadmap build | query | execute`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer

app = typer.Typer(
    help="Contact-Trust-Region planning: the Allegro-cube roadmap served by planner actors"
    " (measurements: `dexray bench ctr`).",
    no_args_is_help=True,
)
roadmap_app = typer.Typer(
    help="Build the roadmap with planner actors, query it, execute it on the MuJoCo plant.",
    no_args_is_help=True,
)
app.add_typer(roadmap_app, name="roadmap")


def _angle(text: str) -> float:
    """An angle in radians, or in degrees with a trailing 'deg' (e.g. 90deg)."""
    from dexray.cluster.errors import UserError

    t = text.strip().lower()
    try:
        return math.radians(float(t[:-3])) if t.endswith("deg") else float(t)
    except ValueError:
        raise UserError(f"not an angle: {text!r} (radians, or degrees as e.g. 90deg)") from None


@roadmap_app.command("build")
def build_cmd(
    config: Path = typer.Option(None, "--config", help="YAML file overriding the defaults."),
    set_: list[str] = typer.Option([], "--set", help="Override one key, e.g. --set roadmap.n_yaw=16."),
    runs_root: Path = typer.Option(Path("runs"), "--runs", help="Runs root (the run goes to RUNS/ctr/...)."),
    workers: int = typer.Option(None, "--workers", min=1, help="Planner actors (default 2)."),
    quick: bool = typer.Option(
        False, "--quick", help="A small roadmap (8 vertices per turn), for a smoke test."
    ),
    address: str = typer.Option(None, "--address", help="Ray cluster; default RAY_ADDRESS, else embedded."),
) -> None:
    """Synthesise the vertices' contact configurations and compute the edges with planner actors."""
    from dexray.cluster.config import load_config
    from dexray.cluster.ctr import QUICK_OVERRIDES, RoadmapConfig, build

    cfg = load_config(RoadmapConfig, config, (QUICK_OVERRIDES if quick else []) + list(set_))
    if workers:
        cfg.workers = workers
    summary = build(cfg, runs_root, address=address)
    print(json.dumps(summary, indent=2, default=float))
    print(f"run directory: {summary['run_dir']}")


@roadmap_app.command("query")
def query_cmd(
    run_dir: Path = typer.Argument(..., help="A roadmap run directory."),
    start: str = typer.Option("0", "--start", help="Start cube yaw (rad, or e.g. 30deg)."),
    goal: str = typer.Option(..., "--goal", help="Goal cube yaw (rad, or e.g. 180deg)."),
) -> None:
    """Nearest vertices of start and goal, and the shortest edge path between them."""
    from dexray.cluster.ctr import query

    print(json.dumps(query(run_dir, _angle(start), _angle(goal)), indent=2))


@roadmap_app.command("execute")
def execute_cmd(
    run_dir: Path = typer.Argument(..., help="A roadmap run directory."),
    start: str = typer.Option("0", "--start", help="Start cube yaw (rad, or e.g. 30deg)."),
    goal: str = typer.Option(None, "--goal", help="Goal yaw: execute the query's path."),
    tour: int = typer.Option(0, "--tour", min=0, help="Instead of a goal: a random tour of N edges."),
    seed: int = typer.Option(0, "--seed"),
    keep_going: bool = typer.Option(False, "--keep-going", help="Do not stop at the first failed edge."),
    name: str = typer.Option(None, "--name", help="Execution log name (RUN/executions/NAME.jsonl)."),
    budget_s: float = typer.Option(None, "--budget-s", help="Stop after this many seconds (resumable)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the execution called --name."),
) -> None:
    """Run edges one after another on the second-order MuJoCo plant; count consecutive successes."""
    from dexray.cluster.ctr import execute
    from dexray.cluster.errors import UserError

    if goal is None and not tour:
        raise UserError("give --goal YAW (execute a query's path) or --tour N (a random tour)")
    if resume and not name:
        raise UserError("--resume needs the --name of the execution to continue")
    out = execute(
        run_dir,
        start_yaw=_angle(start),
        goal_yaw=None if goal is None else _angle(goal),
        tour_edges=tour,
        seed=seed,
        name=name,
        stop_on_failure=not keep_going,
        budget_s=budget_s,
        resume=resume,
    )
    print(json.dumps(out, indent=2, default=float))


def _systems(text: str) -> tuple[str, ...]:
    from dexray.cluster.errors import UserError
    from dexray.planners.ctr.setups import SYSTEMS

    names = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [s for s in names if s not in SYSTEMS]
    if bad or not names:
        raise UserError(f"unknown CTR system {', '.join(bad) or repr(text)}; known: {', '.join(SYSTEMS)}")
    return names


def _numbers(text: str, kind, flag: str) -> tuple:
    from dexray.cluster.errors import UserError

    try:
        vals = tuple(kind(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise UserError(f"{flag} takes comma-separated {kind.__name__}s, not {text!r}") from None
    if not vals or min(vals) <= 0:
        raise UserError(f"{flag} needs positive values, got {text!r}")
    return vals


def bench_ctr_cmd(
    json_out: Path = typer.Option(None, "--json", help="Write the result here as JSON."),
    work_dir: Path = typer.Option(
        Path("runs/ctr-bench"), "--work-dir", help="Episodes, plots and the roadmap run (resumable)."
    ),
    goals: int = typer.Option(100, "--goals", min=0, help="Ablation goals per system (0: skip)."),
    systems: str = typer.Option(
        "planar_pushing,iiwa_bimanual,allegro_hand", "--systems", help="Comma-separated ablation systems."
    ),
    sweep_goals: int = typer.Option(8, "--sweep-goals", min=0, help="Goals per r x H cell (0: skip)."),
    sweep_radii: str = typer.Option(
        "0.005,0.01,0.02,0.04,0.08", "--sweep-radii", help="Trust-region radii r of the sweep."
    ),
    sweep_horizons: str = typer.Option("2,5,10,20,30", "--sweep-horizons", help="Horizons H of the sweep."),
    second_order_goals: int = typer.Option(
        10, "--second-order-goals", min=0, help="Goals per system for open/closed loop (0: skip)."
    ),
    roadmap: bool = typer.Option(
        True, "--roadmap/--no-roadmap", help="Build the Allegro roadmap and tour it."
    ),
    roadmap_quick: bool = typer.Option(False, "--roadmap-quick", help="The small (16-yaw) roadmap."),
    tour_edges: int = typer.Option(150, "--tour-edges", min=0, help="Edges of the roadmap tour."),
    workers: int = typer.Option(2, "--workers", min=1, help="Planner actors of the roadmap build."),
    budget_s: float = typer.Option(None, "--budget-s", help="Stop after this many seconds; rerun resumes."),
    quick: bool = typer.Option(False, "--quick", help="Smoke-test sizes (3 goals, 3x3 sweep, 4 edges)."),
    address: str = typer.Option(None, "--address", help="Ray cluster; default RAY_ADDRESS, else embedded."),
) -> None:
    """R-CTR vs CTR vs ETR, the r x H sweep, open vs closed loop, SOCP p50/p99, roadmap build and tour."""
    from dexray.cluster.ctr_bench import bench_ctr

    bench_ctr(
        json_out,
        work_dir,
        n_goals=goals,
        systems=_systems(systems),
        sweep_goals=sweep_goals,
        sweep_radii=_numbers(sweep_radii, float, "--sweep-radii"),
        sweep_horizons=_numbers(sweep_horizons, int, "--sweep-horizons"),
        second_order_goals=second_order_goals,
        roadmap=roadmap,
        roadmap_quick=roadmap_quick,
        tour_edges=tour_edges,
        workers=workers,
        budget_s=budget_s,
        address=address,
        quick=quick,
    )
