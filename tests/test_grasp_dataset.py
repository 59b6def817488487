"""Grasp datasets on a real local Ray cluster: sharded Parquet, resumable, lossless under a killed worker."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import ray

from dexray.cluster.errors import UserError
from dexray.cluster.grasp import GraspRunConfig, generate, resolve
from dexray.planners.grasp.validate import PROTOCOL

DEXRAY = str(Path(sys.executable).parent / "dexray")
CFG = GraspRunConfig(grasps_per_object=12, shard_size=4, num_workers=2, field={"n_configs": 1024})


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()


def test_generate_resume_and_killed_worker(local_ray, tmp_path):
    out = tmp_path / "ds"
    killed = []

    def kill_one(unit, workers):  # after the first shard, crash the other worker mid-unit
        if not killed:
            killed.append(unit.id)
            ray.kill(workers[-1], no_restart=False)

    totals = generate(["allegro"], ["sphere", "can"], CFG, str(out), on_unit=kill_one)
    assert killed and totals["grasps"] == 24
    shards = sorted(out.glob("shard-*.parquet"))
    assert len(shards) == 6 and not list(out.glob(".*tmp"))  # no half-written file left behind
    table = pq.read_table(shards[0])
    assert table.num_rows == 4 and len(table.column("q")[0].as_py()) == 16
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["identity"]["objects"]) == {"sphere", "can"} and len(manifest["shards"]) == 6
    assert manifest["identity"]["validation"] == PROTOCOL  # a protocol change is another run
    assert all(s["valid"] == 4 and s["synthesis_s"] > 0 for s in manifest["shards"].values())

    # the same command again writes nothing; with a shard lost, it rewrites only that one
    mtimes = {p.name: p.stat().st_mtime_ns for p in shards}
    generate(["allegro"], ["sphere", "can"], CFG, str(out))
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("shard-*.parquet")} == mtimes
    shards[2].unlink()
    generate(["allegro"], ["sphere", "can"], CFG, str(out))
    after = {p.name: p.stat().st_mtime_ns for p in out.glob("shard-*.parquet")}
    assert set(after) == set(mtimes) and sum(after[k] != mtimes[k] for k in mtimes) == 1

    # another run's directory is refused before anything is written
    with pytest.raises(UserError, match="another run"):
        generate(["allegro"], ["sphere"], CFG, str(out))
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("x")
    with pytest.raises(UserError, match="not empty"):
        generate(["allegro"], ["sphere"], CFG, str(tmp_path / "junk"))

    # inspect and render, as a person would run them
    env = {**os.environ, "MUJOCO_GL": "egl"}
    text = subprocess.run([DEXRAY, "grasp", "inspect", str(out)], capture_output=True, text=True, env=env)
    assert text.returncode == 0 and "| allegro | can | 12 |" in text.stdout, text.stderr[-2000:]
    png = tmp_path / "sheet.png"
    cmd = [DEXRAY, "grasp", "render", str(out), "--n", "4", "--out", str(png)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert r.returncode == 0 and png.stat().st_size > 20_000, r.stderr[-2000:]


def test_bad_input_is_one_line():
    with pytest.raises(UserError, match="unknown hand"):
        resolve("allegro,robotiq", "all")
    with pytest.raises(UserError, match="unknown object"):
        resolve("allegro", "teapot")
    cmd = [DEXRAY, "grasp", "generate", "--hands", "nope", "--out", "/tmp/x"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "unknown hand" in r.stderr


def test_shards_of_different_hands_share_one_schema(tmp_path):
    from dexray.actors.grasp_worker import GraspWorker, WorkUnit
    from dexray.cluster.dataset import ShardedDataset
    from dexray.planners.grasp.pipeline import GraspBatch

    def batch(nq, k, n=3):
        z = np.zeros
        quat = np.tile([1.0, 0, 0, 0], (n, 1))
        return GraspBatch(q=np.ones((n, nq)), object_pos=z((n, 3)), object_quat=quat, fingers=z((n, k), int),
                          contact_points=z((n, k, 3)), contact_normals=z((n, k, 3)),
                          residual=z(n), penetration=z(n), self_penetration=z(n), position_error=z(n),
                          contact_body=z((n, k), int), contact_local=z((n, k, 3)))  # fmt: skip

    class Obj:
        content_hash = "h"

    sim = {"success": np.ones(3, bool), "directions": np.full(3, 6), "displacement": np.zeros(3)}
    ds = ShardedDataset(tmp_path / "ds", "grasps", {"x": 1})
    for hand, nq, k in (("allegro", 16, 2), ("dclaw", 9, 3)):
        unit = WorkUnit(hand, "sphere", 0, 3, 0)
        ds.write(unit.id, GraspWorker._table(None, unit, Obj(), batch(nq, k), 3, sim), {"valid": 3})
    table = ds.read()
    assert table.num_rows == 6 and sorted({len(q) for q in table.column("q").to_pylist()}) == [9, 16]
