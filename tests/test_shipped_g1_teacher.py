"""The shipped G1 teacher: it loads with its layout, and completes a place–pick cycle as its README says."""

from pathlib import Path

from dexray.actors.envs import g1_obs as L
from dexray.cluster.g1 import TeacherPolicy, evaluate_teacher

SHIPPED = Path(__file__).resolve().parents[1] / "assets" / "policies" / "g1_teacher_bc.npz"
SEED_10032_OBJECTS = ["bottle", "spray_can", "can"]


def test_layout_and_provenance():
    policy = TeacherPolicy.load(SHIPPED)
    assert policy.meta["obs_layout"] == L.OBS_LAYOUT and policy.meta["action_mode"] == "delta"
    assert policy.layers[0][0].shape == (L.TEACHER_DIM, 512) and policy.layers[-1][0].shape[1] == L.ACTION_DIM
    assert policy.meta["command"].startswith("dexray g1 teacher bc")


def test_completes_a_cycle_from_a_fresh_start():
    """Seed 10032 (bottle, spray can, can): measured 3 of 3 cycles in the 60-episode evaluation."""
    stats = evaluate_teacher(
        TeacherPolicy.load(SHIPPED).act, episodes=1, max_cycles=1, seed=10032, per_episode=True
    )
    assert stats["cycles"] == 1.0 and stats["bootstrap_failures"] == 0.0, stats
    assert stats["per_episode"] == [
        {"seed": 10032, "objects": SEED_10032_OBJECTS, "cycles": 1, "failure": None}
    ]
    assert sum(stats["failures"].values()) == 0
    assert 10.0 < stats["cycle_time_s"] < 30.0, stats  # the 60 episodes: 17–19 s per cycle


def test_ray_actors_evaluate_the_same_episodes_as_one_process():
    """Two actors on the embedded cluster, episodes handed out as actors free up: rows in seed order,
    the same as in one process."""
    act = TeacherPolicy.load(SHIPPED).act
    serial = evaluate_teacher(act, episodes=2, max_cycles=1, seed=10032, per_episode=True)
    parallel = evaluate_teacher(act, episodes=2, max_cycles=1, seed=10032, per_episode=True, workers=2)
    assert parallel == serial
    assert [r["seed"] for r in parallel["per_episode"]] == [10032, 10033]


def test_eval_draws_the_loop_from_the_given_object_pool(tmp_path):
    """`dexray g1 teacher eval --objects`: the generalisation study evaluates a teacher on another pool
    (here the cylinder-only loop); a pool that is not one is refused before any episode runs."""
    import json

    from typer.testing import CliRunner

    from dexray.cluster.g1_cli import app

    pool = ["cylinder", "cylinder#2", "cylinder#3"]
    out = tmp_path / "eval.json"
    args = ["teacher", "eval", "--policy", str(SHIPPED), "--episodes", "1", "--cycles", "1"]
    args += ["--seed", "10032"]
    res = CliRunner().invoke(app, [*args, "--objects", ",".join(pool), "--json", str(out)])
    assert res.exit_code == 0, res.output
    (row,) = json.loads(out.read_text())["per_episode"]
    assert sorted(row["objects"]) == sorted(pool)
    bad = CliRunner().invoke(app, [*args, "--objects", "cylinder,cylinder"])
    assert bad.exit_code != 0 and "circulates 3 objects" in str(bad.exception), bad.output
