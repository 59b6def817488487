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
