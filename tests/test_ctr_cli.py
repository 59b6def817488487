"""`dexray ctr` and `dexray bench ctr` from the command line: help, one-line user errors, and a tiny
bench (one planar-pushing goal per method) whose JSON carries the issue's keys and which resumes
from its episodes file instead of recomputing them."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

DEXRAY = str(Path(sys.executable).parent / "dexray")


def run(*args, timeout=300):
    return subprocess.run([DEXRAY, *args], capture_output=True, text=True, timeout=timeout)


def test_help_explains_the_commands():
    out = run("ctr", "--help")
    assert out.returncode == 0 and "roadmap" in out.stdout and "bench ctr" in out.stdout
    out = run("ctr", "roadmap", "--help")
    assert out.returncode == 0 and all(c in out.stdout for c in ("build", "query", "execute"))
    out = run("bench", "ctr", "--help")
    assert out.returncode == 0 and "R-CTR vs CTR vs ETR" in out.stdout and "--budget-s" in out.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["bench", "ctr", "--systems", "moon"], "unknown CTR system moon"),
        (["bench", "ctr", "--sweep-radii", "0.01,wide"], "--sweep-radii takes comma-separated floats"),
        (["ctr", "roadmap", "query", "/nonexistent/run", "--goal", "1"], "run directory not found"),
        (["ctr", "roadmap", "build", "--set", "roadmap.n_yaw=6"], "multiple of 4"),
        (["ctr", "roadmap", "build", "--set", "roadmap.nope=1"], "unknown config key 'roadmap.nope'"),
    ],
)
def test_user_mistakes_are_one_line(args, message, tmp_path):
    if args[:3] == ["ctr", "roadmap", "build"]:
        args = [*args, "--runs", str(tmp_path)]
    out = run(*args)
    assert out.returncode == 2, out.stderr
    lines = [line for line in out.stderr.strip().splitlines() if not line.startswith("[")]
    assert lines[-1].startswith("error: ") and message in lines[-1], out.stderr
    assert "Traceback" not in out.stderr


def test_query_and_execute_arguments_are_checked(tmp_path):
    from dexray.cluster.rundir import RunDir

    run_dir = RunDir.create("ctr", "empty", tmp_path).path
    out = run("ctr", "roadmap", "query", str(run_dir), "--goal", "ninety")
    assert out.returncode == 2 and "not an angle: 'ninety'" in out.stderr
    out = run("ctr", "roadmap", "query", str(run_dir), "--goal", "90deg")
    assert out.returncode == 2 and "has no roadmap" in out.stderr
    out = run("ctr", "roadmap", "execute", str(run_dir))
    assert out.returncode == 2 and "give --goal YAW" in out.stderr


def test_tiny_bench_writes_the_issue_keys_and_resumes(tmp_path):
    args = ["bench", "ctr", "--goals", "1", "--systems", "planar_pushing", "--sweep-goals", "0"]
    args += ["--second-order-goals", "0", "--no-roadmap", "--work-dir", str(tmp_path / "w")]
    out = run(*args, "--json", str(tmp_path / "a.json"))
    assert out.returncode == 0, out.stderr[-2000:]
    a = json.loads((tmp_path / "a.json").read_text())
    assert a["complete"] and a["sizes"]["ablation_goals_per_system"] == 1
    per = a["ablation"]["planar_pushing"]
    assert set(per) == {"rctr", "ctr", "etr"}
    for m in per.values():
        assert m["n_goals"] == 1
        # a hard goal is ≥ 12 cm or 0.15 rad away; MPC must end far closer than it started
        assert 0 <= m["mean_pos_err_m"] < 0.06 and np.isfinite(m["mean_rot_err_rad"])
    assert 0 < a["socp_solve_ms_p50"] <= a["socp_solve_ms_p99"] < 1e3
    assert a["roadmap_build_s"] is None and a["consecutive_edges"] is None
    assert "| planar_pushing | rctr | 1 |" in (tmp_path / "w" / "ablation.md").read_text()
    episodes = (tmp_path / "w" / "episodes.jsonl").read_text().splitlines()
    assert len(episodes) == 3
    out = run(*args, "--json", str(tmp_path / "b.json"))  # resumed: nothing left to compute
    assert out.returncode == 0, out.stderr[-2000:]
    b = json.loads((tmp_path / "b.json").read_text())
    assert (tmp_path / "w" / "episodes.jsonl").read_text().splitlines() == episodes
    assert b["ablation"] == a["ablation"] and b["bench_wall_s"] < a["bench_wall_s"]


@pytest.mark.slow
def test_quick_bench_runs_every_part(tmp_path):
    """`dexray bench ctr --quick` end to end (≈5 min on 2 shared cores): ablation, sweep, second-order
    comparison, a quick roadmap built by planner actors and a 4-edge tour on the MuJoCo plant."""
    out = run("bench", "ctr", "--quick", "--work-dir", str(tmp_path), "--json", str(tmp_path / "q.json"),
              timeout=1200)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    q = json.loads((tmp_path / "q.json").read_text())
    assert q["complete"], q["parts_complete"]
    assert len(q["ablation"]) == 3 and q["sweep"]["plot"] and Path(q["sweep"]["plot"]).is_file()
    assert q["roadmap_build_s"] > 0 and q["consecutive_edges"] is not None
    assert (tmp_path / "second_order.md").is_file()
