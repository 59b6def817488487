"""The off-policy learner process: an algorithm and its replay, fed with worker batches.

Workers' TrajectoryBatches arrive as object-store references; the learner adds them to its replay
and runs a requested number of updates, so the driver sets the update-to-data ratio. It never
touches files: checkpoints travel back to the driver as state dicts.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from dexray.learners.replay import ReplayBuffer
from dexray.learners.td3 import TD3, TD3Config
from dexray.learners.tqc import TQC, TQCConfig

# name → (algorithm, its config, the acting network kind rollout workers rebuild)
OFF_POLICY = {"tqc": (TQC, TQCConfig, "tanh_gaussian"), "td3": (TD3, TD3Config, "deterministic")}


class OffPolicyLearner:
    def __init__(self, algo: str, obs_dim: int, act_dim: int, algo_cfg, seed: int = 0):
        torch.set_num_threads(1)
        torch.set_flush_denormal(True)  # tiny Adam moments must not fall into slow denormal arithmetic
        cls, _, _ = OFF_POLICY[algo]
        self.algo = cls(obs_dim, act_dim, algo_cfg, seed=seed)
        self.replay = ReplayBuffer(obs_dim, act_dim, algo_cfg.buffer_size, seed=seed)
        self.batch_size = algo_cfg.batch_size
        self.version = 0

    def set_bc_teacher(self, teacher) -> None:
        """The teacher of the algorithm's actor regulariser (TQC ``bc_weight``), sent once by the driver."""
        self.algo.set_bc_teacher(teacher)

    def add(self, *batches) -> int:
        for batch in batches:
            self.replay.add(*batch.flat_transitions())
        return self.replay.size

    def train(self, n_updates: int) -> dict[str, float]:
        """Run ``n_updates`` gradient steps; returns mean metrics and the updates/s it achieved."""
        start = time.perf_counter()
        sums: dict[str, float] = {}
        for _ in range(n_updates):
            for key, value in self.algo.update(self.replay.sample(self.batch_size)).items():
                sums[key] = sums.get(key, 0.0) + value
        if n_updates:
            self.version += 1
        elapsed = time.perf_counter() - start
        metrics = {k: v / max(n_updates, 1) for k, v in sums.items()}
        metrics["updates_per_s"] = n_updates / elapsed if elapsed > 0 else float("nan")
        metrics["updates"] = float(self.algo.updates)
        return metrics

    def weights(self) -> tuple[dict[str, np.ndarray], int]:
        return self.algo.get_weights(), self.version

    def state_dict(self, include_replay: bool = True) -> dict:
        state = {"algo": self.algo.state_dict(), "version": self.version}
        if include_replay:
            state["replay"] = self.replay.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        self.algo.load_state_dict(state["algo"])
        self.version = int(state["version"])
        if "replay" in state:
            self.replay.load_state_dict(state["replay"])
