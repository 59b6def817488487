"""The G1 teacher pipeline (VIRAL stage 1): RSI demonstrations → privileged PPO → teacher policy file.

`record` makes the RSI demo file with the scripted demonstrator; `train_teacher` is what
`dexray g1 teacher train` runs: PPO (`learners.ppo`) through the shared on-policy driver
(`cluster.onpolicy`) on rollout workers (`actors.rollout`) of the embedded two-core cluster or any Ray
cluster, checkpointed every few iterations for `--resume`, with metrics (cycle success, cycles, cycle
time, stage reached, return) and learning-curve plots in the run directory; `--init-bc` starts it from a
behaviour-cloned actor and critic (`cluster.g1_bc`, `dexray g1 teacher bcdata|bc`).
`evaluate_teacher` runs deterministic episodes from fresh starts; `bench_g1` measures the env's steps/s
per core against plain `mj_step` of the same model in one run.

PPO settings: the paper's where they fit (γ 0.998, entropy 0.01, value coefficient 1, initial noise
std 0.5, MLP [512, 256, 128]); its learning rate 2e-5 was tuned for 32,768 envs, our batches are
~500 steps: a fixed 1e-4. (rsl_rl's adaptive-KL rule, target 0.01, ended every update at its 1e-5
floor, oscillating within the update; with 31 action dimensions at σ = 0.5 one update's KL was
≈ 0.017 there and ≈ 0.019 at the fixed 1e-4, measured in two short runs.) GAE λ 0.95, clip 0.2,
5 epochs × 4 minibatches, 64 steps per env per iteration (the digest leaves these open).
"""

from __future__ import annotations

import math
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexray.cluster.errors import UserError
from dexray.learners.ppo import PPOConfig

POLICY_FORMAT = "dexray-g1-teacher/1"
EPISODE_KEYS = ("cycles", "cycles_attempted", "cycle_time_s", "stage_reached", "failed", "bootstrap_failed")


def _paper_ppo() -> PPOConfig:
    return PPOConfig(
        hidden=[512, 256, 128],
        lr=1e-4,
        schedule="fixed",
        gamma=0.998,
        lam=0.95,
        entropy_coef=0.01,
        value_loss_coef=1.0,
        init_std=0.5,
        epochs=5,
        mini_batches=4,
    )


@dataclass
class G1EnvConfig:
    """The env options a teacher run sets (`dexray.actors.envs.g1_placepick.G1PlacePickConfig`)."""

    scene_seed: int = 0
    objects: list[str] = field(
        default_factory=lambda: [
            "cylinder",
            "can",
            "bottle",
            "box",
            "tall_prism",
            "spray_can",
            "hex_prism",
            "spool",
        ]
    )
    action_mode: str = "delta"
    demos: str = ""  # RSI demo file; empty: no RSI (fresh starts only, the ablation)
    rsi_fraction: float = 1.0
    max_cycles: int = 3
    max_seconds: float = 90.0
    reward_scale: float = 0.05  # episode returns of O(10) at γ = 0.998 (PPO here does not normalise values)

    def env_kwargs(self) -> dict:
        kw = {
            "scene_seed": self.scene_seed,
            "objects": tuple(self.objects),
            "action_mode": self.action_mode,
            "max_cycles": self.max_cycles,
            "max_seconds": self.max_seconds,
            "reward": {"scale": self.reward_scale},
        }
        if self.demos:
            kw["rsi_path"] = str(Path(self.demos).expanduser().resolve())
            kw["rsi_fraction"] = self.rsi_fraction
        return kw

    def checked_env_kwargs(self) -> dict:
        """`env_kwargs`, checked in the driver: bad env options and a missing or mismatched demo file are a
        one-line error here, before the cluster starts, not a failure on every worker."""
        from dexray.actors.envs.g1_placepick import G1PlacePickConfig

        kw = self.env_kwargs()
        G1PlacePickConfig.from_kwargs(**dict(kw))
        if self.demos:
            from dexray.actors.envs.g1_rsi import DemoSet

            DemoSet.load(kw["rsi_path"])
        return kw


@dataclass
class TeacherTrainConfig:
    name: str = "teacher"
    env: G1EnvConfig = field(default_factory=G1EnvConfig)
    num_workers: int = 2
    envs_per_worker: int = 4
    steps_per_iteration: int = 64
    total_env_steps: int = 5_000_000
    worker_cpus: float = 1.0
    checkpoint_every: int = 10  # iterations
    episode_window: int = 50  # finished episodes behind the logged success rates
    eval_episodes: int = 4  # deterministic fresh-start episodes at the end (0: none)
    seed: int = 0
    init_bc: str = ""  # a `dexray g1 teacher bc` run's bc.pt: start actor and critic from it
    bc_coef: float = 0.0  # weight of the BC term in the PPO loss at the first iteration (0: none)
    bc_decay_iterations: int = 50  # the BC weight falls linearly to 0 over this many iterations
    bc_data: str = ""  # demonstrator dataset for the BC term; empty: the one init_bc was trained on
    ppo: PPOConfig = field(default_factory=_paper_ppo)


def current_command() -> str:
    return (
        shlex.join(["dexray", *sys.argv[1:]]) if sys.argv and sys.argv[0].endswith("dexray") else "python API"
    )


# ---------------------------------------------------------------------------------------------
# Demonstrations


def record(
    out: str | Path,
    num_demos: int = 200,
    seed: int = 0,
    cycles_per_demo: int = 1,
    env: G1EnvConfig | None = None,
):
    """Record `num_demos` successful scripted demonstrations into the RSI file `out`; returns its stats."""
    from dexray.actors.envs.g1_rsi import record_demos
    from dexray.cluster.progress import progress

    env = env or G1EnvConfig()
    kwargs = {
        k: v for k, v in env.env_kwargs().items() if k not in ("rsi_path", "rsi_fraction", "max_cycles")
    }
    with progress(num_demos, "G1 demonstrations") as bar:
        demos, stats = record_demos(
            num_demos,
            seed=seed,
            env_kwargs=kwargs,
            cycles_per_demo=cycles_per_demo,
            bar=bar,
            command=current_command(),
        )
    demos.save(out)
    return stats


# ---------------------------------------------------------------------------------------------
# The teacher policy file


class TeacherPolicy:
    """The trained teacher: the actor MLP (ELU) in numpy, with the layout it was trained on.

    `act(obs)` takes the env's teacher observation [243] or [B, 243] and returns the deterministic
    action (the Gaussian's mean, clipped to [−1, 1]). `load` refuses a file of another observation
    layout (the student distils through this interface, see `g1_obs`).
    """

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]], meta: dict):
        self.layers, self.meta = layers, meta

    @classmethod
    def from_actor_state(cls, state: dict, meta: dict) -> TeacherPolicy:
        names = sorted(
            {k.rsplit(".", 1)[0] for k in state if k.startswith("actor.")}, key=lambda s: int(s.split(".")[1])
        )
        layers = [
            (
                np.asarray(state[f"{n}.weight"], dtype=np.float32).T.copy(),
                np.asarray(state[f"{n}.bias"], dtype=np.float32),
            )
            for n in names
        ]
        return cls(layers, meta)

    def act(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        for i, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if i < len(self.layers) - 1:
                x = np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))  # ELU
        return np.clip(x, -1.0, 1.0)

    def save(self, path: str | Path) -> Path:
        from dexray.actors.envs.g1_files import write_npz

        arrays = {}
        for i, (w, b) in enumerate(self.layers):
            arrays[f"w{i}"], arrays[f"b{i}"] = w, b
        return write_npz(path, self.meta, arrays)

    @classmethod
    def load(cls, path: str | Path) -> TeacherPolicy:
        from dexray.actors.envs.g1_files import read_npz
        from dexray.actors.envs.g1_obs import ACTION_DIM, OBS_LAYOUT, TEACHER_DIM

        meta, arrays = read_npz(path, "dexray G1 teacher policy", POLICY_FORMAT)
        n = sum(1 for k in arrays if k.startswith("w"))
        if n == 0 or any(f"b{i}" not in arrays or f"w{i}" not in arrays for i in range(n)):
            raise UserError(f"{path} is not a dexray G1 teacher policy (its layers are incomplete)")
        layers = [(arrays[f"w{i}"], arrays[f"b{i}"]) for i in range(n)]
        if meta.get("obs_layout") != OBS_LAYOUT or layers[0][0].shape[0] != TEACHER_DIM:
            raise UserError(
                f"{path} was trained on observation layout {meta.get('obs_layout')!r} "
                f"({layers[0][0].shape[0]} inputs); this env is {OBS_LAYOUT!r} ({TEACHER_DIM})"
            )
        if layers[-1][0].shape[1] != ACTION_DIM:
            raise UserError(f"{path} outputs {layers[-1][0].shape[1]} actions, this env takes {ACTION_DIM}")
        return cls(layers, meta)


def _policy_meta(cfg: TeacherTrainConfig, command: str, extra: dict | None = None) -> dict:
    from dexray.actors.envs.g1_obs import ACTION_NAMES, OBS_LAYOUT, TEACHER_DIM
    from dexray.actors.envs.g1_placepick import ENV_ID, TASK_VERSION
    from dexray.assets.g1.scene import SCENE_VERSION

    return {
        "format": POLICY_FORMAT,
        "env_id": ENV_ID,
        "obs_layout": OBS_LAYOUT,
        "obs_dim": TEACHER_DIM,
        "action_names": list(ACTION_NAMES),
        "action_mode": cfg.env.action_mode,
        "scene_version": SCENE_VERSION,
        "task_version": TASK_VERSION,
        "hidden": list(cfg.ppo.hidden),
        "activation": "elu",
        "command": command,
        **(extra or {}),
    }


# ---------------------------------------------------------------------------------------------
# Evaluation


class TeacherEpisodes:
    """One env and one controller, episodes by seed: what the serial evaluation runs, and what each Ray
    actor of a parallel one is (`evaluate_teacher(workers=N)`); the same seed gives the same episode on both.

    `act` maps a teacher observation to an action (a `TeacherPolicy.act`), or is the string ``"scripted"``
    for the scripted demonstrator.
    """

    def __init__(self, act, max_cycles: int = 3, env_kwargs: dict | None = None):
        from dexray.actors.envs.g1_demo import ScriptedDemonstrator
        from dexray.actors.envs.g1_placepick import G1PlacePickEnv

        kwargs = {**(env_kwargs or {}), "max_cycles": max_cycles, "rsi_path": None}
        kwargs["max_seconds"] = 30.0 * (max_cycles + 1)
        kwargs.pop("rsi_fraction", None)
        self.env = G1PlacePickEnv(**kwargs)
        self.act = act
        self.demo = ScriptedDemonstrator() if act == "scripted" else None

    def run(self, seed: int) -> tuple[dict, dict]:
        """One deterministic fresh-start episode: (the env's episode metrics, a row naming what happened)."""
        from dexray.actors.envs.g1_placepick import FAILURES

        obs, _ = self.env.reset(seed=seed)
        if self.demo is not None:
            self.demo.reset(self.env)
        while True:
            a = self.demo(self.env) if self.demo is not None else self.act(obs)
            obs, _, term, trunc, info = self.env.step(a)
            if term or trunc:
                break
        m = info["metrics"]
        failure = FAILURES[int(m["failure"]) - 1] if m["failure"] else None
        row = {"seed": seed, "objects": list(self.env.slots), "cycles": int(m["cycles"]), "failure": failure}
        return m, row


def evaluate_teacher(
    act,
    episodes: int = 4,
    max_cycles: int = 3,
    seed: int = 10_000,
    env_kwargs: dict | None = None,
    per_episode: bool = False,
    workers: int = 1,
) -> dict:
    """Deterministic episodes from fresh starts (seeds seed … seed + episodes − 1): cycle success,
    consecutive cycles, cycle time, and how many episodes failed for each reason.

    ``per_episode`` adds one row per episode (seed, its three objects, cycles, why it failed): what a
    failure analysis starts from. ``workers > 1`` spreads the episodes over that many Ray actors of the
    connected cluster (the embedded one if none is), with the same result as one process.
    """
    from dexray.cluster.progress import progress

    seeds = [seed + k for k in range(episodes)]
    with progress(episodes, "G1 teacher evaluation") as bar:
        if workers > 1:
            results = _evaluate_on_actors(act, seeds, max_cycles, env_kwargs, workers, bar)
        else:
            runner = TeacherEpisodes(act, max_cycles, env_kwargs)
            results = []
            for s in seeds:
                results.append(runner.run(s))
                bar.advance(1, cycles=int(sum(m["cycles"] for m, _ in results)))
    out = summarize_episodes([m for m, _ in results])
    if per_episode:
        out["per_episode"] = [row for _, row in results]
    return out


def _evaluate_on_actors(act, seeds, max_cycles, env_kwargs, workers: int, bar) -> list[tuple[dict, dict]]:
    """Hand each free actor the next seed; results come back in seed order whichever actor ran them."""
    import ray

    from dexray.cluster.runtime import Demand, check_fits, connect

    connect()
    workers = min(workers, len(seeds))
    check_fits([Demand("teacher evaluation worker", {"CPU": 1.0}, workers)])
    Remote = ray.remote(num_cpus=1)(TeacherEpisodes)
    actors = [Remote.remote(act, max_cycles, env_kwargs) for _ in range(workers)]
    todo, pending, done = list(seeds), {}, {}

    def submit(actor) -> None:
        s = todo.pop(0)
        pending[actor.run.remote(s)] = (actor, s)

    try:
        for a in actors:  # there are no more actors than seeds
            submit(a)
        while pending:
            [ref], _ = ray.wait(list(pending))
            a, s = pending.pop(ref)
            done[s] = ray.get(ref)
            bar.advance(1, cycles=int(sum(m["cycles"] for m, _ in done.values())))
            if todo:
                submit(a)
    finally:
        for a in actors:
            ray.kill(a)
    return [done[s] for s in seeds]


def summarize_episodes(rows: list[dict]) -> dict:
    """Cycle success = completed / attempted counted cycles over all episodes; NaN where undefined."""
    if not rows:
        return {"episodes": 0}
    cycles = np.array([r["cycles"] for r in rows])
    attempted = np.array([r["cycles_attempted"] for r in rows])
    times = [r["cycle_time_s"] for r in rows if np.isfinite(r["cycle_time_s"])]
    return {
        "episodes": len(rows),
        "cycle_success": float(cycles.sum() / attempted.sum()) if attempted.sum() else math.nan,
        "cycles": float(cycles.sum()),
        "cycles_attempted": float(attempted.sum()),
        "consecutive_cycles_mean": float(cycles.mean()),
        "consecutive_cycles_max": float(cycles.max()),
        "cycle_time_s": float(np.mean(times)) if times else math.nan,
        "bootstrap_failures": float(sum(r["bootstrap_failed"] for r in rows)),
        # the fresh start's first visit (walk, grasp, lift, turn) done: the counted cycles can begin
        "first_visit_success": float(np.mean([not r["bootstrap_failed"] for r in rows])),
        "episode_success": float(np.mean([not r["failed"] for r in rows])),
        "stage_reached_mean": float(np.mean([r.get("stage_reached", math.nan) for r in rows])),
        "failures": failure_counts(rows),
    }


def failure_counts(rows: list[dict]) -> dict[str, int]:
    """How many episodes ended by each of `FAILURES` (rows without a failure code count as none)."""
    from dexray.actors.envs.g1_placepick import FAILURES

    codes = [int(r.get("failure", 0)) for r in rows]
    return {name: codes.count(i + 1) for i, name in enumerate(FAILURES)}


# ---------------------------------------------------------------------------------------------
# Training


def _episode_rows(episodes: dict[str, np.ndarray]) -> list[dict]:
    n = len(episodes.get("return", []))
    return [
        {k: float(episodes[k][i]) for k in ("return", "length", *EPISODE_KEYS) if k in episodes}
        for i in range(n)
    ]


def _window_stats(window: list[dict]) -> dict[str, float]:
    if not window:
        return {}
    cycles = sum(r.get("cycles", 0.0) for r in window)
    attempted = sum(r.get("cycles_attempted", 0.0) for r in window)
    times = [r["cycle_time_s"] for r in window if np.isfinite(r.get("cycle_time_s", math.nan))]
    out = {
        "episode/return_mean": float(np.mean([r["return"] for r in window])),
        "episode/length_mean": float(np.mean([r["length"] for r in window])),
        "episode/cycles_mean": float(np.mean([r.get("cycles", 0.0) for r in window])),
        "episode/stage_reached_mean": float(np.mean([r.get("stage_reached", 0.0) for r in window])),
        "episode/failed": float(np.mean([r.get("failed", 0.0) for r in window])),
    }
    out["episode/cycle_success"] = cycles / attempted if attempted else 0.0
    if times:
        out["episode/cycle_time_s"] = float(np.mean(times))
    return out


def train_teacher(
    cfg: TeacherTrainConfig,
    run_root: str = "runs",
    resume: str | None = None,
    address: str | None = None,
    max_seconds: float | None = None,
    command: str | None = None,
):
    """Train the privileged teacher; returns (run directory, policy path, final evaluation).

    The loop is the shared on-policy driver (`cluster.onpolicy.train_onpolicy`); this adds what the
    teacher needs through its hooks: episode-window success rates in every row, checkpoints every
    `checkpoint_every` iterations, an env-step budget, and (with `init_bc`) a behaviour-cloned start
    plus an optional decaying BC term (`cluster.g1_bc`).
    """
    import torch

    from dexray.actors.envs.g1_obs import ACTION_DIM, OBS_LAYOUT, TEACHER_DIM
    from dexray.actors.envs.g1_placepick import ENV_ID
    from dexray.cluster.config import save_config
    from dexray.cluster.metrics import MetricsLogger
    from dexray.cluster.onpolicy import OnPolicyConfig, train_onpolicy
    from dexray.cluster.progress import progress
    from dexray.cluster.rundir import RunDir, resume_run, save_checkpoint
    from dexray.cluster.runtime import connect
    from dexray.learners.ppo import PPO

    command = command or current_command()
    env_kwargs = cfg.env.checked_env_kwargs()
    torch.set_num_threads(1)
    state = None
    if resume:
        run, state = resume_run(resume)
        if state.get("obs_layout") != OBS_LAYOUT or state.get("obs_dim") != TEACHER_DIM:
            raise UserError(
                f"{resume}: its checkpoint is for observation layout {state.get('obs_layout')!r} "
                f"({state.get('obs_dim')} inputs), this env is {OBS_LAYOUT!r} ({TEACHER_DIM})"
            )
    else:
        run = RunDir.create("g1", cfg.name, root=run_root)
    ppo = PPO(TEACHER_DIM, ACTION_DIM, cfg.ppo, seed=cfg.seed)
    bc_aux = None
    if cfg.init_bc:
        from dexray.cluster.g1_bc import BCAuxLoss, load_bc_init

        init = load_bc_init(cfg.init_bc, cfg.ppo.hidden)
        if state is None:  # a resumed run has its own (fine-tuned) weights
            ppo.policy.actor.load_state_dict(init["actor"])
            ppo.policy.critic.load_state_dict(init["critic"])
        if cfg.bc_coef > 0:
            bc_aux = BCAuxLoss(cfg.bc_data or init["dataset"], cfg.bc_coef, cfg.bc_decay_iterations, cfg.seed)
    save_config(cfg, run.config_path)
    connect(address)
    progress_state = {"env_steps": 0, "iteration": 0, "window": []}
    if state is not None:
        ppo.load_state_dict(state["learner"])
        progress_state.update(
            env_steps=int(state["env_steps"]), iteration=int(state["iteration"]), window=list(state["window"])
        )
    start_iteration = progress_state["iteration"]

    def checkpoint() -> None:
        save_checkpoint(
            run,
            progress_state["env_steps"],
            {
                "learner": ppo.state_dict(),
                **progress_state,
                "obs_layout": OBS_LAYOUT,
                "obs_dim": TEACHER_DIM,
            },
        )

    def extend_row(batch, row: dict) -> None:
        window = (progress_state["window"] + _episode_rows(batch.episodes))[-cfg.episode_window :]
        progress_state["window"] = window
        row["iteration"] = progress_state["iteration"] + 1
        row["train/reward_mean"] = float(batch.rewards.mean())
        row["train/std"] = float(ppo.policy.log_std.detach().exp().mean())
        row.update(_window_stats(window))

    driver = OnPolicyConfig(
        num_workers=cfg.num_workers,
        envs_per_worker=cfg.envs_per_worker,
        steps_per_iteration=cfg.steps_per_iteration,
        iterations=10**12,  # the env-step budget ends the run
        worker_cpus=cfg.worker_cpus,
        seed=cfg.seed,
        ppo=cfg.ppo,
    )
    with (
        MetricsLogger(run) as logger,
        progress(cfg.total_env_steps, "G1 teacher PPO", start=progress_state["env_steps"]) as bar,
    ):

        def on_iteration(it: int, row: dict) -> None:
            bar.advance(
                row["env_steps"] - progress_state["env_steps"],
                success=row.get("episode/cycle_success", float("nan")),
                ret=row.get("episode/return_mean", float("nan")),
            )
            progress_state["env_steps"], progress_state["iteration"] = row["env_steps"], it + 1
            if (it + 1) % cfg.checkpoint_every == 0:
                checkpoint()

        train_onpolicy(
            driver,
            ENV_ID,
            env_kwargs,
            logger=logger,
            on_iteration=on_iteration,
            ppo=ppo,
            start_iteration=start_iteration,
            start_env_steps=progress_state["env_steps"],
            max_seconds=max_seconds,
            max_env_steps=cfg.total_env_steps,
            worker_seed=cfg.seed + 7919 * start_iteration,  # a resumed run does not replay its first episodes
            extend_row=extend_row,
            aux_loss=(lambda it: bc_aux.at(it - start_iteration)) if bc_aux is not None else None,
        )
    checkpoint()
    env_steps, iteration = progress_state["env_steps"], progress_state["iteration"]
    policy = TeacherPolicy.from_actor_state(
        {k: v.detach().numpy() for k, v in ppo.policy.state_dict().items()},
        _policy_meta(
            cfg, command, {"env_steps": env_steps, "iterations": iteration, "init_bc": cfg.init_bc or None}
        ),
    )
    final = {}
    if cfg.eval_episodes > 0:
        kwargs = {k: v for k, v in env_kwargs.items() if k not in ("rsi_path", "rsi_fraction")}
        final = evaluate_teacher(policy.act, cfg.eval_episodes, cfg.env.max_cycles, env_kwargs=kwargs)
    policy.meta["eval"] = final
    path = policy.save(run.path / "teacher.npz")
    write_report(run, cfg, env_steps, iteration, final, command)
    return run, path, final


def write_report(
    run, cfg: TeacherTrainConfig, env_steps: int, iterations: int, final: dict, command: str
) -> None:
    from dexray.cluster.metrics import read_metrics_csv
    from dexray.cluster.plots import plot_learning_curves
    from dexray.cluster.rundir import atomic_write_text

    keys = [
        "episode/cycle_success",
        "episode/cycles_mean",
        "episode/stage_reached_mean",
        "episode/return_mean",
    ]
    try:
        cols = read_metrics_csv(run.metrics_csv)
    except (OSError, UserError):
        cols = {}
    keys = [k for k in keys if k in cols and np.isfinite(cols[k]).any()]
    if keys:
        plot_learning_curves(run.metrics_csv, run.plots_dir / "learning_curves.png", keys, x="step")
    lines = [
        f"# G1 teacher {cfg.name}",
        "",
        f"- env steps: {env_steps}, PPO iterations: {iterations}, "
        f"workers: {cfg.num_workers} × {cfg.envs_per_worker} envs",
        f"- RSI: {cfg.env.demos or 'off'}; actions: {cfg.env.action_mode}; "
        f"objects: {', '.join(cfg.env.objects)}",
        f"- policy: `{run.path / 'teacher.npz'}` (command: `{command}`)",
        "",
        "| evaluation (deterministic, fresh starts) | value |",
        "|---|---|",
        *[f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |" for k, v in final.items()],
    ]
    atomic_write_text(run.report_path, "\n".join(lines) + "\n")


# ---------------------------------------------------------------------------------------------
# Benchmark


def bench_g1(seconds: float = 5.0, policy: str | None = None, episodes: int = 4, max_cycles: int = 3) -> dict:
    """Env steps/s of the teacher env per core against plain mj_step of the same model, in one run,
    plus cycle metrics of `policy` (a teacher file) and of the scripted demonstrator.

    Rates are per CPU second of this process (what a core delivers on a shared machine); wall-clock
    rates are reported beside them.
    """
    import mujoco

    from dexray.actors.envs.g1_placepick import G1PlacePickEnv

    env = G1PlacePickEnv()
    env.reset(seed=0)
    m, d = env.model, env.data
    hold = np.zeros(env.action_space.shape, dtype=np.float32)

    def timed(fn) -> tuple[int, float, float]:
        n, wall0, cpu0 = 0, time.perf_counter(), time.process_time()
        while time.process_time() - cpu0 < seconds:
            n += fn()
        return n, time.perf_counter() - wall0, time.process_time() - cpu0

    def plain() -> int:
        mujoco.mj_step(m, d, nstep=100)
        return 100

    def env_steps() -> int:
        for _ in range(10):
            _, _, term, trunc, _ = env.step(hold)
            if term or trunc:
                env.reset()
        return 10

    n_plain, wall_plain, cpu_plain = timed(plain)
    env.reset(seed=1)
    n_env, wall_env, cpu_env = timed(env_steps)
    physics_per_env_step = env.n_control * env.n_sub
    result = {
        "mj_step_per_s": n_plain / cpu_plain,
        "env_steps_per_s": n_env / cpu_env,
        "mj_step_per_wall_s": n_plain / wall_plain,
        "env_steps_per_wall_s": n_env / wall_env,
        "physics_steps_per_env_step": physics_per_env_step,
        "env_physics_steps_per_s": n_env * physics_per_env_step / cpu_env,
        "env_overhead_vs_mj_step": (n_plain / cpu_plain) / (n_env * physics_per_env_step / cpu_env),
        "policy_dt_s": env.cfg.policy_dt,
    }
    demo = evaluate_teacher("scripted", episodes, max_cycles)
    result.update({f"demonstrator_{k}": v for k, v in demo.items()})
    teacher = evaluate_teacher(TeacherPolicy.load(policy).act, episodes, max_cycles) if policy else {}
    result["teacher_policy"] = policy
    result["teacher_cycle_success"] = teacher.get("cycle_success")
    result["consecutive_cycles"] = teacher.get("consecutive_cycles_max")
    result["cycle_time_s"] = teacher.get("cycle_time_s")
    return result
