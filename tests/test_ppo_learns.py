"""PPO learns gymnasium's Pendulum swing-up through rollout workers on a local Ray cluster (slow)."""

import numpy as np
import pytest
import ray

from dexray.cluster.onpolicy import OnPolicyConfig, train_onpolicy
from dexray.learners.ppo import PPOConfig


@pytest.mark.slow
def test_ppo_learns_pendulum():
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        cfg = OnPolicyConfig(
            num_workers=2,
            envs_per_worker=16,
            steps_per_iteration=100,
            iterations=120,
            ppo=PPOConfig(hidden=[64, 64], lr=1e-3, entropy_coef=0.0, gamma=0.95, epochs=10, mini_batches=8),
        )
        _, history = train_onpolicy(cfg, "Pendulum-v1", {})
    finally:
        ray.shutdown()
    returns = [h["episode/return_mean"] for h in history if "episode/return_mean" in h]
    # random actions score about −1200; PPO should reach better than −500 within 384k steps
    assert np.mean(returns[:3]) < -900
    assert max(returns[-5:]) > -500
