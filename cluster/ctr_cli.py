"""`dexray ctr ...`: Contact-Trust-Region planning; `dexray ctr roadmap build | query | execute`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer

app = typer.Typer(help="Contact-Trust-Region planning: the Allegro-cube roadmap served by planner actors.")
roadmap_app = typer.Typer(
    help="Build the roadmap with planner actors, query it, execute it on the MuJoCo plant."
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
