"""Rollout workers' batches and PolicyBundle export, on gymnasium's Pendulum (no Ray needed)."""

import numpy as np
import pytest
import torch

from dexray.actors.rollout import PolicySpec, RolloutWorker
from dexray.cluster.errors import UserError
from dexray.learners.bundle import PolicyBundle
from dexray.learners.networks import TanhGaussianActor


def test_worker_batches_have_fixed_shapes_and_true_successors():
    worker = RolloutWorker("Pendulum-v1", 3, PolicySpec("tanh_gaussian", [16]), seed=0)
    batch = worker.sample(250, random_actions=True)  # Pendulum truncates at 200 steps
    assert batch.obs.shape == (250, 3, 3) and batch.actions.shape == (250, 3, 1)
    assert batch.rewards.shape == batch.truncated.shape == (250, 3)
    assert batch.truncated[199].all() and batch.truncated.sum() == 3
    # within an episode the successor is the next observation; at the end it is the final one
    assert np.allclose(batch.next_obs[:199], batch.obs[1:200])
    assert not np.allclose(batch.next_obs[199], batch.obs[200])
    assert len(batch.episodes["return"]) == 3 and np.all(batch.episodes["length"] == 200)
    assert np.all(np.abs(batch.actions) <= 1.0)


def test_worker_follows_the_weights_it_is_sent():
    actor = TanhGaussianActor(3, 1, [16])
    with torch.no_grad():
        actor.head.bias[0] = 50.0  # mean far positive: tanh saturates at +1
        actor.head.bias[1] = -20.0  # tiny std
    worker = RolloutWorker("Pendulum-v1", 2, PolicySpec("tanh_gaussian", [16]), seed=0)
    assert worker.set_weights({k: v.numpy() for k, v in actor.state_dict().items()}, version=7) == 7
    batch = worker.sample(5)
    assert batch.policy_version == 7 and np.allclose(batch.actions, 1.0, atol=1e-4)


def test_bundle_reproduces_the_torch_actor_and_rejects_bad_files(tmp_path):
    actor = TanhGaussianActor(7, 1, [32, 32])
    bundle = PolicyBundle.from_torch_actor(
        {k: v.numpy() for k, v in actor.state_dict().items()},
        "tanh_gaussian",
        obs_names=["sin_th1", "cos_th1", "sin_th2", "cos_th2", "dth1", "dth2", "target"],
        action_names=["ddth1"],
        action_low=np.array([-100.0]),
        action_high=np.array([100.0]),
        meta={"command": "test"},
    )
    path = bundle.save(tmp_path / "p.npz")
    loaded = PolicyBundle.load(path)
    obs = np.random.default_rng(0).standard_normal((20, 7)).astype(np.float32)
    with torch.no_grad():
        ref = actor(torch.from_numpy(obs), deterministic=True)[0].numpy() * 100.0
    assert np.allclose(loaded.act(obs), ref, atol=1e-4)
    u = loaded.controller()(np.zeros((4, 4)), np.zeros(4))
    assert u.shape == (4,)

    (tmp_path / "junk.npz").write_bytes(b"not a bundle")
    with pytest.raises(UserError, match="not a dexray policy bundle"):
        PolicyBundle.load(tmp_path / "junk.npz")
    with pytest.raises(UserError, match="not found"):
        PolicyBundle.load(tmp_path / "missing.npz")
    wrong = PolicyBundle.from_torch_actor(
        {k: v.numpy() for k, v in TanhGaussianActor(5, 1, [8]).state_dict().items()},
        "tanh_gaussian",
        obs_names=["a", "b", "c", "d", "e"],
        action_names=["u"],
        action_low=np.array([-1.0]),
        action_high=np.array([1.0]),
    )
    with pytest.raises(UserError, match="policy expects observation"):
        wrong.controller()


def test_teacher_actions_are_recorded_in_normalised_units():
    class Constant:
        def __call__(self, obs):
            return np.full((len(obs), 1), 1.0)  # Pendulum's torque range is [-2, 2]

    worker = RolloutWorker("Pendulum-v1", 2, PolicySpec("tanh_gaussian", [16]), seed=0)
    with pytest.raises(ValueError, match="set_teacher"):
        worker.sample(3, use_teacher=True)
    worker.set_teacher(Constant())
    batch = worker.sample(5, use_teacher=True, teacher_noise=0.0)
    assert np.allclose(batch.actions, 0.5)


def test_velocity_filter_low_passes_the_rates_the_policy_sees():
    """meta velocity_filter_alpha: v̂ ← αv + (1 − α)v̂ per call, from the first measurement; reset forgets."""
    from dexray.actors.envs.pendubot_dynamics import OBS_NAMES, observation

    actor = TanhGaussianActor(7, 1, [16])
    weights = {k: v.numpy() for k, v in actor.state_dict().items()}
    kwargs = dict(
        obs_names=list(OBS_NAMES),
        action_names=["u"],
        action_low=np.array([-6.0]),
        action_high=np.array([6.0]),
    )
    bundle = PolicyBundle.from_torch_actor(
        weights, "tanh_gaussian", meta={"velocity_filter_alpha": 0.25}, **kwargs
    )
    ctrl = bundle.controller()
    x0 = np.array([[0.1, -0.2, 1.0, -2.0]])
    x1 = np.array([[0.1, -0.2, 5.0, 2.0]])
    target = np.zeros(1)
    assert np.allclose(ctrl(x0, target), bundle.act(observation(x0, target))[..., 0])
    seen = np.array([[0.1, -0.2, 0.25 * 5.0 + 0.75 * 1.0, 0.25 * 2.0 - 0.75 * 2.0]])
    assert np.allclose(ctrl(x1, target), bundle.act(observation(seen, target))[..., 0])
    ctrl.reset(1)
    assert np.allclose(ctrl(x1, target), bundle.act(observation(x1, target))[..., 0])
    bad = PolicyBundle.from_torch_actor(
        weights, "tanh_gaussian", meta={"velocity_filter_alpha": 1.5}, **kwargs
    )
    with pytest.raises(UserError, match="velocity_filter_alpha"):
        bad.controller()
