"""`dexray bench ...`: throughput measured against baselines in the same run, written as JSON.

Every configuration runs in one process invocation on the same machine, so ratios are meaningful
even on a noisy shared machine; absolute numbers are reported with the machine they came from.
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from dexray.cluster.rundir import atomic_write_text


def machine_info() -> dict:
    import gymnasium
    import mujoco
    import ray

    return {
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "processor": platform.processor(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "ray": ray.__version__,
        "mujoco": mujoco.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
    }


def write_result(result: dict, out: str | Path | None) -> dict:
    result = {"machine": machine_info(), **result}
    text = json.dumps(result, indent=2, default=float)
    if out:
        atomic_write_text(out, text + "\n")
    print(text)
    return result


def _timed(fn, min_seconds: float) -> float:
    """Call ``fn() -> steps`` until ``min_seconds`` pass; steps per second."""
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < min_seconds:
        steps += fn()
    return steps / elapsed


def bench_rollout(
    env_id: str, num_envs: int = 16, num_workers: int = 2, seconds: float = 10.0, hidden=(256, 256)
) -> dict:
    """Env-steps/s with the same policy MLP acting in all three: a plain loop, SyncVectorEnv, workers."""
    import gymnasium as gym
    import ray

    from dexray.actors.rollout import PolicySpec, RolloutWorker, make_vector_env, remote_rollout_worker
    from dexray.cluster.runtime import connect
    from dexray.learners.networks import TanhGaussianActor

    torch.set_num_threads(1)
    import dexray.actors.envs  # noqa: F401

    make_vector_env(env_id, 1, seed=0).close()  # validates the id (a UserError) before anything runs
    single = gym.make(env_id)
    obs_dim = int(np.prod(single.observation_space.shape))
    act_dim = int(np.prod(single.action_space.shape))
    actor = TanhGaussianActor(obs_dim, act_dim, list(hidden)).eval()
    low, high = single.action_space.low, single.action_space.high

    obs, _ = single.reset(seed=0)

    @torch.no_grad()
    def plain_chunk() -> int:
        nonlocal obs
        for _ in range(200):
            a = actor(torch.as_tensor(obs, dtype=torch.float32)[None])[0][0].numpy()
            obs, _, term, trunc, _ = single.step(low + (a + 1) * 0.5 * (high - low))
            if term or trunc:
                obs, _ = single.reset()
        return 200

    sync = gym.make_vec(env_id, num_envs, vectorization_mode="sync")
    sync_obs, _ = sync.reset(seed=0)

    @torch.no_grad()
    def sync_chunk() -> int:
        nonlocal sync_obs
        for _ in range(50):
            a = actor(torch.as_tensor(sync_obs, dtype=torch.float32))[0].numpy()
            sync_obs, *_ = sync.step(low + (a + 1) * 0.5 * (high - low))
        return 50 * num_envs

    plain = _timed(plain_chunk, seconds)
    sync_rate = _timed(sync_chunk, seconds)

    spec = PolicySpec("tanh_gaussian", list(hidden))
    local = RolloutWorker(env_id, num_envs, spec, seed=0)  # one in-process worker: the batched env alone
    in_process = _timed(lambda: local.sample(50).env_steps, seconds)

    connect()
    weights = {k: v.numpy() for k, v in actor.state_dict().items()}
    cls = remote_rollout_worker(num_cpus=min(1.0, ray.cluster_resources()["CPU"] / num_workers))
    workers = [cls.remote(env_id, num_envs, spec, seed=0, worker_index=i) for i in range(num_workers)]
    ray.get([w.set_weights.remote(weights, 0) for w in workers])
    ray.get([w.sample.remote(10) for w in workers])  # warm up

    def workers_chunk() -> int:
        return sum(b.env_steps for b in ray.get([w.sample.remote(200) for w in workers]))

    workers_rate = _timed(workers_chunk, seconds)
    for w in workers:
        ray.kill(w)
    vec = make_vector_env(env_id, 1, seed=0)
    return {
        "bench": "rollout",
        "env": env_id,
        "num_envs": num_envs,
        "num_workers": num_workers,
        "policy_hidden": list(hidden),
        "vector_impl": type(vec.unwrapped).__name__,
        "plain_steps_per_s": plain,
        "sync_vector_steps_per_s": sync_rate,
        "worker_in_process_steps_per_s": in_process,
        "workers_steps_per_s": workers_rate,
        "ratio_workers_over_plain": workers_rate / plain,
        "ratio_workers_over_sync_vector": workers_rate / sync_rate,
    }


def _fill_replay_random(env_id: str, n: int, seed: int = 0):
    """Random-action transitions from the env, shared by both TQC implementations under test."""
    from dexray.actors.rollout import PolicySpec, RolloutWorker

    worker = RolloutWorker(env_id, 16, PolicySpec("tanh_gaussian", [8]), seed=seed)
    return worker.sample(max(1, n // 16), random_actions=True).flat_transitions()


def _sb3_tqc(cfg, env, learning_starts: int, seed: int = 0):
    """sb3-contrib's TQC configured exactly as a dexray TQCConfig."""
    from sb3_contrib import TQC as SB3TQC

    return SB3TQC(
        "MlpPolicy",
        env,
        learning_rate=cfg.lr,
        buffer_size=cfg.buffer_size,
        learning_starts=learning_starts,
        batch_size=cfg.batch_size,
        tau=cfg.tau,
        gamma=cfg.gamma,
        top_quantiles_to_drop_per_net=cfg.drop_per_net,
        policy_kwargs={
            "net_arch": {"pi": cfg.actor_hidden, "qf": cfg.critic_hidden},
            "n_critics": cfg.n_critics,
            "n_quantiles": cfg.n_quantiles,
        },
        device="cpu",
        seed=seed,
        verbose=0,
    )


def bench_tqc(
    env_id: str = "dexray/Pendubot-v0",
    updates: int = 200,
    quick: bool = True,
    solve_env_steps: int = 200_000,
    net: str = "seed",
    solve_env: str | None = None,
    solve_return: float = -200.0,
    solve_seeds: int = 3,
) -> dict:
    """TQC update throughput, dexray vs sb3-contrib configured identically, one thread each.

    Both learn from the same random-action replay of ``env_id``. Unless ``quick``, both also train
    on ``solve_env`` (default ``env_id``) until solved (see ``solve_criterion``), to compare env steps.
    """
    import gymnasium as gym

    from dexray.learners.replay import ReplayBuffer
    from dexray.learners.tqc import TQC, TQCConfig

    torch.set_num_threads(1)
    import dexray.actors.envs  # noqa: F401

    cfg = TQCConfig() if net == "seed" else TQCConfig(actor_hidden=[256, 256], critic_hidden=[256, 256])
    obs, act, rew, nxt, term = _fill_replay_random(env_id, 20_000)
    obs_dim, act_dim = obs.shape[1], act.shape[1]

    ours = TQC(obs_dim, act_dim, cfg, seed=0)
    replay = ReplayBuffer(obs_dim, act_dim, len(rew), seed=0)
    replay.add(obs, act, rew, nxt, term)

    env = gym.make(env_id)
    theirs = _sb3_tqc(cfg, env, learning_starts=10**9)
    theirs.learn(total_timesteps=1)  # sets up its logger; learning_starts keeps it from training
    rb = theirs.replay_buffer
    n = len(rew)
    rb.observations[:n, 0] = obs
    rb.next_observations[:n, 0] = nxt
    # sb3 stores actions rescaled to [-1, 1], as dexray's workers do
    rb.actions[:n, 0] = act
    rb.rewards[:n, 0] = rew
    rb.dones[:n, 0] = term
    rb.pos, rb.full = n, False

    def ours_chunk() -> int:
        for _ in range(10):
            ours.update(replay.sample(cfg.batch_size))
        return 10

    def theirs_chunk() -> int:
        theirs.train(gradient_steps=10, batch_size=cfg.batch_size)
        return 10

    ours_chunk(), theirs_chunk()  # warm-up: allocator, first-call overheads
    seconds = max(5.0, updates / 20)
    # interleave the two so drifting machine load affects both alike
    ours_rates, theirs_rates = [], []
    for _ in range(3):
        ours_rates.append(_timed(ours_chunk, seconds / 3))
        theirs_rates.append(_timed(theirs_chunk, seconds / 3))
    ours_rate, theirs_rate = float(np.median(ours_rates)), float(np.median(theirs_rates))
    result = {
        "bench": "tqc",
        "env": env_id,
        "config": {
            "n_critics": cfg.n_critics,
            "n_quantiles": cfg.n_quantiles,
            "drop_per_net": cfg.drop_per_net,
            "actor_hidden": cfg.actor_hidden,
            "critic_hidden": cfg.critic_hidden,
            "batch_size": cfg.batch_size,
        },
        "threads": 1,
        "dexray_updates_per_s": ours_rate,
        "sb3_updates_per_s": theirs_rate,
        "ratio_updates": ours_rate / theirs_rate,
        "quick": quick,
    }
    if not quick:
        result |= _steps_to_solve(
            solve_env or env_id, cfg, solve_env_steps, solve_return, seeds=tuple(range(solve_seeds))
        )
    return result


def _mean_return(act, env_id: str, episodes: int = 10, seed: int = 10_000) -> float:
    """Deterministic mean return of ``act(obs [B, d]) -> actions [B, a]`` over fixed-seed episodes."""
    import gymnasium as gym

    env = gym.make(env_id)
    total = 0.0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(act(obs[None])[0])
            total += float(reward)
            done = terminated or truncated
    return total / episodes


def solve_criterion(env_id: str, solve_return: float):
    """``(judge(act) -> {"solved", "score", ...}, eval_every)`` for the train-to-solve comparison.

    dexray/Pendubot-v0: every target held within ``solved_hold_error_rad`` on the nominal plant (the
    issue's own bar; plain TQC, dexray's or sb3's, needs far more than 200k steps for it here).
    Any other env: deterministic mean return over 10 fixed-seed episodes ≥ ``solve_return`` (Pendulum-v1:
    −200, where random actions score about −1200).
    """
    if env_id == "dexray/Pendubot-v0":
        from dexray.actors.envs.pendubot_dynamics import observation
        from dexray.cluster.pendubot import PendubotTrainConfig, evaluate_accel

        bar = PendubotTrainConfig().solved_hold_error_rad

        class _Controller:
            def __init__(self, act):
                self.act = act

            def reset(self, n):
                pass

            def __call__(self, x, target):
                return self.act(observation(x, target))[:, 0]

        def judge(act) -> dict:
            r = evaluate_accel(_Controller(act))
            return {**r, "solved": r["hold_error_rad"] <= bar, "score": -r["hold_error_rad"]}

        return judge, 10_000

    def judge(act) -> dict:
        ret = _mean_return(act, env_id)
        return {"mean_return": ret, "solved": ret >= solve_return, "score": ret}

    return judge, 500


def _steps_to_solve(env_id: str, cfg, budget: int, solve_return: float = -200.0, seeds=(0, 1, 2)) -> dict:
    """Env steps until each learner's deterministic policy passes ``solve_criterion``, per seed.

    Both run the seed's regime, one update per env step, and are judged at the same env-step marks: sb3
    on one env, dexray with one rollout worker of one env on the local cluster (so its policy acts on
    weights at most ``steps_per_sample`` steps old, a handicap sb3 does not have). The headline keys are
    medians over ``seeds``, an unsolved run counting as the budget.
    """
    import gymnasium as gym
    import ray
    from stable_baselines3.common.callbacks import BaseCallback

    from dexray.cluster.offpolicy import OffPolicyConfig, train_offpolicy
    from dexray.cluster.runtime import connect
    from dexray.learners.bundle import PolicyBundle

    judge, eval_every = solve_criterion(env_id, solve_return)
    space = gym.make(env_id).action_space
    names = {"obs_names": [], "action_names": [f"a{i}" for i in range(space.shape[0])]}

    def ours_act(weights):
        bundle = PolicyBundle.from_torch_actor(
            weights, "tanh_gaussian", action_low=space.low, action_high=space.high, **names
        )
        return bundle.act

    class _EvalUntilSolved(BaseCallback):
        def __init__(self):
            super().__init__()
            self.solved_at, self.curve = None, []

        def _on_step(self) -> bool:
            if self.num_timesteps % eval_every:
                return True
            result = judge(lambda obs: self.model.predict(obs, deterministic=True)[0])
            self.curve.append(float(result["score"]))
            if result["solved"]:
                self.solved_at = self.num_timesteps
                return False
            return True

    connect()
    runs = {"dexray": [], "sb3": []}
    for seed in seeds:
        train_cfg = OffPolicyConfig(
            num_workers=1,
            envs_per_worker=1,
            steps_per_sample=25,
            total_env_steps=budget,
            warmup_env_steps=cfg.batch_size,
            utd=1.0,
            eval_every_steps=eval_every,
            seed=seed,
            tqc=cfg,
        )
        curve = []

        def ours_eval(weights, curve=curve):
            result = judge(ours_act(weights))
            curve.append(float(result["score"]))
            return result

        start = time.perf_counter()
        state, _ = train_offpolicy(train_cfg, env_id, {}, evaluate=ours_eval, stop_when_solved=True)
        runs["dexray"].append(
            {
                "seed": seed,
                "steps": state.solved_at_env_steps,
                "wall_s": time.perf_counter() - start,
                "curve": curve,
            }
        )
        model = _sb3_tqc(cfg, gym.make(env_id), learning_starts=cfg.batch_size, seed=seed)
        callback = _EvalUntilSolved()
        start = time.perf_counter()
        model.learn(total_timesteps=budget, callback=callback)
        runs["sb3"].append(
            {
                "seed": seed,
                "steps": callback.solved_at,
                "wall_s": time.perf_counter() - start,
                "curve": callback.curve,
            }
        )
    ray.shutdown()

    def median(name):
        return float(np.median([budget if r["steps"] is None else r["steps"] for r in runs[name]]))

    return {
        "solve_env": env_id,
        "solve_budget_env_steps": budget,
        "solve_eval_every_env_steps": eval_every,
        "solve_seeds": list(seeds),
        "dexray_steps_to_solve": median("dexray"),
        "sb3_steps_to_solve": median("sb3"),
        "dexray_solve_runs": runs["dexray"],
        "sb3_solve_runs": runs["sb3"],
    }
