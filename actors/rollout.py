"""Rollout workers: N envs stepped in one process with batched policy inference.

A worker returns fixed-shape ``[T, N, ...]`` numpy batches and receives weights, tagged with a
version, through the object store. One Ray call samples T steps of all N envs: never a Ray call
per env step. The class itself knows nothing about Ray; `remote_rollout_worker` wraps it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch

from dexray.cluster.errors import UserError
from dexray.learners.networks import build_policy


@dataclass
class PolicySpec:
    """How a worker rebuilds the learner's acting network and maps its output to env actions.

    ``kind`` is a `build_policy` kind. Network actions live in [-1, 1] and are scaled to the env's
    action bounds; ``exploration_noise`` adds Gaussian noise there (TD3).
    """

    kind: str
    hidden: list[int]
    exploration_noise: float = 0.0


@dataclass
class TrajectoryBatch:
    """``T`` steps of ``N`` envs. ``actions`` are the network's [-1, 1] actions; ``next_obs`` is the
    true successor (the final observation where an episode ended), so off-policy learners bootstrap."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    episodes: dict[str, np.ndarray] = field(default_factory=dict)
    policy_version: int = -1
    worker_index: int = 0

    @property
    def env_steps(self) -> int:
        return int(self.rewards.size)

    def flat_transitions(self) -> tuple[np.ndarray, ...]:
        """(obs, actions, rewards, next_obs, terminated) flattened over T·N, for a replay buffer."""

        def flat(a):
            return a.reshape(-1, *a.shape[2:])

        return (
            flat(self.obs),
            flat(self.actions),
            flat(self.rewards),
            flat(self.next_obs),
            flat(self.terminated),
        )


def make_vector_env(
    env_id: str, num_envs: int, seed: int, env_kwargs: dict | None = None
) -> gym.vector.VectorEnv:
    """The env's own batched implementation if it registers one, else a SyncVectorEnv; same-step autoreset."""
    import importlib

    import dexray.actors.envs  # noqa: F401  (registers dexray/* envs)

    if ":" in env_id:  # "package.module:Env-v0": import the module that registers a user's env
        module, env_id = env_id.split(":", 1)
        importlib.import_module(module)
    env_kwargs = dict(env_kwargs or {})
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as exc:
        raise UserError(f"unknown env id {env_id!r}: {exc}") from None
    if spec.vector_entry_point is not None:  # dexray's batched envs take the autoreset mode as a kwarg
        env = gym.make_vec(
            env_id,
            num_envs,
            vectorization_mode="vector_entry_point",
            autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
            **env_kwargs,
        )
    else:
        env = gym.make_vec(
            env_id,
            num_envs,
            vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
            **env_kwargs,
        )
    if env.metadata.get("autoreset_mode") != gym.vector.AutoresetMode.SAME_STEP:
        raise ValueError(f"{env_id}: rollout workers need a same-step autoreset vector env")
    env.reset(seed=seed)
    return env


class RolloutWorker:
    """Hosts ``num_envs`` envs; `sample(T)` returns a TrajectoryBatch with episode statistics."""

    def __init__(
        self,
        env_id: str,
        num_envs: int,
        policy: PolicySpec,
        seed: int = 0,
        worker_index: int = 0,
        env_kwargs: dict | None = None,
    ):
        torch.set_num_threads(1)
        self.worker_index = worker_index
        self.env = make_vector_env(env_id, num_envs, seed=seed + 10_007 * worker_index, env_kwargs=env_kwargs)
        self.num_envs = num_envs
        space = self.env.single_action_space
        self.low, self.high = space.low.astype(np.float32), space.high.astype(np.float32)
        obs_dim = int(np.prod(self.env.single_observation_space.shape))
        self.spec = policy
        self.net = build_policy(policy.kind, obs_dim, int(np.prod(space.shape)), policy.hidden).eval()
        self.version = -1
        self.teacher = None
        self.rng = np.random.default_rng(seed + 7919 * worker_index)
        self.obs, _ = self.env.reset(seed=seed + 10_007 * worker_index)
        self.ep_return = np.zeros(num_envs)
        self.ep_length = np.zeros(num_envs, dtype=np.int64)

    def set_teacher(self, teacher) -> None:
        """A controller acting on observations, ``teacher(obs [N, obs_dim]) -> env actions [N, act_dim]``.

        ``sample(..., use_teacher=True)`` then acts with it (plus Gaussian noise of ``teacher_noise``,
        in normalised action units), so off-policy learners see what good behaviour looks like.
        """
        self.teacher = teacher
        if hasattr(teacher, "reset"):
            teacher.reset(self.num_envs)

    def set_weights(self, weights: dict[str, np.ndarray], version: int) -> int:
        self.net.load_state_dict({k: torch.tensor(v) for k, v in weights.items()})
        self.version = version
        return version

    def where(self) -> dict:
        """The node and process this worker runs in (placement checks, fault-injection tests)."""
        import os

        import ray

        return {"node_id": ray.get_runtime_context().get_node_id(), "pid": os.getpid()}

    @torch.no_grad()
    def _act(self, obs: np.ndarray, random: bool, teacher_noise: float | None) -> tuple[np.ndarray, dict]:
        if random:
            return self.rng.uniform(-1, 1, (self.num_envs, len(self.low))).astype(np.float32), {}
        if teacher_noise is not None:
            env_action = np.asarray(self.teacher(obs), dtype=np.float32).reshape(self.num_envs, -1)
            action = 2 * (env_action - self.low) / (self.high - self.low) - 1
            action = action + teacher_noise * self.rng.standard_normal(action.shape)
            return np.clip(action, -1, 1).astype(np.float32), {}
        obs_t = torch.as_tensor(obs, dtype=torch.float32)
        action, log_prob = self.net(obs_t)
        extras = {}
        if self.spec.kind == "gaussian_ac":
            extras = {"log_prob": log_prob.numpy(), "value": self.net.value(obs_t).numpy()}
        action = action.numpy()
        if self.spec.exploration_noise > 0:
            action = np.clip(
                action + self.spec.exploration_noise * self.rng.standard_normal(action.shape), -1, 1
            )
        return action.astype(np.float32), extras

    def sample(
        self,
        num_steps: int,
        random_actions: bool = False,
        use_teacher: bool = False,
        teacher_noise: float = 0.1,
    ) -> TrajectoryBatch:
        if use_teacher and self.teacher is None:
            raise ValueError("sample(use_teacher=True) needs set_teacher() first")
        n, obs_dim = self.num_envs, self.obs.shape[1]
        act_dim = len(self.low)
        out = {
            "obs": np.zeros((num_steps, n, obs_dim), np.float32),
            "actions": np.zeros((num_steps, n, act_dim), np.float32),
            "rewards": np.zeros((num_steps, n), np.float32),
            "next_obs": np.zeros((num_steps, n, obs_dim), np.float32),
            "terminated": np.zeros((num_steps, n), bool),
            "truncated": np.zeros((num_steps, n), bool),
        }
        extras: dict[str, np.ndarray] = {}
        episodes: dict[str, list] = {"return": [], "length": []}
        for t in range(num_steps):
            action, step_extras = self._act(self.obs, random_actions, teacher_noise if use_teacher else None)
            env_action = self.low + (np.clip(action, -1, 1) + 1) * 0.5 * (self.high - self.low)
            next_obs, reward, terminated, truncated, info = self.env.step(env_action)
            done = terminated | truncated
            true_next = next_obs.copy()
            if done.any():
                final = np.asarray([f for f, d in zip(info["final_obs"], done) if d])
                true_next[done] = final
            out["obs"][t], out["actions"][t], out["rewards"][t] = self.obs, action, reward
            out["next_obs"][t], out["terminated"][t], out["truncated"][t] = true_next, terminated, truncated
            for key, value in step_extras.items():
                extras.setdefault(key, np.zeros((num_steps, n), np.float32))[t] = value
            self.ep_return += reward
            self.ep_length += 1
            for i in np.flatnonzero(done):
                episodes["return"].append(self.ep_return[i])
                episodes["length"].append(self.ep_length[i])
                for key, value in (info.get("final_info", {}).get("metrics", {}) or {}).items():
                    if key not in ("return", "length"):  # the worker's own counts cover every env
                        episodes.setdefault(key, []).append(np.asarray(value)[i])
            self.ep_return[done], self.ep_length[done] = 0.0, 0
            self.obs = next_obs
        if self.spec.kind == "gaussian_ac":  # the value of every successor, for GAE bootstrapping
            with torch.no_grad():
                nxt = torch.as_tensor(out["next_obs"].reshape(-1, obs_dim))
                extras["next_value"] = self.net.value(nxt).numpy().reshape(num_steps, n)
        return TrajectoryBatch(
            **out,
            extras=extras,
            episodes={k: np.asarray(v, dtype=np.float64) for k, v in episodes.items()},
            policy_version=self.version,
            worker_index=self.worker_index,
        )


def remote_rollout_worker(num_cpus: float = 1.0, max_restarts: int = -1):
    """The Ray actor class; restarts rerun the constructor, the driver then resends the weights."""
    import ray

    return ray.remote(num_cpus=num_cpus, max_restarts=max_restarts, max_task_retries=0)(RolloutWorker)
