"""Policy and critic networks shared by the learners.

Critic ensembles are one module whose weights are stacked ``[n, in, out]``: a forward pass over
all critics is a single batched matrix multiply per layer instead of ``n`` small ones.
"""

from __future__ import annotations

import math

import torch
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def mlp(sizes: list[int], activation: type[nn.Module] = nn.ReLU) -> nn.Sequential:
    """Linear layers of the given sizes with ``activation`` between them (none after the last)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(activation())
    return nn.Sequential(*layers)


class EnsembleLinear(nn.Module):
    """``n`` independent linear layers applied in one ``baddbmm``: input ``[n, B, in]`` → ``[n, B, out]``."""

    def __init__(self, n: int, in_features: int, out_features: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(n, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(n, 1, out_features))
        bound = 1.0 / math.sqrt(in_features)  # nn.Linear's default initialisation, per member
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleLayerNorm(nn.Module):
    """Layer normalisation of ``[n, B, d]`` over ``d`` with each member's own gain and bias."""

    def __init__(self, n: int, d: int):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(n, 1, d))
        self.bias = nn.Parameter(torch.zeros(n, 1, d))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.layer_norm(x, x.shape[-1:]) * self.weight + self.bias


class CriticEnsemble(nn.Module):
    """``n`` critics Q(s, a) → ``[B, n, out]``; ``out`` = quantiles for TQC, 1 for TD3.

    ``layer_norm``: normalise every hidden layer before its ReLU (the HandelBot code's residual critics),
    which keeps Q from extrapolating wildly when a small replay covers few actions.
    """

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: list[int], n: int, out: int = 1, layer_norm: bool = False
    ):
        super().__init__()
        sizes = [obs_dim + act_dim, *hidden, out]
        self.n = n
        self.layers = nn.ModuleList(EnsembleLinear(n, a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.norms = nn.ModuleList(EnsembleLayerNorm(n, b) for b in hidden) if layer_norm else None

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, act], dim=-1).unsqueeze(0).expand(self.n, -1, -1)
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                if self.norms is not None:
                    x = self.norms[i](x)
                x = torch.relu(x)
        return x.transpose(0, 1)  # [B, n, out]


class TanhGaussianActor(nn.Module):
    """SAC/TQC actor: a Gaussian squashed by tanh into [-1, 1], with the log-prob correction."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: list[int]):
        super().__init__()
        self.trunk = mlp([obs_dim, *hidden])
        self.trunk.append(nn.ReLU())
        self.head = nn.Linear(hidden[-1], 2 * act_dim)

    def forward(self, obs: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.head(self.trunk(obs)).chunk(2, dim=-1)
        if deterministic:
            return torch.tanh(mean), torch.zeros(obs.shape[0], device=obs.device)
        std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp()
        pre = mean + std * torch.randn_like(mean)
        action = torch.tanh(pre)
        log_prob = (-0.5 * ((pre - mean) / std) ** 2 - std.log() - 0.5 * math.log(2 * math.pi)).sum(-1)
        # log|d tanh/dx| = 2 (log 2 − x − softplus(−2x)), numerically stable
        log_prob = log_prob - (2 * (math.log(2) - pre - nn.functional.softplus(-2 * pre))).sum(-1)
        return action, log_prob


class DeterministicActor(nn.Module):
    """TD3 actor: tanh of an MLP, in [-1, 1]."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: list[int]):
        super().__init__()
        self.net = mlp([obs_dim, *hidden, act_dim])

    def forward(self, obs: torch.Tensor, deterministic: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.tanh(self.net(obs)), torch.zeros(obs.shape[0], device=obs.device)


class GaussianActorCritic(nn.Module):
    """PPO policy: state-independent log-std Gaussian actor and a separate value MLP."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: list[int], init_std: float = 1.0):
        super().__init__()
        self.actor = mlp([obs_dim, *hidden, act_dim], nn.ELU)
        self.critic = mlp([obs_dim, *hidden, 1], nn.ELU)
        self.log_std = nn.Parameter(torch.full((act_dim,), math.log(init_std)))

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(self.actor(obs), self.log_std.exp().expand(obs.shape[0], -1))

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(obs).squeeze(-1)

    def forward(self, obs: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        dist = self.distribution(obs)
        action = dist.mean if deterministic else dist.sample()
        return action, dist.log_prob(action).sum(-1)


def polyak_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target ← (1 − τ) target + τ source, in place, in one fused call per parameter list."""
    with torch.no_grad():
        t_params, s_params = list(target.parameters()), list(source.parameters())
        torch._foreach_lerp_(t_params, s_params, tau)


def build_policy(kind: str, obs_dim: int, act_dim: int, hidden: list[int]) -> nn.Module:
    """The acting network of each learner, so rollout workers and bundles can rebuild it from weights."""
    if kind == "tanh_gaussian":
        return TanhGaussianActor(obs_dim, act_dim, hidden)
    if kind == "deterministic":
        return DeterministicActor(obs_dim, act_dim, hidden)
    if kind == "gaussian_ac":
        return GaussianActorCritic(obs_dim, act_dim, hidden)
    raise ValueError(f"unknown policy kind {kind!r}")
