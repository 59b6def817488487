"""The on-policy training driver (PPO): sync weights → every worker samples T steps → one update.

The learner runs in the driver process (PPO's update is short and needs every batch at once);
workers run as Ray actors, so sampling spreads over the cluster. A worker that dies is restarted
by Ray and that iteration simply uses the batches that arrived.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import ray
import torch

from dexray.actors.rollout import PolicySpec, TrajectoryBatch, make_vector_env, remote_rollout_worker
from dexray.cluster.runtime import Demand, check_fits
from dexray.cluster.stopping import StopRequest
from dexray.learners.ppo import PPO, PPOConfig


@dataclass
class OnPolicyConfig:
    num_workers: int = 2
    envs_per_worker: int = 16
    steps_per_iteration: int = 64  # T per env between updates
    iterations: int = 200
    worker_cpus: float = 1.0
    seed: int = 0
    ppo: PPOConfig = field(default_factory=PPOConfig)


def concat_batches(batches: list[TrajectoryBatch]) -> TrajectoryBatch:
    """Join worker batches along the env axis: ``[T, N1] + [T, N2] → [T, N1 + N2]``."""

    def cat(arrays):
        return np.concatenate(arrays, axis=1)

    first = batches[0]
    return TrajectoryBatch(
        obs=cat([b.obs for b in batches]),
        actions=cat([b.actions for b in batches]),
        rewards=cat([b.rewards for b in batches]),
        next_obs=cat([b.next_obs for b in batches]),
        terminated=cat([b.terminated for b in batches]),
        truncated=cat([b.truncated for b in batches]),
        extras={k: cat([b.extras[k] for b in batches]) for k in first.extras},
        episodes={
            k: np.concatenate([b.episodes.get(k, np.zeros(0)) for b in batches]) for k in first.episodes
        },
        policy_version=min(b.policy_version for b in batches),
    )


def train_onpolicy(
    cfg: OnPolicyConfig,
    env_id: str,
    env_kwargs: dict,
    *,
    logger=None,
    bar=None,
    on_iteration: Callable[[int, dict], None] | None = None,
    ppo: PPO | None = None,
    start_iteration: int = 0,
    start_env_steps: int = 0,
    max_seconds: float | None = None,
    max_env_steps: int | None = None,
    worker_seed: int | None = None,
    extend_row: Callable[[TrajectoryBatch, dict], None] | None = None,
    aux_loss: Callable[[int], Callable | None] | None = None,
) -> tuple[PPO, list[dict]]:
    """Run iterations ``start_iteration … cfg.iterations − 1``; returns the learner and the rows logged.

    Pass ``ppo`` to train a learner the caller holds (one restored from a checkpoint, for ``--resume``,
    or one whose state ``on_iteration`` saves); rows also carry the mean of every per-episode metric the
    env reports (``episode/<name>_mean``, e.g. the piano's F1). ``max_seconds`` and ``max_env_steps`` end
    training early. Hooks for callers with more to do (the G1 teacher): ``worker_seed`` (default
    ``cfg.seed``; a resumed run passes another so it does not replay its first episodes),
    ``extend_row(batch, row)`` adds entries before the row is logged, ``aux_loss(it)`` returns an extra
    loss for this iteration's update (`PPO.update`'s ``aux_loss``) or None.
    """
    torch.set_num_threads(1)
    check_fits([Demand("worker", {"CPU": cfg.worker_cpus}, cfg.num_workers)])
    probe = make_vector_env(env_id, 1, seed=cfg.seed, env_kwargs=env_kwargs)
    obs_dim = int(np.prod(probe.single_observation_space.shape))
    act_dim = int(np.prod(probe.single_action_space.shape))
    probe.close()
    ppo = ppo if ppo is not None else PPO(obs_dim, act_dim, cfg.ppo, seed=cfg.seed)
    spec = PolicySpec(kind="gaussian_ac", hidden=list(cfg.ppo.hidden))
    cls = remote_rollout_worker(num_cpus=cfg.worker_cpus)
    seed = cfg.seed if worker_seed is None else worker_seed
    workers = [
        cls.options(scheduling_strategy="SPREAD").remote(
            env_id, cfg.envs_per_worker, spec, seed=seed, worker_index=i, env_kwargs=env_kwargs
        )
        for i in range(cfg.num_workers)
    ]
    history, env_steps = [], start_env_steps
    start = time.monotonic()
    with StopRequest() as stop:
        try:
            for it in range(start_iteration, cfg.iterations):
                if max_seconds is not None and time.monotonic() - start > max_seconds:
                    break
                if stop.requested:
                    break
                if max_env_steps is not None and env_steps >= max_env_steps:
                    break
                t0 = time.monotonic()
                weights_ref = ray.put(ppo.get_weights())
                refs = []
                for w in workers:
                    w.set_weights.remote(weights_ref, it)
                    refs.append(w.sample.remote(cfg.steps_per_iteration))
                batches = []
                for ref in refs:
                    try:
                        batches.append(ray.get(ref))
                    except ray.exceptions.RayActorError:
                        continue  # restarted by Ray; it gets the weights again next iteration
                if not batches:
                    continue
                batch = concat_batches(batches)
                sample_s = time.monotonic() - t0
                env_steps += batch.env_steps
                extra = aux_loss(it) if aux_loss is not None else None
                stats = ppo.update(batch) if extra is None else ppo.update(batch, aux_loss=extra)
                row = {
                    "env_steps": env_steps,
                    **{f"train/{k}": v for k, v in stats.items()},
                    "time/sample_s": sample_s,
                    "time/update_s": time.monotonic() - t0 - sample_s,
                    "time/env_steps_per_s": batch.env_steps / max(sample_s, 1e-9),
                }
                if len(batch.episodes.get("return", [])):
                    row["episode/return_mean"] = float(batch.episodes["return"].mean())
                    for key, values in batch.episodes.items():
                        if key not in ("return", "length") and len(values):
                            row[f"episode/{key}_mean"] = float(np.mean(values))
                if extend_row is not None:
                    extend_row(batch, row)
                history.append(row)
                if logger is not None:
                    logger.log(env_steps, **row)
                if bar is not None:
                    bar.advance(1, ret=row.get("episode/return_mean", float("nan")))
                if on_iteration is not None:
                    on_iteration(it, row)
        finally:
            for w in workers:
                ray.kill(w)
    return ppo, history
