"""The shipped G1 teachers (the BC clone and its PPO fine-tune): they load with their layout, and
complete a place–pick cycle as assets/policies/README.md says."""

from pathlib import Path

import pytest

from dexray.actors.envs import g1_obs as L
from dexray.cluster.g1 import TeacherPolicy, evaluate_teacher

POLICIES = Path(__file__).resolve().parents[1] / "assets" / "policies"
SHIPPED = POLICIES / "g1_teacher_bc.npz"
SHIPPED_PPO = POLICIES / "g1_teacher_ppo.npz"
TEACHERS = {"bc": SHIPPED, "ppo": SHIPPED_PPO}
SEED_10032_OBJECTS = ["bottle", "spray_can", "can"]


@pytest.mark.parametrize("kind", TEACHERS)
def test_layout_and_provenance(kind):
    policy = TeacherPolicy.load(TEACHERS[kind])
    assert policy.meta["obs_layout"] == L.OBS_LAYOUT and policy.meta["action_mode"] == "delta"
    assert policy.layers[0][0].shape == (L.TEACHER_DIM, 512) and policy.layers[-1][0].shape[1] == L.ACTION_DIM
    if kind == "bc":
        assert policy.meta["command"].startswith("dexray g1 teacher bc")
    else:  # PPO from the clone's run (bc-v4-long64), 200k env steps in 4096-step batches (g1_teacher_ppo.sh)
        assert policy.meta["command"].startswith("dexray g1 teacher train --config assets/configs/")
        assert policy.meta["init_bc"].endswith("-bc-v4-long64/bc.pt") and policy.meta["env_steps"] >= 200_000
        assert "steps_per_iteration=512" in policy.meta["command"]


@pytest.mark.parametrize("kind", TEACHERS)
def test_completes_a_cycle_from_a_fresh_start(kind):
    """Seed 10032 (bottle, spray can, can): 3 of 3 cycles in the 60-episode evaluation of either."""
    stats = evaluate_teacher(
        TeacherPolicy.load(TEACHERS[kind]).act, episodes=1, max_cycles=1, seed=10032, per_episode=True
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


def test_ppo_fine_tune_outlasts_the_clone_in_a_long_episode():
    """Seed 20004 (can, box, cylinder), one 20-cycle episode: the clone stops after 10 cycles on a stage
    timeout, its PPO fine-tune completes all 20 (over seeds 20000–20015: 9 of 16 such episodes against 1;
    assets/policies/README.md)."""
    rows = {
        kind: evaluate_teacher(
            TeacherPolicy.load(TEACHERS[kind]).act, episodes=1, max_cycles=20, seed=20004, per_episode=True
        )["per_episode"][0]
        for kind in TEACHERS
    }
    assert rows["bc"]["objects"] == rows["ppo"]["objects"] == ["can", "box", "cylinder"]
    assert (rows["bc"]["cycles"], rows["bc"]["failure"]) == (10, "timeout"), rows
    assert (rows["ppo"]["cycles"], rows["ppo"]["failure"]) == (20, None), rows
