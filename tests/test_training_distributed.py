"""Off-policy training on real Ray clusters: it learns, survives a killed worker, spans two nodes."""

import numpy as np
import pytest
import ray
from ray.cluster_utils import Cluster

from dexray.cluster.errors import UserError
from dexray.cluster.offpolicy import OffPolicyConfig, train_offpolicy
from dexray.learners.tqc import TQCConfig


def small_config(**overrides) -> OffPolicyConfig:
    tqc = TQCConfig(
        actor_hidden=[64, 64], critic_hidden=[128, 128], batch_size=128, lr=1e-3, buffer_size=50_000
    )
    base = dict(
        num_workers=2,
        envs_per_worker=4,
        steps_per_sample=25,
        total_env_steps=8_000,
        warmup_env_steps=1_000,
        learner_cpus=1.0,
        worker_cpus=0.5,
        tqc=tqc,
    )
    return OffPolicyConfig(**(base | overrides))


@pytest.fixture
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()


def test_tqc_learns_pendulum_and_survives_a_killed_worker(local_ray):
    killed = {}

    def kill_once(state, workers):
        if state.iteration == 4 and not killed:
            killed["pid"] = ray.get(workers[0].where.remote())["pid"]
            ray.kill(workers[0], no_restart=False)  # a crash: Ray restarts the actor

    state, _ = train_offpolicy(small_config(), "Pendulum-v1", {}, on_iteration=kill_once)
    assert killed and state.worker_restarts >= 1
    assert state.env_steps >= 8_000
    returns = [h["episode/return_mean"] for h in state.history if "episode/return_mean" in h]
    # random actions score about −1200 on Pendulum; TQC reaches better than −600 within 8k steps
    assert np.mean(returns[:2]) < -900
    assert max(returns[-3:]) > -600


def test_training_spans_two_nodes():
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    ray.init(address=cluster.address)
    try:
        seen = set()

        def record(state, workers):
            seen.update(
                ray.get([w.where.remote() for w in workers])[i]["node_id"] for i in range(len(workers))
            )

        cfg = small_config(total_env_steps=1_200, warmup_env_steps=400, learner_cpus=0.5, worker_cpus=0.5)
        state, weights = train_offpolicy(cfg, "Pendulum-v1", {}, on_iteration=record)
        assert len(seen) == 2, "SPREAD should put one worker on each node"
        assert state.env_steps >= 1_200 and all(np.isfinite(v).all() for v in weights.values())
    finally:
        ray.shutdown()
        cluster.shutdown()


def test_teacher_batches_feed_the_replay_but_not_the_policy_statistics(local_ray):
    from dexray.cluster.pendubot import teacher_for

    cfg = small_config(total_env_steps=1_400, warmup_env_steps=200, teacher_fraction=1.0, teacher_noise=0.0)
    with pytest.raises(UserError, match="teacher"):
        train_offpolicy(cfg, "dexray/Pendubot-v0", {})
    state, _ = train_offpolicy(
        cfg, "dexray/Pendubot-v0", {"max_episode_steps": 50}, teacher=teacher_for("accel")
    )
    assert state.env_steps >= 1_400
    # every post-warm-up batch came from the teacher: no policy episode statistics were recorded
    assert all("episode/return_mean" not in h for h in state.history if h["env_steps"] > 400)


def test_a_configuration_that_cannot_fit_fails_fast(local_ray):
    with pytest.raises(UserError, match="needs 5 CPU but the cluster has 2 CPU"):
        train_offpolicy(small_config(num_workers=4, worker_cpus=1.0), "Pendulum-v1", {})


def test_sigterm_ends_training_at_an_iteration_boundary_with_a_checkpoint(local_ray):
    """The driver leaves its loop, writes the final checkpoint and returns, as at ``max_seconds``."""
    import os
    import signal

    saved = []

    def term_once(state, workers):
        if state.iteration == 3:
            os.kill(os.getpid(), signal.SIGTERM)

    cfg = small_config(total_env_steps=50_000, warmup_env_steps=200, checkpoint_every_s=1e9)
    state, weights = train_offpolicy(
        cfg, "Pendulum-v1", {}, on_iteration=term_once, on_checkpoint=lambda steps, st: saved.append(steps)
    )
    assert state.iteration == 3 and state.env_steps == 3 * 2 * 4 * 25  # stopped after the third iteration
    assert saved == [state.env_steps] and weights
