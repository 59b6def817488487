"""Truncated Quantile Critics (Kuznetsov et al., 2020), the seed's configuration by default.

N critics each predict M return quantiles; the target pools all N·M atoms of the target critics,
drops the top d·N and regresses every critic onto the rest with the quantile Huber loss. The
entropy temperature is tuned automatically towards −dim(A).

Optionally (``bc_weight > 0`` and a teacher from :meth:`TQC.set_bc_teacher`) the actor is also pulled
towards a teacher's action on the states the teacher gates in, TD3+BC-style (Fujimoto & Gu, 2021): per
state, −Q(s, π(s)) + bc_weight · mean|Q| · g(s) · ‖tanh μ(s) − a_T(s)‖². The squared distance uses the
deterministic action (the one a PolicyBundle runs) and is scaled by the batch's mean |Q| so the weight is
independent of the reward's scale; it is exactly zero where the gate g is 0.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass, field

import numpy as np
import torch

from dexray.learners.networks import CriticEnsemble, TanhGaussianActor, polyak_update


@dataclass
class TQCConfig:
    """Defaults are the seed's Table 2 with the TQC reference code for what it leaves unsaid."""

    n_critics: int = 3
    n_quantiles: int = 25
    drop_per_net: int = 2
    actor_hidden: list[int] = field(default_factory=lambda: [400, 400])
    critic_hidden: list[int] = field(default_factory=lambda: [512, 512, 512])
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    batch_size: int = 300
    buffer_size: int = 1_000_000
    target_entropy: float | None = None  # None → −dim(A)
    init_alpha: float = 1.0
    bc_weight: float = 0.0  # teacher regulariser on the actor (see the module docstring); 0 = plain TQC


def quantile_huber_loss_pairwise(
    quantiles: torch.Tensor, target: torch.Tensor, kappa: float = 1.0
) -> torch.Tensor:
    """Reference form: the [B, N, M, K] pairwise quantile Huber loss, averaged as sb3-contrib does."""
    m = quantiles.shape[-1]
    taus = (torch.arange(m, dtype=quantiles.dtype) + 0.5) / m
    diff = target[:, None, None, :] - quantiles[..., None]
    abs_diff = diff.abs()
    huber = torch.where(abs_diff <= kappa, 0.5 * diff.pow(2), kappa * (abs_diff - 0.5 * kappa))
    weight = (taus[:, None] - (diff.detach() < 0).to(diff.dtype)).abs()
    return (weight * huber).mean()


class _SortedQuantileHuber(torch.autograd.Function):
    """The same loss in O((NM + K) log K) per sample instead of O(NM·K).

    With the K target atoms sorted, each quantile q splits them into four runs: t < q−κ (linear,
    weight 1−τ), q−κ ≤ t < q (quadratic, 1−τ), q ≤ t ≤ q+κ (quadratic, τ), t > q+κ (linear, τ).
    Prefix sums of t and t² give every run's loss and its gradient in closed form, so the pairwise
    tensor that dominates TQC's update on CPUs is never built. Sums run in float64: the quadratic
    runs are differences of large prefix sums.
    """

    @staticmethod
    def forward(ctx, quantiles, target_sorted, kappa):
        b, n, m = quantiles.shape
        k = target_sorted.shape[1]
        q = quantiles.detach().reshape(b, n * m).double()
        t = target_sorted.detach().double()
        zero = t.new_zeros(b, 1)
        s1 = torch.cat([zero, t.cumsum(1)], 1)
        s2 = torch.cat([zero, (t * t).cumsum(1)], 1)
        lo = torch.searchsorted(t, q - kappa)
        mid = torch.searchsorted(t, q)
        hi = torch.searchsorted(t, q + kappa, right=True)

        def run(a, z):  # count, Σt, Σt² over sorted positions [a, z)
            return (z - a).double(), s1.gather(1, z) - s1.gather(1, a), s2.gather(1, z) - s2.gather(1, a)

        n_a, sum_a, _ = run(torch.zeros_like(lo), lo)
        n_b, sum_b, sq_b = run(lo, mid)
        n_c, sum_c, sq_c = run(mid, hi)
        n_d, sum_d, _ = run(hi, torch.full_like(hi, k))
        below = kappa * (n_a * (q - 0.5 * kappa) - sum_a) + 0.5 * (sq_b - 2 * q * sum_b + n_b * q * q)
        above = 0.5 * (sq_c - 2 * q * sum_c + n_c * q * q) + kappa * (sum_d - n_d * (q + 0.5 * kappa))
        taus = ((torch.arange(m, dtype=torch.float64) + 0.5) / m).repeat(n)
        scale = 1.0 / (b * n * m * k)
        loss = ((1 - taus) * below + taus * above).sum() * scale
        grad = (1 - taus) * (kappa * n_a + n_b * q - sum_b) + taus * (n_c * q - sum_c - kappa * n_d)
        ctx.save_for_backward((grad * scale).reshape(b, n, m).to(quantiles.dtype))
        return loss.to(quantiles.dtype)

    @staticmethod
    def backward(ctx, grad_output):
        (grad,) = ctx.saved_tensors
        return grad_output * grad, None, None


def quantile_huber_loss(
    quantiles: torch.Tensor, target_sorted: torch.Tensor, kappa: float = 1.0
) -> torch.Tensor:
    """Quantile Huber loss of ``quantiles [B, N, M]`` against ascending ``target_sorted [B, K]`` atoms."""
    return _SortedQuantileHuber.apply(quantiles, target_sorted, kappa)


class TQC:
    """The learner: ``update(batch) -> metrics``; knows nothing about Ray or envs."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: TQCConfig | None = None, seed: int = 0):
        self.cfg = cfg = cfg or TQCConfig()
        torch.manual_seed(seed)
        self.actor = TanhGaussianActor(obs_dim, act_dim, cfg.actor_hidden)
        self.critic = CriticEnsemble(obs_dim, act_dim, cfg.critic_hidden, cfg.n_critics, cfg.n_quantiles)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = torch.tensor([np.log(cfg.init_alpha)], dtype=torch.float32, requires_grad=True)
        self.target_entropy = -float(act_dim) if cfg.target_entropy is None else cfg.target_entropy
        # fused Adam: one kernel per step instead of a dozen elementwise ops per tensor, about 9 % of an
        # update on one CPU thread, where the critic GEMMs take the rest (`dexray bench tqc`)
        adam = functools.partial(torch.optim.Adam, lr=cfg.lr, fused=True)
        self.actor_opt = adam(self.actor.parameters())
        self.critic_opt = adam(self.critic.parameters())
        self.alpha_opt = adam([self.log_alpha])
        self.n_kept = cfg.n_quantiles * cfg.n_critics - cfg.drop_per_net * cfg.n_critics
        self.updates = 0
        self.bc_teacher = None

    def set_bc_teacher(self, teacher) -> None:
        """``teacher(obs [B, obs_dim]) -> (action [B, act_dim] in [-1, 1], gate [B] in [0, 1])``, torch."""
        self.bc_teacher = teacher

    def bc_loss(self, obs: torch.Tensor) -> torch.Tensor:
        """Mean over the batch of g(s)·‖tanh μ(s) − a_T(s)‖²: zero on states outside the teacher's gate."""
        with torch.no_grad():
            target, gate = self.bc_teacher(obs)
        action, _ = self.actor(obs, deterministic=True)
        return (gate * (action - target).pow(2).sum(-1)).mean()

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        obs, actions, next_obs = batch["obs"], batch["actions"], batch["next_obs"]
        alpha = self.log_alpha.exp().detach()

        with torch.no_grad():
            next_actions, next_logp = self.actor(next_obs)
            atoms = self.critic_target(next_obs, next_actions).flatten(1)  # [B, N·M]
            atoms = atoms.sort(dim=1).values[:, : self.n_kept]
            not_done = 1.0 - batch["terminated"][:, None]
            target = batch["rewards"][:, None] + self.cfg.gamma * not_done * (
                atoms - alpha * next_logp[:, None]
            )
        critic_loss = quantile_huber_loss(self.critic(obs, actions), target)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        new_actions, logp = self.actor(obs)
        self.critic.requires_grad_(False)  # the actor step needs no critic gradients
        q = self.critic(obs, new_actions).mean(dim=(1, 2))
        self.critic.requires_grad_(True)
        actor_loss = (alpha * logp - q).mean()
        bc = None
        if self.cfg.bc_weight > 0:
            if self.bc_teacher is None:
                raise RuntimeError("bc_weight > 0 needs a teacher: call set_bc_teacher first")
            bc = self.bc_loss(obs)
            actor_loss = actor_loss + self.cfg.bc_weight * q.detach().abs().mean() * bc
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()

        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()

        polyak_update(self.critic_target, self.critic, self.cfg.tau)
        self.updates += 1
        metrics = {
            "critic_loss": critic_loss.item(),
            "actor_loss": actor_loss.item(),
            "alpha": alpha.item(),
            "entropy": -logp.mean().item(),
        }
        if bc is not None:
            metrics["bc_loss"] = bc.item()
        return metrics

    def get_weights(self) -> dict[str, np.ndarray]:
        """The actor's weights as numpy arrays: what rollout workers and PolicyBundles need."""
        return {k: v.detach().numpy().copy() for k, v in self.actor.state_dict().items()}

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
        self.updates = int(state["updates"])
