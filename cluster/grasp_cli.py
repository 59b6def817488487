"""`dexray grasp ...`: generate, inspect and render Contact-Field grasp datasets."""

from __future__ import annotations

import json
from pathlib import Path

import typer

app = typer.Typer(
    help="Contact-Field grasp synthesis (Lightning Grasp) on CPU workers: datasets of valid grasps."
)


@app.command()
def generate(
    hands: str = typer.Option(
        "allegro", "--hands", help="Comma-separated hands, or 'all' (allegro,leap,shadow,dclaw)."
    ),
    objects: str = typer.Option(
        "all", "--objects", help="Comma-separated object ids or mesh paths, or 'all'."
    ),
    grasps_per_object: int = typer.Option(100, "--grasps-per-object", min=1),
    out: Path = typer.Option(..., "--out", help="Dataset directory (sharded Parquet + manifest.json)."),
    shard_size: int = typer.Option(50, "--shard-size", min=1, help="Grasps per work unit and shard."),
    workers: int = typer.Option(2, "--workers", min=1, help="Grasp worker actors."),
    no_validate: bool = typer.Option(False, "--no-validate", help="Skip the MuJoCo validation."),
    seed: int = typer.Option(0, "--seed"),
    address: str = typer.Option(None, "--address", help="Ray cluster; default RAY_ADDRESS, else embedded."),
) -> None:
    """Synthesise, filter and validate grasps; rerunning the same command completes a partial dataset."""
    from dexray.cluster.grasp import GraspRunConfig, resolve
    from dexray.cluster.grasp import generate as run

    hand_list, obj_list = resolve(hands, objects)
    cfg = GraspRunConfig(grasps_per_object=grasps_per_object, shard_size=shard_size, num_workers=workers,
                         seed=seed, validate=not no_validate)  # fmt: skip
    totals = run(hand_list, obj_list, cfg, str(out), address=address)
    print(json.dumps(totals, indent=2))
    print(f"dataset: {out}")


@app.command()
def inspect(directory: Path = typer.Argument(..., help="A dataset directory.")) -> None:
    """Print per hand and object: grasps, simulation success, penetration, diversity, throughput."""
    from dexray.cluster.dataset import ShardedDataset
    from dexray.cluster.grasp import statistics, timing_rows

    ds = ShardedDataset.open(directory)
    stats = statistics(ds.read())
    speed = {(r["hand"], r["object"]): r for r in timing_rows(ds.manifest)}
    print("| hand | object | grasps | valid/s per worker | sim success | median pen. (mm) | PC1 var. |")
    print("|---|---|---|---|---|---|---|")
    for r in stats:
        v = speed.get((r["hand"], r["object"]), {}).get("valid_grasps_per_worker_s", float("nan"))
        print(f"| {r['hand']} | {r['object']} | {r['grasps']} | {v:.1f} | {r['sim_success_rate']:.2f} | "
              f"{r['median_penetration_mm']:.2f} | {r['pc1_explained_variance']:.2f} |")  # fmt: skip
    totals = ds.manifest.get("totals", {})
    if "stage_fraction" in totals:
        split = ", ".join(f"{k} {100 * v:.0f}%" for k, v in totals["stage_fraction"].items())
        print(f"\ntime split: {split}")


@app.command()
def render(
    directory: Path = typer.Argument(..., help="A dataset directory."),
    n: int = typer.Option(8, "--n", min=1, help="How many grasps to draw."),
    out: Path = typer.Option(None, "--out", help="PNG path (default DIR/grasps.png)."),
    seed: int = typer.Option(0, "--seed"),
) -> None:
    """Render sample grasps offscreen with MuJoCo (EGL on the CPU) into one PNG contact sheet."""
    from dexray.cluster.dataset import ShardedDataset
    from dexray.cluster.grasp_render import render_grasps

    ds = ShardedDataset.open(directory)
    path = render_grasps(ds.read(), n, out or Path(directory) / "grasps.png", seed)
    print(f"image: {path}")
