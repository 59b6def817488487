"""PPO with GAE, a clipped value loss and an optional adaptive-KL learning rate (rsl_rl's rule).

The piano and G1 teachers use it; rollout workers supply ``[T, N]`` batches with log-probs and
values, and the learner bootstraps truncated episodes from the value of their final observation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from dexray.learners.networks import GaussianActorCritic


@dataclass
class PPOConfig:
    hidden: list[int] = field(default_factory=lambda: [256, 256, 256])
    lr: float = 1e-3
    schedule: str = "adaptive"  # "adaptive" (KL-driven learning rate) or "fixed"
    desired_kl: float = 0.01
    lr_bounds: tuple[float, float] = (1e-5, 1e-2)  # the adaptive rate stays inside these
    clip_param: float = 0.2
    clip_value_loss: bool = True
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.01
    gamma: float = 0.99
    lam: float = 0.95
    epochs: int = 5
    mini_batches: int = 4
    max_grad_norm: float = 1.0
    init_std: float = 1.0
    # the first updates fit only the value function, the actor frozen: a policy initialised from
    # demonstrations is otherwise pushed around by the advantages of an untrained critic
    critic_warmup_updates: int = 0


def gae(rewards, values, next_values, terminated, done, gamma: float, lam: float):
    """Advantages and returns over ``[T, N]``: ``done`` cuts the recursion, ``terminated`` the bootstrap."""
    advantages = np.zeros_like(rewards)
    last = np.zeros(rewards.shape[1], dtype=rewards.dtype)
    for t in reversed(range(len(rewards))):
        delta = rewards[t] + gamma * next_values[t] * (1.0 - terminated[t]) - values[t]
        last = delta + gamma * lam * (1.0 - done[t]) * last
        advantages[t] = last
    return advantages, advantages + values


class PPO:
    def __init__(self, obs_dim: int, act_dim: int, cfg: PPOConfig | None = None, seed: int = 0):
        self.cfg = cfg = cfg or PPOConfig()
        torch.manual_seed(seed)
        self.policy = GaussianActorCritic(obs_dim, act_dim, cfg.hidden, cfg.init_std)
        self.lr = cfg.lr
        self.opt = torch.optim.Adam(self.policy.parameters(), lr=self.lr)
        self.rng = np.random.default_rng(seed)
        self.updates = 0

    def update(self, batch, aux_loss=None) -> dict[str, float]:
        """One PPO iteration on a TrajectoryBatch with ``log_prob``, ``value`` and ``next_value`` extras.

        ``aux_loss(policy) -> scalar tensor``, when given, is added to every minibatch's loss (e.g. a
        behaviour-cloning term that keeps a demonstration-initialised actor from forgetting early).
        """
        cfg = self.cfg
        done = np.logical_or(batch.terminated, batch.truncated).astype(np.float32)
        adv, ret = gae(
            batch.rewards,
            batch.extras["value"],
            batch.extras["next_value"],
            batch.terminated.astype(np.float32),
            done,
            cfg.gamma,
            cfg.lam,
        )
        flat = lambda a: torch.as_tensor(a.reshape(-1, *a.shape[2:]), dtype=torch.float32)  # noqa: E731
        obs, actions = flat(batch.obs), flat(batch.actions)
        old_logp, old_values = flat(batch.extras["log_prob"]), flat(batch.extras["value"])
        adv, ret = flat(adv), flat(ret)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        with torch.no_grad():
            old_dist = self.policy.distribution(obs)
            old_mu, old_sigma = old_dist.mean, old_dist.stddev

        n = len(obs)
        mb = n // cfg.mini_batches
        stats = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "kl": 0.0}
        steps = 0
        for _ in range(cfg.epochs):
            perm = torch.from_numpy(self.rng.permutation(n))
            for start in range(0, mb * cfg.mini_batches, mb):
                idx = perm[start : start + mb]
                dist = self.policy.distribution(obs[idx])
                logp = dist.log_prob(actions[idx]).sum(-1)
                entropy = dist.entropy().sum(-1).mean()
                with torch.no_grad():  # KL(old ‖ new) of diagonal Gaussians, for the adaptive rate
                    mu, sigma = dist.mean, dist.stddev
                    kl = (
                        (
                            torch.log(sigma / old_sigma[idx])
                            + (old_sigma[idx] ** 2 + (old_mu[idx] - mu) ** 2) / (2 * sigma**2)
                            - 0.5
                        )
                        .sum(-1)
                        .mean()
                    )
                warming = self.updates < cfg.critic_warmup_updates
                if cfg.schedule == "adaptive" and not warming:
                    if kl > 2 * cfg.desired_kl:
                        self.lr = max(cfg.lr_bounds[0], self.lr / 1.5)
                    elif 0 < kl < cfg.desired_kl / 2:
                        self.lr = min(cfg.lr_bounds[1], self.lr * 1.5)
                    for group in self.opt.param_groups:
                        group["lr"] = self.lr
                ratio = torch.exp(logp - old_logp[idx])
                surrogate = torch.max(
                    -adv[idx] * ratio, -adv[idx] * ratio.clamp(1 - cfg.clip_param, 1 + cfg.clip_param)
                ).mean()
                value = self.policy.value(obs[idx])
                if cfg.clip_value_loss:
                    clipped = old_values[idx] + (value - old_values[idx]).clamp(
                        -cfg.clip_param, cfg.clip_param
                    )
                    value_loss = torch.max((value - ret[idx]).pow(2), (clipped - ret[idx]).pow(2)).mean()
                else:
                    value_loss = (value - ret[idx]).pow(2).mean()
                loss = surrogate + cfg.value_loss_coef * value_loss - cfg.entropy_coef * entropy
                if warming:  # the critic alone (a separate network: no gradient reaches the actor)
                    loss = cfg.value_loss_coef * value_loss
                elif aux_loss is not None:
                    aux = aux_loss(self.policy)
                    loss = loss + aux
                    stats["aux_loss"] = stats.get("aux_loss", 0.0) + float(aux.detach())
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.policy.parameters(), cfg.max_grad_norm)
                self.opt.step()
                for key, val in zip(
                    ("policy_loss", "value_loss", "entropy", "kl"), (surrogate, value_loss, entropy, kl)
                ):
                    stats[key] += float(val.detach())
                steps += 1
        self.updates += 1
        return {**{k: v / steps for k, v in stats.items()}, "lr": self.lr}

    def get_weights(self) -> dict[str, np.ndarray]:
        return {k: v.detach().numpy().copy() for k, v in self.policy.state_dict().items()}

    def state_dict(self) -> dict:
        return {
            "policy": self.policy.state_dict(),
            "opt": self.opt.state_dict(),
            "lr": self.lr,
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        self.policy.load_state_dict(state["policy"])
        self.opt.load_state_dict(state["opt"])
        self.lr, self.updates = float(state["lr"]), int(state["updates"])
