"""Learner building blocks checked against reference computations."""

import numpy as np
import pytest
import torch

from dexray.learners.networks import CriticEnsemble, TanhGaussianActor
from dexray.learners.ppo import gae
from dexray.learners.replay import ReplayBuffer
from dexray.learners.td3 import TD3, TD3Config
from dexray.learners.tqc import TQC, TQCConfig, quantile_huber_loss, quantile_huber_loss_pairwise


@pytest.mark.parametrize("scale", [0.3, 3.0, 80.0])
def test_sorted_quantile_loss_equals_pairwise(scale):
    gen = torch.Generator().manual_seed(0)
    q = (torch.randn(64, 3, 25, generator=gen, dtype=torch.float64) * scale).requires_grad_(True)
    target = (torch.randn(64, 69, generator=gen, dtype=torch.float64) * scale).sort(dim=1).values
    target[:, 10] = target[:, 9]  # ties
    ref = quantile_huber_loss_pairwise(q, target)
    (g_ref,) = torch.autograd.grad(ref, q)
    fast = quantile_huber_loss(q, target)
    (g_fast,) = torch.autograd.grad(fast, q)
    assert fast.item() == pytest.approx(ref.item(), rel=1e-9)
    assert torch.allclose(g_fast, g_ref, rtol=1e-7, atol=1e-12)


def test_critic_ensemble_members_are_independent_linear_stacks():
    ens = CriticEnsemble(5, 2, [16, 16], n=3, out=4)
    obs, act = torch.randn(7, 5), torch.randn(7, 2)
    out = ens(obs, act)
    assert out.shape == (7, 3, 4)
    x = torch.cat([obs, act], -1)
    for i in range(3):
        h = x
        for j, layer in enumerate(ens.layers):
            h = h @ layer.weight[i] + layer.bias[i]
            h = torch.relu(h) if j < len(ens.layers) - 1 else h
        assert torch.allclose(out[:, i], h, atol=1e-6)


def test_tanh_gaussian_log_prob_matches_torch_distributions():
    torch.manual_seed(0)
    actor = TanhGaussianActor(4, 2, [32])
    obs = torch.randn(1000, 4)
    torch.manual_seed(1)
    action, logp = actor(obs)
    mean, log_std = actor.head(actor.trunk(obs)).chunk(2, -1)
    base = torch.distributions.Normal(mean, log_std.clamp(-20, 2).exp())
    dist = torch.distributions.TransformedDistribution(
        base, [torch.distributions.TanhTransform(cache_size=1)]
    )
    clipped = action.clamp(-1 + 1e-6, 1 - 1e-6)
    ref = dist.log_prob(clipped).sum(-1)
    ok = action.abs().max(-1).values < 0.999  # atanh is ill-conditioned at the bounds
    assert torch.allclose(logp[ok], ref[ok], atol=1e-3)


def test_gae_matches_hand_computation():
    r = np.array([[1.0], [1.0], [1.0]], np.float32)
    v = np.array([[0.5], [0.5], [0.5]], np.float32)
    nv = np.array([[0.5], [0.5], [2.0]], np.float32)
    term = np.array([[0], [1], [0]], np.float32)  # step 1 ends in a terminal state
    done = np.array([[0], [1], [1]], np.float32)  # step 2 is a truncation: bootstrap from nv
    adv, ret = gae(r, v, nv, term, done, gamma=0.9, lam=0.5)
    d2 = 1 + 0.9 * 2.0 - 0.5
    d1 = 1 + 0.0 - 0.5
    d0 = 1 + 0.9 * 0.5 - 0.5
    assert adv[:, 0] == pytest.approx([d0 + 0.45 * d1, d1, d2])
    assert ret[:, 0] == pytest.approx(adv[:, 0] + 0.5)


def test_replay_wraps_and_restores():
    rb = ReplayBuffer(2, 1, capacity=5, seed=0)
    for i in range(3):
        rb.add(np.full((3, 2), i), np.zeros((3, 1)), np.full(3, i), np.zeros((3, 2)), np.zeros(3))
    assert rb.size == 5 and rb.pos == 4
    assert sorted(rb.rewards.tolist()) == [1, 1, 2, 2, 2]
    clone = ReplayBuffer(2, 1, capacity=5)
    clone.load_state_dict(rb.state_dict())
    assert torch.equal(clone.sample(8)["rewards"], rb.sample(8)["rewards"])


def _fit_bandit(algo, steps=300):
    """A one-step task (terminal after one action) with reward −(a − 0.5)²: the policy must find a≈0.5."""
    rb = ReplayBuffer(1, 1, 10_000, seed=0)
    a = np.random.default_rng(0).uniform(-1, 1, (4000, 1)).astype(np.float32)
    obs = np.ones((4000, 1), np.float32)
    rb.add(obs, a, -((a[:, 0] - 0.5) ** 2), obs, np.ones(4000))
    for _ in range(steps):
        algo.update(rb.sample(128))
    with torch.no_grad():
        return algo.actor(torch.ones(1, 1), deterministic=True)[0].item()


def test_tqc_and_td3_find_the_best_action_of_a_bandit():
    tqc = TQC(1, 1, TQCConfig(actor_hidden=[32, 32], critic_hidden=[64, 64], batch_size=128, lr=3e-3), seed=0)
    td3 = TD3(1, 1, TD3Config(actor_hidden=[32, 32], critic_hidden=[64, 64], batch_size=128, lr=3e-3), seed=0)
    assert _fit_bandit(tqc, 400) == pytest.approx(0.5, abs=0.15)
    assert _fit_bandit(td3, 400) == pytest.approx(0.5, abs=0.15)


def test_learner_state_roundtrip_continues_identically():
    cfg = TQCConfig(actor_hidden=[16], critic_hidden=[16], batch_size=8, buffer_size=100)
    a, b = TQC(3, 1, cfg, seed=0), TQC(3, 1, cfg, seed=5)
    b.load_state_dict(a.state_dict())
    batch = {
        "obs": torch.randn(8, 3),
        "actions": torch.rand(8, 1) * 2 - 1,
        "rewards": torch.randn(8),
        "next_obs": torch.randn(8, 3),
        "terminated": torch.zeros(8),
    }
    torch.manual_seed(3)
    ma = a.update(batch)
    torch.manual_seed(3)
    mb = b.update(batch)
    assert ma == mb


class _HalfPlaneTeacher:
    """Teaches a = 0.5 on obs[0] > 0 (gate 1) and gates everything else out (it would teach −0.9 there)."""

    def __call__(self, obs):
        gate = (obs[:, 0] > 0).float()
        return torch.where(gate[:, None] > 0, 0.5, -0.9).expand(-1, 1), gate


def test_bc_regulariser_pulls_the_actor_to_the_teacher_only_inside_its_gate():
    cfg = TQCConfig(actor_hidden=[32, 32], critic_hidden=[32, 32], batch_size=64, lr=3e-3, bc_weight=5.0)
    tqc = TQC(2, 1, cfg, seed=0)
    tqc.set_bc_teacher(_HalfPlaneTeacher())
    outside = torch.tensor([[-1.0, 0.3], [-0.2, -0.7]])
    assert tqc.bc_loss(outside).item() == 0.0  # exactly zero, and so no gradient, outside the gate
    tqc.bc_loss(outside).backward()
    assert all(p.grad is None or not p.grad.any() for p in tqc.actor.parameters())

    gen = torch.Generator().manual_seed(0)
    inside = torch.tensor([[0.8, 0.0], [0.3, -0.5]])
    before = tqc.actor(inside, deterministic=True)[0]
    for _ in range(300):  # a flat reward: the critic prefers no action, so the pull is the teacher's alone
        obs = torch.rand(64, 2, generator=gen) * 2 - 1
        batch = {"obs": obs, "actions": torch.rand(64, 1, generator=gen) * 2 - 1, "rewards": torch.ones(64)}
        metrics = tqc.update(batch | {"next_obs": obs, "terminated": torch.zeros(64)})
    after = tqc.actor(inside, deterministic=True)[0]
    assert "bc_loss" in metrics
    assert (after - 0.5).abs().max() < 0.1 < (before - 0.5).abs().max(), (before, after)
    # nothing pulled the ungated half-plane to the teacher's −0.9 there
    assert (tqc.actor(outside, deterministic=True)[0] + 0.9).abs().min() > 0.3


def test_bc_weight_without_a_teacher_fails_loudly():
    tqc = TQC(2, 1, TQCConfig(actor_hidden=[8], critic_hidden=[8], batch_size=4, bc_weight=1.0), seed=0)
    obs = torch.zeros(4, 2)
    batch = {"obs": obs, "actions": torch.zeros(4, 1), "rewards": torch.zeros(4), "next_obs": obs}
    with pytest.raises(RuntimeError, match="set_bc_teacher"):
        tqc.update(batch | {"terminated": torch.zeros(4)})


def test_ppo_critic_warmup_fits_the_value_and_leaves_the_actor_alone():
    """``critic_warmup_updates``: those first updates change only the critic; later ones the actor too."""
    from types import SimpleNamespace

    from dexray.learners.ppo import PPO, PPOConfig

    rng = np.random.default_rng(0)
    T, N, d = 32, 8, 3
    obs = rng.normal(size=(T, N, d)).astype(np.float32)
    ppo = PPO(d, 1, PPOConfig(hidden=[32], critic_warmup_updates=2, epochs=4), seed=0)
    with torch.no_grad():
        flat = torch.as_tensor(obs.reshape(-1, d))
        dist = ppo.policy.distribution(flat)
        actions = dist.sample()
        extras = {
            "log_prob": dist.log_prob(actions).sum(-1).numpy().reshape(T, N),
            "value": ppo.policy.value(flat).numpy().reshape(T, N),
        }
    extras["next_value"] = extras["value"]
    batch = SimpleNamespace(
        obs=obs,
        actions=actions.numpy().reshape(T, N, 1),
        rewards=obs[..., 0] + 1.0,  # a learnable value target
        terminated=np.zeros((T, N), bool),
        truncated=np.zeros((T, N), bool),
        extras=extras,
    )
    actor = [p.detach().clone() for p in [*ppo.policy.actor.parameters(), ppo.policy.log_std]]
    critic = [p.detach().clone() for p in ppo.policy.critic.parameters()]
    losses = [ppo.update(batch)["value_loss"] for _ in range(2)]
    assert all(torch.equal(a, b) for a, b in zip(actor, [*ppo.policy.actor.parameters(), ppo.policy.log_std]))
    assert not all(torch.equal(a, b) for a, b in zip(critic, ppo.policy.critic.parameters()))
    assert losses[1] < losses[0]
    ppo.update(batch)  # warm-up over: the actor learns as well
    assert not all(torch.equal(a, b) for a, b in zip(actor, ppo.policy.actor.parameters()))


def test_td3_critic_warmup_fits_the_critics_and_leaves_the_actor_alone():
    """``critic_warmup_updates``: the first updates move only the critics; after them the actor learns."""
    td3 = TD3(3, 2, TD3Config(actor_hidden=[16], critic_hidden=[16], critic_warmup_updates=4), seed=0)
    rng = np.random.default_rng(0)
    obs = torch.as_tensor(rng.normal(size=(64, 3)), dtype=torch.float32)
    batch = {
        "obs": obs,
        "actions": torch.as_tensor(rng.uniform(-1, 1, size=(64, 2)), dtype=torch.float32),
        "rewards": obs[:, 0],
        "next_obs": obs,
        "terminated": torch.zeros(64),
    }
    actor = [p.detach().clone() for p in td3.actor.parameters()]
    critic = [p.detach().clone() for p in td3.critic.parameters()]
    target = [p.detach().clone() for p in td3.critic_target.parameters()]
    for _ in range(4):
        td3.update(batch)
    assert all(torch.equal(a, b) for a, b in zip(actor, td3.actor.parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(critic, td3.critic.parameters()))
    assert not all(torch.equal(a, b) for a, b in zip(target, td3.critic_target.parameters()))
    td3.update(batch)
    td3.update(batch)  # the next delayed update is past the warm-up: the actor moves
    assert not all(torch.equal(a, b) for a, b in zip(actor, td3.actor.parameters()))
