"""The off-policy training driver: K rollout workers stream transitions to one learner actor.

Each iteration sends the latest weights (one object-store put shared by all workers), samples
``T`` steps of every worker's envs while the learner trains on what it already has, then adds
the new batches and asks for ``utd × new steps`` updates. Policy lag is one iteration, and the
update-to-data ratio is exact over the run. A worker that dies is restarted by Ray
(``max_restarts``); its batch is dropped, it gets the weights again, and training goes on.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import ray

from dexray.actors.rollout import PolicySpec, make_vector_env, remote_rollout_worker
from dexray.cluster.errors import UserError
from dexray.cluster.runtime import Demand, check_fits
from dexray.cluster.stopping import StopRequest
from dexray.learners.learner_actor import OFF_POLICY, OffPolicyLearner
from dexray.learners.td3 import TD3Config
from dexray.learners.tqc import TQCConfig


@dataclass
class OffPolicyConfig:
    algo: str = "tqc"  # "tqc" or "td3"
    num_workers: int = 2
    envs_per_worker: int = 8
    steps_per_sample: int = 25  # T: env steps per worker call, per env
    total_env_steps: int = 300_000
    warmup_env_steps: int = 5_000  # uniform-random actions before the policy acts
    utd: float = 1.0  # gradient updates per env step (the seed: one per interaction)
    learner_cpus: float = 1.0
    worker_cpus: float = 0.5
    checkpoint_every_s: float = 300.0
    eval_every_steps: int = 20_000
    keep_replay_in_checkpoint: bool = True
    # Off-policy learners can learn from any behaviour: with a teacher controller, this fraction of
    # worker batches is collected by it (plus teacher_noise), seeding the replay with good states.
    teacher_fraction: float = 0.0
    teacher_noise: float = 0.1
    seed: int = 0
    tqc: TQCConfig = field(default_factory=TQCConfig)
    td3: TD3Config = field(default_factory=TD3Config)

    def algo_config(self):
        if self.algo not in OFF_POLICY:
            raise UserError(f"unknown off-policy algorithm {self.algo!r}; choose from {sorted(OFF_POLICY)}")
        return getattr(self, self.algo)


@dataclass
class TrainState:
    """What the driver itself must checkpoint besides the learner."""

    env_steps: int = 0
    iteration: int = 0
    worker_restarts: int = 0
    best_eval: float = -np.inf
    solved_at_env_steps: int | None = None
    history: list[dict] = field(default_factory=list)


def train_offpolicy(
    cfg: OffPolicyConfig,
    env_id: str,
    env_kwargs: dict,
    *,
    logger=None,
    on_checkpoint: Callable[[int, dict], None] | None = None,
    evaluate: Callable[[dict], dict] | None = None,
    resume: dict | None = None,
    bar=None,
    max_seconds: float | None = None,
    on_iteration: Callable[[TrainState, list], None] | None = None,
    teacher=None,
    bc_teacher=None,
    stop_when_solved: bool = False,
) -> tuple[TrainState, dict]:
    """Train until ``total_env_steps`` (or ``max_seconds``); returns the driver state and final weights.

    ``evaluate(weights) -> metrics`` runs every ``eval_every_steps`` (it may set ``solved``);
    ``on_checkpoint(env_steps, state)`` receives a full, resumable state dict;
    ``on_iteration(state, workers)`` sees the worker handles (tests use it to kill one);
    ``teacher(obs) -> env actions`` acts in ``teacher_fraction`` of the batches after warm-up;
    ``bc_teacher`` is the learner's actor-regulariser teacher, needed when ``tqc.bc_weight > 0``;
    ``stop_when_solved`` ends training at the first evaluation that says ``solved`` (benchmarks).
    """
    check_fits(
        [
            Demand("learner", {"CPU": cfg.learner_cpus}),
            Demand("worker", {"CPU": cfg.worker_cpus}, cfg.num_workers),
        ]
    )
    algo_cfg = cfg.algo_config()
    probe = make_vector_env(env_id, 1, seed=cfg.seed, env_kwargs=env_kwargs)
    obs_dim = int(np.prod(probe.single_observation_space.shape))
    act_dim = int(np.prod(probe.single_action_space.shape))
    probe.close()

    _, _, kind = OFF_POLICY[cfg.algo]
    noise = algo_cfg.exploration_noise if cfg.algo == "td3" else 0.0
    spec = PolicySpec(kind=kind, hidden=list(algo_cfg.actor_hidden), exploration_noise=noise)
    learner = ray.remote(num_cpus=cfg.learner_cpus)(OffPolicyLearner).remote(
        cfg.algo, obs_dim, act_dim, algo_cfg, cfg.seed
    )
    worker_cls = remote_rollout_worker(num_cpus=cfg.worker_cpus)
    workers = [
        worker_cls.options(scheduling_strategy="SPREAD").remote(
            env_id, cfg.envs_per_worker, spec, seed=cfg.seed, worker_index=i, env_kwargs=env_kwargs
        )
        for i in range(cfg.num_workers)
    ]

    if getattr(algo_cfg, "bc_weight", 0.0) > 0:
        if bc_teacher is None:
            raise UserError(f"{cfg.algo}.bc_weight > 0 needs a BC teacher for this env")
        ray.get(learner.set_bc_teacher.remote(bc_teacher))
    if cfg.teacher_fraction > 0:
        if teacher is None:
            raise UserError("train.teacher_fraction > 0 needs a teacher controller for this env")
        ray.get([w.set_teacher.remote(teacher) for w in workers])
    teacher_rng = np.random.default_rng(cfg.seed + 1)

    state = TrainState()
    if resume is not None:  # a full resume has "driver"; a warm start from another run has only "learner"
        ray.get(learner.load_state_dict.remote(resume["learner"]))
        state = TrainState(**resume.get("driver", {}))

    def checkpoint() -> None:
        if on_checkpoint is not None:
            learner_state = ray.get(learner.state_dict.remote(cfg.keep_replay_in_checkpoint))
            on_checkpoint(state.env_steps, {"learner": learner_state, "driver": vars(state).copy()})

    start = time.monotonic()
    last_checkpoint = time.monotonic()
    next_eval = (state.env_steps // cfg.eval_every_steps + 1) * cfg.eval_every_steps
    pending_updates = 0
    weights, version = ray.get(learner.weights.remote())
    with StopRequest() as stop:
        while state.env_steps < cfg.total_env_steps:
            if max_seconds is not None and time.monotonic() - start > max_seconds:
                break
            if stop.requested:
                break
            weights_ref = ray.put(weights)
            warm = state.env_steps < cfg.warmup_env_steps
            sample_refs, taught = [], []
            for worker in workers:
                worker.set_weights.remote(weights_ref, version)
                taught.append(not warm and teacher_rng.random() < cfg.teacher_fraction)
                sample_refs.append(
                    worker.sample.remote(
                        cfg.steps_per_sample,
                        random_actions=warm,
                        use_teacher=taught[-1],
                        teacher_noise=cfg.teacher_noise,
                    )
                )
            train_ref = learner.train.remote(pending_updates)

            good, episodes = [], []
            for ref, worker, by_teacher in zip(sample_refs, workers, taught):
                try:
                    batch = ray.get(ref)
                except ray.exceptions.RayActorError:  # the worker died: Ray restarts it; drop this batch
                    state.worker_restarts += 1
                    if cfg.teacher_fraction > 0:
                        worker.set_teacher.remote(teacher)  # the restarted actor ran its constructor again
                    continue
                good.append(ref)
                if not by_teacher:  # episode statistics describe the policy, not the teacher
                    episodes.append(batch.episodes)
                state.env_steps += batch.env_steps
            metrics = ray.get(train_ref)
            learner.add.remote(*good)
            new_steps = len(good) * cfg.envs_per_worker * cfg.steps_per_sample
            pending_updates = 0 if state.env_steps < cfg.warmup_env_steps else int(round(cfg.utd * new_steps))
            weights, version = ray.get(learner.weights.remote())
            state.iteration += 1

            row = {
                "env_steps": state.env_steps,
                "iteration": state.iteration,
                "worker_restarts": state.worker_restarts,
            }
            row |= {f"train/{k}": v for k, v in metrics.items()}
            returns = np.concatenate([np.zeros(0), *(e.get("return", np.zeros(0)) for e in episodes)])
            if len(returns):  # (an iteration may have no policy batch, or no episode that ended)
                row["episode/return_mean"] = float(returns.mean())
                row["episode/length_mean"] = float(np.concatenate([e["length"] for e in episodes]).mean())
            if evaluate is not None and state.env_steps >= next_eval:
                next_eval += cfg.eval_every_steps
                result = evaluate(weights)
                row |= {f"eval/{k}": v for k, v in result.items() if np.isscalar(v)}
                score = float(result.get("score", -np.inf))
                state.best_eval = max(state.best_eval, score)
                if result.get("solved") and state.solved_at_env_steps is None:
                    state.solved_at_env_steps = state.env_steps
            state.history.append(
                {k: row[k] for k in row if k in ("env_steps", "episode/return_mean", "eval/score")}
            )
            if logger is not None:
                logger.log(state.env_steps, **row)
            if bar is not None:
                shown = {"ret": row["episode/return_mean"]} if "episode/return_mean" in row else {}
                if "eval/hold_error_rad" in row:
                    shown["hold_err"] = row["eval/hold_error_rad"]
                bar.advance(new_steps, ups=metrics.get("updates_per_s", 0.0), **shown)
            if on_iteration is not None:
                on_iteration(state, workers)
            if stop_when_solved and state.solved_at_env_steps is not None:
                break
            if time.monotonic() - last_checkpoint > cfg.checkpoint_every_s:
                checkpoint()
                last_checkpoint = time.monotonic()
    checkpoint()
    for actor in [*workers, learner]:
        ray.kill(actor)
    return state, weights
