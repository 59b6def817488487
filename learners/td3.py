"""TD3 (Fujimoto et al., 2018) on the same pieces as TQC; the piano pipeline uses it for residual RL.

Twin critics as one ensemble, target policy smoothing, delayed actor and target updates.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch

from dexray.learners.networks import CriticEnsemble, DeterministicActor, polyak_update


@dataclass
class TD3Config:
    actor_hidden: list[int] = field(default_factory=lambda: [256, 256])
    critic_hidden: list[int] = field(default_factory=lambda: [256, 256])
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    batch_size: int = 256
    buffer_size: int = 1_000_000
    policy_noise: float = 0.2  # target smoothing noise, in normalised action units
    noise_clip: float = 0.5
    policy_delay: int = 2
    exploration_noise: float = 0.1  # used by rollout workers (Gaussian on the tanh output)
    layer_norm: bool = False  # layer-normalised critics (HandelBot's residual TD3)
    critic_warmup_updates: int = 0  # first updates fit only the critics, so a good initial actor keeps
    # its behaviour until they rank actions (on HandelBot's Für Elise it removed the early dip, not the
    # final gap: README, piano)


class TD3:
    def __init__(self, obs_dim: int, act_dim: int, cfg: TD3Config | None = None, seed: int = 0):
        self.cfg = cfg = cfg or TD3Config()
        torch.manual_seed(seed)
        self.actor = DeterministicActor(obs_dim, act_dim, cfg.actor_hidden)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic = CriticEnsemble(obs_dim, act_dim, cfg.critic_hidden, n=2, layer_norm=cfg.layer_norm)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr)
        self.updates = 0
        self._last_actor_loss = float("nan")

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        obs, actions, next_obs = batch["obs"], batch["actions"], batch["next_obs"]
        with torch.no_grad():
            noise = (torch.randn_like(actions) * self.cfg.policy_noise).clamp(
                -self.cfg.noise_clip, self.cfg.noise_clip
            )
            next_actions = (self.actor_target(next_obs)[0] + noise).clamp(-1.0, 1.0)
            next_q = self.critic_target(next_obs, next_actions).min(dim=1).values.squeeze(-1)
            target = batch["rewards"] + self.cfg.gamma * (1.0 - batch["terminated"]) * next_q
        q = self.critic(obs, actions).squeeze(-1)  # [B, 2]
        critic_loss = (q - target[:, None]).pow(2).mean()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        self.updates += 1
        if self.updates % self.cfg.policy_delay == 0:
            if self.updates > self.cfg.critic_warmup_updates:
                self._update_actor(obs)
            polyak_update(self.critic_target, self.critic, self.cfg.tau)
            polyak_update(self.actor_target, self.actor, self.cfg.tau)
        return {"critic_loss": critic_loss.item(), "actor_loss": self._last_actor_loss}

    def _update_actor(self, obs: torch.Tensor) -> None:
        self.critic.requires_grad_(False)
        actor_loss = -self.critic(obs, self.actor(obs)[0])[:, 0].mean()
        self.critic.requires_grad_(True)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        self._last_actor_loss = actor_loss.item()

    def get_weights(self) -> dict[str, np.ndarray]:
        return {k: v.detach().numpy().copy() for k, v in self.actor.state_dict().items()}

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        for name in ("actor", "actor_target", "critic", "critic_target", "actor_opt", "critic_opt"):
            getattr(self, name).load_state_dict(state[name])
        self.updates = int(state["updates"])
