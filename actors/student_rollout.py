"""Rollout workers of the vision student (VIRAL §2.6, §2.9): N `G1VisionEnv`s stepped in one process.

Every env has a fixed driver role. Teacher-driven envs execute the teacher's action (the BC part);
student-driven envs execute the student's (the DAgger part); on every step of every env the teacher
labels the observation (`TeacherPolicy.act` on the privileged teacher observation), so the label is the
teacher's action whoever drove. `mixture_roles` assigns the roles for a whole cluster: with α·K·N envs
teacher-driven out of K workers × N envs, filled in worker order, so α = 0.5 with two workers gives one
worker of each kind and with one worker the first half of its envs.

`sample(T)` returns a `StudentBatch` of fixed-shape ``[T, N, ...]`` numpy arrays and the statistics of
the episodes that ended, tagged with the student weight version that acted: one Ray call per T steps of
N envs, never one per env step. The class knows nothing about Ray; `remote_student_worker` wraps it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from dexray.cluster.errors import UserError

TEACHER, STUDENT = "teacher", "student"


def mixture_roles(alpha: float, num_workers: int, envs_per_worker: int) -> list[list[str]]:
    """Driver role of every env, per worker: the first round(α·K·N) envs in worker order are teacher-driven.

    Refuses a mixture the env count cannot realise (0 < α < 1 rounding to all-teacher or all-student).
    """
    if not 0.0 <= alpha <= 1.0:
        raise UserError(f"alpha must be in [0, 1], not {alpha}")
    total = num_workers * envs_per_worker
    n_teacher = int(math.floor(alpha * total + 0.5))
    if 0 < alpha < 1 and n_teacher in (0, total):
        raise UserError(
            f"alpha={alpha} with {total} env(s) in total rounds to a single driver; "
            "use more workers or envs per worker (at least 2 envs for a mixture)"
        )
    flat = [TEACHER] * n_teacher + [STUDENT] * (total - n_teacher)
    return [flat[w * envs_per_worker : (w + 1) * envs_per_worker] for w in range(num_workers)]


@dataclass
class StudentBatch:
    """``T`` steps of ``N`` envs (the TrajectoryBatch of the student: images apart, no successor copies,
    the supervision in ``labels``). ``first[t]`` marks the first step of an episode, ``student_driven``
    who chose the executed ``actions``; ``episodes`` holds one entry per finished episode (the env's
    ``info["metrics"]`` plus return, length and ``student_driven``)."""

    rgb: np.ndarray  # uint8 [T, N, H, W, 3]
    proprio: np.ndarray  # float32 [T, N, P]
    privileged: np.ndarray  # float32 [T, N, 89]: the simulator's state (auxiliary targets, never an input)
    labels: np.ndarray  # float32 [T, N, A]: the teacher's action on the same observation
    actions: np.ndarray  # float32 [T, N, A]: what was executed
    rewards: np.ndarray  # float32 [T, N]
    terminated: np.ndarray  # bool [T, N]
    truncated: np.ndarray  # bool [T, N]
    first: np.ndarray  # bool [T, N]
    student_driven: np.ndarray  # bool [T, N]
    episodes: dict[str, np.ndarray] = field(default_factory=dict)
    policy_version: int = -1
    worker_index: int = 0

    @property
    def env_steps(self) -> int:
        return int(self.rewards.size)


def concat_student_batches(batches: list[StudentBatch]) -> StudentBatch:
    """Join worker batches along the env axis; episodes are concatenated."""
    cat = {
        name: np.concatenate([getattr(b, name) for b in batches], axis=1)
        for name in (
            "rgb",
            "proprio",
            "privileged",
            "labels",
            "actions",
            "rewards",
            "terminated",
            "truncated",
            "first",
        )
    }
    keys = sorted({k for b in batches for k in b.episodes})
    n = [len(b.episodes.get("length", ())) for b in batches]
    episodes = {
        k: np.concatenate([b.episodes.get(k, np.full(m, np.nan)) for b, m in zip(batches, n)]) for k in keys
    }
    return StudentBatch(
        **cat,
        student_driven=np.concatenate([b.student_driven for b in batches], axis=1),
        episodes=episodes,
        policy_version=min(b.policy_version for b in batches),
    )


class StudentRolloutWorker:
    """Hosts one `G1VisionEnv` per entry of ``roles``; `sample(T)` returns a `StudentBatch`.

    ``teacher`` is a `cluster.g1.TeacherPolicy` (an object, so a remote node need not hold the file; the
    driver may send it with `set_teacher` instead, which keeps the constructor's arguments small for
    Ray's actor restarts); ``net_cfg`` the `StudentNetConfig` of the learner's network, rebuilt here for
    the student-driven envs; ``vision`` the env's `VisionConfig` (or its dict) and ``env_kwargs`` the
    G1PlacePickEnv options.
    """

    def __init__(
        self,
        roles: list[str],
        teacher,
        net_cfg,
        vision=None,
        env_kwargs: dict | None = None,
        seed: int = 0,
        worker_index: int = 0,
        teacher_noise: float = 0.0,
    ):
        from dexray.actors.envs.g1_vision import G1VisionEnv

        torch.set_num_threads(1)
        if any(r not in (TEACHER, STUDENT) for r in roles) or not roles:
            raise ValueError(f"roles must be a non-empty list of {TEACHER!r}/{STUDENT!r}, got {roles}")
        self.roles, self.worker_index, self.teacher = list(roles), worker_index, teacher
        self.student_mask = np.array([r == STUDENT for r in roles])
        self.student_rows = np.flatnonzero(self.student_mask)
        self.teacher_noise = float(teacher_noise)
        self.rng = np.random.default_rng(seed + 7919 * worker_index)
        self.envs = [G1VisionEnv(vision=vision, **dict(env_kwargs or {})) for _ in roles]
        self.policy, self.state, self.version = None, None, -1
        if len(self.student_rows):
            from dexray.learners.student_nets import StudentPolicy

            # a pretrained encoder's weights arrive with the learner's weights, not from its file
            self.policy = StudentPolicy(net_cfg, load_encoder_weights=False).eval()
            self.state = self.policy.initial_state(len(self.student_rows))
        base = seed + 10_007 * worker_index
        self.obs = [env.reset(seed=base + i)[0] for i, env in enumerate(self.envs)]
        self.first = np.ones(len(roles), bool)
        self.ep_return = np.zeros(len(roles))
        self.ep_length = np.zeros(len(roles), np.int64)

    @property
    def num_envs(self) -> int:
        return len(self.envs)

    def set_teacher(self, teacher) -> None:
        self.teacher = teacher

    def set_weights(self, weights: dict[str, np.ndarray], version: int) -> int:
        if self.policy is not None:  # copies: arrays from the object store are read-only
            self.policy.load_state_dict({k: torch.tensor(v) for k, v in weights.items()})
        self.version = int(version)
        return self.version

    def _stacked(self) -> dict[str, np.ndarray]:
        return {k: np.stack([o[k] for o in self.obs]) for k in ("rgb", "proprio", "privileged")}

    def act(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(executed actions, teacher labels) for the stacked observation of all envs."""
        from dexray.actors.envs.g1_vision import teacher_obs

        if self.teacher is None:
            raise RuntimeError("the worker has no teacher: pass one to the constructor or set_teacher")
        labels = np.asarray(self.teacher.act(teacher_obs(obs)), np.float32).reshape(self.num_envs, -1)
        actions = labels.copy()
        if self.teacher_noise > 0:
            actions += self.teacher_noise * self.rng.standard_normal(actions.shape).astype(np.float32)
        if self.policy is not None:
            rows = self.student_rows
            a, self.state = self.policy.step(obs["rgb"][rows], obs["proprio"][rows], self.state)
            actions[rows] = a.numpy()
        return np.clip(actions, -1.0, 1.0), labels

    def sample(self, num_steps: int) -> StudentBatch:
        n = self.num_envs
        first_obs = self.obs[0]
        out = {
            "rgb": np.zeros((num_steps, n, *first_obs["rgb"].shape), np.uint8),
            "proprio": np.zeros((num_steps, n, first_obs["proprio"].shape[0]), np.float32),
            "privileged": np.zeros((num_steps, n, first_obs["privileged"].shape[0]), np.float32),
            "rewards": np.zeros((num_steps, n), np.float32),
            "terminated": np.zeros((num_steps, n), bool),
            "truncated": np.zeros((num_steps, n), bool),
            "first": np.zeros((num_steps, n), bool),
        }
        labels = actions = None
        episodes: dict[str, list] = {"return": [], "length": [], "student_driven": []}
        for t in range(num_steps):
            obs = self._stacked()
            action, label = self.act(obs)
            if labels is None:
                labels = np.zeros((num_steps, n, label.shape[1]), np.float32)
                actions = np.zeros_like(labels)
            out["rgb"][t], out["proprio"][t], out["first"][t] = obs["rgb"], obs["proprio"], self.first
            out["privileged"][t] = obs["privileged"]
            labels[t], actions[t] = label, action
            done = np.zeros(n, bool)
            for i, env in enumerate(self.envs):
                o, r, term, trunc, info = env.step(action[i])
                out["rewards"][t, i], out["terminated"][t, i], out["truncated"][t, i] = r, term, trunc
                self.ep_return[i] += r
                self.ep_length[i] += 1
                if term or trunc:
                    done[i] = True
                    episodes["return"].append(self.ep_return[i])
                    episodes["length"].append(self.ep_length[i])
                    episodes["student_driven"].append(float(self.student_mask[i]))
                    for key, value in (info.get("metrics") or {}).items():
                        episodes.setdefault(key, []).append(float(value))
                    self.ep_return[i], self.ep_length[i] = 0.0, 0
                    o, _ = env.reset()
                self.obs[i] = o
            if self.policy is not None and done[self.student_rows].any():
                self.state = self.policy.reset_state(self.state, done[self.student_rows])
            self.first = done
        m = len(episodes["length"])
        return StudentBatch(
            **out,
            labels=labels,
            actions=actions,
            student_driven=np.broadcast_to(self.student_mask, (num_steps, n)).copy(),
            episodes={k: np.asarray(v, np.float64) for k, v in episodes.items() if len(v) == m},
            policy_version=self.version,
            worker_index=self.worker_index,
        )

    def close(self) -> None:
        for env in self.envs:
            env.close()


def remote_student_worker(num_cpus: float = 0.5, max_restarts: int = -1):
    """The Ray actor class; a restart reruns the constructor and the driver resends the weights."""
    import ray

    return ray.remote(num_cpus=num_cpus, max_restarts=max_restarts, max_task_retries=0)(StudentRolloutWorker)
