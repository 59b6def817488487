"""The G1 vision student (VIRAL stage 2): DAgger + BC distillation of the teacher on rendering workers.

`train_student` is what `dexray g1 student train --teacher PATH` runs. K rollout workers
(`actors.student_rollout`, Ray actors of `worker_cpus` each, so two fit the embedded two-core cluster
beside the driver) each host N `G1VisionEnv`s; a fraction α of all envs is driven by the teacher, the rest
by the student (`mixture_roles`: whole workers where α·K is an integer, so α = 0.5 on two workers is one
teacher-driven and one student-driven worker; on one worker, half of its envs). The teacher labels every
step. The learner (`learners.dagger.DAggerBC`) runs in the driver: per collection of T steps × K·N envs it
aggregates the batch and takes `dagger.updates_per_batch` Adam steps on windows drawn from all the data
so far. Collection k + 1 is launched with the weights before update k, so sampling and learning overlap
(the student acting is one collection behind; DAgger is off-policy, the aggregate holds older policies'
data anyway).

With ``student.aux`` the learner also regresses the privileged task state (object, table, target and
palm positions, the stage) from the student's history feature, labelled by the simulator on every step
(`learners.dagger`); ``init_student`` starts the network from an earlier student file, so a student can
be distilled on with a new teacher or loss without starting over.

Every row of metrics.csv (x: env samples) has the loss (also split by who drove), the dataset size, and
the cycle success, cycles and stage reached of the last `episode_window` finished student-driven and
teacher-driven episodes. Checkpoints every `checkpoint_every` collections hold the learner, the aggregated
dataset and these windows, so `--resume RUN_DIR` continues where it stopped. At the end: the student
file `student.npz` (`learners.student_nets.save_student`), plots, report.md, and optionally a
deterministic evaluation (`evaluate_student`, also `dexray g1 student eval`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dexray.cluster.errors import UserError
from dexray.cluster.g1 import G1EnvConfig
from dexray.learners.dagger import DAggerConfig
from dexray.learners.student_nets import StudentNetConfig


def _student_env() -> G1EnvConfig:
    return G1EnvConfig(max_cycles=3, max_seconds=90.0)


@dataclass
class StudentTrainConfig:
    name: str = "student"
    teacher: str = ""  # teacher.npz (`dexray g1 teacher train|bc`); set by --teacher
    init_student: str = ""  # a student.npz of the same network to start from (a new teacher or loss)
    alpha: float = 0.5  # fraction of envs the teacher drives (1: pure BC)
    num_workers: int = 2
    envs_per_worker: int = 2
    steps_per_collection: int = 32  # T per env between updates
    total_env_steps: int = 20_000
    worker_cpus: float = 0.5
    teacher_noise: float = 0.0  # Gaussian noise on the teacher-driven envs' executed actions (DART)
    dr: str = "full"  # visual DR of training: full, off, rig or without:<category>[,...] (g1_visual_dr)
    vision: dict[str, Any] = field(default_factory=dict)  # other G1VisionEnv VisionConfig fields
    env: G1EnvConfig = field(default_factory=_student_env)
    student: StudentNetConfig = field(default_factory=StudentNetConfig)
    dagger: DAggerConfig = field(default_factory=DAggerConfig)
    checkpoint_every: int = 25  # collections (a checkpoint holds the aggregated dataset: ~0.3 GB at 64 px)
    checkpoint_dataset: bool = True  # keep the aggregated dataset in checkpoints (exact resume)
    episode_window: int = 20  # finished episodes behind the logged success rates, per driver
    eval_episodes: int = 0  # deterministic episodes at the end (or: `dexray g1 student eval`)
    seed: int = 0

    def validate(self) -> None:
        from dexray.actors.student_rollout import mixture_roles

        if not self.teacher:
            raise UserError("no teacher given: pass --teacher PATH (a teacher.npz)")
        if self.num_workers < 1 or self.envs_per_worker < 1 or self.steps_per_collection < 1:
            raise UserError("num_workers, envs_per_worker and steps_per_collection must be at least 1")
        if self.worker_cpus <= 0 or self.checkpoint_every < 1 or self.episode_window < 1:
            raise UserError("worker_cpus must be > 0, checkpoint_every and episode_window at least 1")
        mixture_roles(self.alpha, self.num_workers, self.envs_per_worker)
        vision_config(self.dr, self.student.image_size, self.vision)
        self.student.validate()
        dagger = self.dagger.resolved(self.student)
        dagger.validate()
        if self.steps_per_collection < dagger.seq_len:
            raise UserError(
                f"steps_per_collection ({self.steps_per_collection}) must be at least the training window "
                f"dagger.seq_len ({dagger.seq_len})"
            )


# ---------------------------------------------------------------------------------------------
# The vision env's look


def vision_config(dr: str, image_size: int, extra: dict | None = None):
    """The `G1VisionEnv` VisionConfig of a DR look at the student's frame size.

    ``dr`` is a `VisualDRConfig.from_dict` preset: "full", "off", "rig" (the held-out rig look) or
    "without:<category>[,<category>]" (the ablations); ``extra`` other VisionConfig fields (latency).
    """
    from dexray.actors.envs.g1_vision import VisionConfig

    extra = dict(extra or {})
    for key in ("image_size", "dr"):
        if key in extra:
            raise UserError(f"vision.{key} is set by {'student.image_size' if key == 'image_size' else 'dr'}")
    return VisionConfig.from_any({**extra, "image_size": int(image_size), "dr": dr})


# ---------------------------------------------------------------------------------------------
# Evaluation


def evaluate_student(
    policy,
    episodes: int = 4,
    max_cycles: int = 3,
    seed: int = 10_000,
    vision=None,
    env_kwargs: dict | None = None,
    bar=None,
    max_seconds: float | None = None,
) -> dict:
    """Deterministic episodes of a `StudentPolicy` from fresh starts (`g1.summarize_episodes` metrics);
    an episode lasts at most ``max_seconds`` (default 30 s per cycle plus 30 s, as the teacher's eval)."""
    import torch

    from dexray.actors.envs.g1_vision import G1VisionEnv
    from dexray.cluster.g1 import summarize_episodes

    limit = 30.0 * (max_cycles + 1) if max_seconds is None else max_seconds
    kwargs = {**(env_kwargs or {}), "max_cycles": max_cycles, "max_seconds": limit}
    kwargs.pop("rsi_path", None)
    kwargs.pop("rsi_fraction", None)
    env = G1VisionEnv(vision=vision, **kwargs)
    policy.eval()
    rows = []
    try:
        for k in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            state = policy.initial_state(1)
            while True:
                with torch.no_grad():
                    a, state = policy.step(obs["rgb"][None], obs["proprio"][None], state)
                obs, _, term, trunc, info = env.step(a[0].numpy())
                if term or trunc:
                    rows.append(info["metrics"])
                    break
            if bar is not None:
                bar.advance(1)
    finally:
        env.close()
    return summarize_episodes(rows)


# ---------------------------------------------------------------------------------------------
# Training


def _window_stats(window: list[dict], prefix: str) -> dict[str, float]:
    if not window:
        return {}
    cycles = sum(r.get("cycles", 0.0) for r in window)
    attempted = sum(r.get("cycles_attempted", 0.0) for r in window)
    out = {
        "cycle_success": cycles / attempted if attempted else 0.0,
        "cycles_mean": float(np.mean([r.get("cycles", 0.0) for r in window])),
        "stage_reached_mean": float(np.mean([r.get("stage_reached", 0.0) for r in window])),
        "length_mean": float(np.mean([r["length"] for r in window])),
        "failed": float(np.mean([r.get("failed", 0.0) for r in window])),
        "episodes": float(len(window)),
    }
    return {f"episode/{prefix}_{k}": v for k, v in out.items()}


def _episode_rows(episodes: dict[str, np.ndarray]) -> list[dict]:
    n = len(episodes.get("length", []))
    return [{k: float(v[i]) for k, v in episodes.items()} for i in range(n)]


def _progress_ok(state: dict, cfg: StudentTrainConfig) -> None:
    from dexray.actors.envs.g1_obs import ACTION_DIM, OBS_LAYOUT, PROPRIO_DIM

    if state.get("obs_layout") != OBS_LAYOUT or state.get("proprio_dim") != PROPRIO_DIM:
        raise UserError(
            f"its checkpoint is for observation layout {state.get('obs_layout')!r} "
            f"({state.get('proprio_dim')} proprio entries), this env is {OBS_LAYOUT!r} ({PROPRIO_DIM})"
        )
    if state.get("action_dim") != ACTION_DIM:
        raise UserError(
            f"its checkpoint outputs {state.get('action_dim')} actions, this env takes {ACTION_DIM}"
        )


def train_student(
    cfg: StudentTrainConfig,
    run_root: str = "runs",
    resume: str | None = None,
    address: str | None = None,
    max_seconds: float | None = None,
    command: str | None = None,
):
    """Distil the teacher into the student; returns (run directory, student path, final evaluation)."""
    import ray
    import torch

    from dexray.actors.envs.g1_obs import ACTION_DIM, OBS_LAYOUT, PROPRIO_DIM
    from dexray.actors.student_rollout import concat_student_batches, mixture_roles, remote_student_worker
    from dexray.cluster.config import save_config
    from dexray.cluster.g1 import TeacherPolicy, current_command
    from dexray.cluster.metrics import MetricsLogger
    from dexray.cluster.progress import progress
    from dexray.cluster.rundir import RunDir, resume_run, save_checkpoint
    from dexray.cluster.runtime import Demand, check_fits, connect
    from dexray.cluster.stopping import StopRequest
    from dexray.learners.dagger import DAggerBC

    command = command or current_command()
    cfg.validate()
    teacher = TeacherPolicy.load(cfg.teacher)  # a missing or mismatched file is one line here
    env_kwargs = cfg.env.checked_env_kwargs()
    vision = vision_config(cfg.dr, cfg.student.image_size, cfg.vision)
    torch.set_num_threads(1)
    learner = DAggerBC(cfg.student, cfg.dagger, seed=cfg.seed)
    if cfg.init_student and not resume:  # a bad file is one line before a run directory exists
        from dexray.learners.student_nets import init_from_student

        init_from_student(learner.policy, cfg.init_student)
    state = None
    if resume:
        run, state = resume_run(resume)
        try:
            _progress_ok(state, cfg)
        except UserError as e:
            raise UserError(f"{resume}: {e}") from None
    else:
        run = RunDir.create("g1-student", cfg.name, root=run_root)
    prog = {"env_steps": 0, "collections": 0, "student_window": [], "teacher_window": []}
    if state is not None:
        learner.load_state_dict(state["learner"])
        prog.update({k: state["progress"][k] for k in prog})
    save_config(cfg, run.config_path)

    connect(address)
    check_fits([Demand("student rollout worker", {"CPU": cfg.worker_cpus}, cfg.num_workers)])
    roles = mixture_roles(cfg.alpha, cfg.num_workers, cfg.envs_per_worker)
    teacher_ref = ray.put(teacher)
    cls = remote_student_worker(num_cpus=cfg.worker_cpus)
    worker_seed = cfg.seed + 7919 * prog["collections"]  # a resumed run does not replay its first episodes
    workers = [
        cls.options(scheduling_strategy="SPREAD").remote(
            roles[i],
            None,  # the teacher follows with every launch (small constructor arguments for restarts)
            learner.policy.cfg,  # a pretrained encoder's architecture filled in
            vision,
            env_kwargs,
            seed=worker_seed,
            worker_index=i,
            teacher_noise=cfg.teacher_noise,
        )
        for i in range(cfg.num_workers)
    ]
    per_collection = cfg.num_workers * cfg.envs_per_worker * cfg.steps_per_collection

    def checkpoint() -> None:
        save_checkpoint(
            run,
            prog["env_steps"],
            {
                "learner": learner.state_dict(include_dataset=cfg.checkpoint_dataset),
                "progress": dict(prog),
                "obs_layout": OBS_LAYOUT,
                "proprio_dim": PROPRIO_DIM,
                "action_dim": ACTION_DIM,
            },
            keep=2,
        )

    def launch() -> list:
        weights = ray.put(learner.get_weights())
        refs = []
        for w in workers:
            w.set_teacher.remote(teacher_ref)
            w.set_weights.remote(weights, learner.updates)
            refs.append(w.sample.remote(cfg.steps_per_collection))
        return refs

    start = time.monotonic()

    def more() -> bool:
        over_time = max_seconds is not None and time.monotonic() - start > max_seconds
        return prog["env_steps"] < cfg.total_env_steps and not over_time and not stop.requested

    with (
        StopRequest() as stop,
        MetricsLogger(run) as logger,
        progress(cfg.total_env_steps, "G1 student DAgger+BC", start=prog["env_steps"]) as bar,
    ):
        try:
            refs, empty_rounds = (launch() if more() else []), 0
            while refs:
                t0 = time.monotonic()
                batches, error = [], None
                for ref in refs:
                    try:
                        batches.append(ray.get(ref))
                    except ray.exceptions.RayActorError as e:
                        error = e  # restarted by Ray; it gets the weights again with the next launch
                collect_s = time.monotonic() - t0
                prog["env_steps"] += sum(b.env_steps for b in batches)
                empty_rounds = 0 if batches else empty_rounds + 1
                if empty_rounds >= 3:  # every worker keeps dying (e.g. its env cannot be built): stop
                    raise RuntimeError("no rollout worker returned a batch in 3 rounds in a row") from error
                refs = launch() if more() else []  # the next collection runs during this update
                if not batches:
                    continue
                batch = concat_student_batches(batches)
                t1 = time.monotonic()
                lag = learner.updates - batch.policy_version
                stats = learner.update(batch)
                prog["collections"] += 1
                for ep in _episode_rows(batch.episodes):
                    key = "student_window" if ep.get("student_driven", 0.0) > 0.5 else "teacher_window"
                    prog[key] = (prog[key] + [ep])[-cfg.episode_window :]
                row = {
                    "collection": prog["collections"],
                    **{f"train/{k}": v for k, v in stats.items()},
                    "train/student_driven_steps": float(batch.student_driven.mean()),
                    "train/policy_lag_updates": float(lag),
                    "time/wait_s": collect_s,
                    "time/update_s": time.monotonic() - t1,
                    "time/env_steps_per_s": batch.env_steps / max(time.monotonic() - t0, 1e-9),
                    **_window_stats(prog["student_window"], "student"),
                    **_window_stats(prog["teacher_window"], "teacher"),
                }
                logger.log(prog["env_steps"], **row)
                bar.advance(
                    batch.env_steps,
                    loss=stats.get("loss", math.nan),
                    student_success=row.get("episode/student_cycle_success", math.nan),
                )
                if prog["collections"] % cfg.checkpoint_every == 0:
                    checkpoint()
        finally:
            for w in workers:
                ray.kill(w)
    checkpoint()
    final = {}
    if cfg.eval_episodes > 0:
        with progress(cfg.eval_episodes, "G1 student evaluation") as ebar:
            final = evaluate_student(
                learner.policy,
                cfg.eval_episodes,
                cfg.env.max_cycles,
                vision=vision,
                env_kwargs=env_kwargs,
                bar=ebar,
            )
    path = save_student_file(run, cfg, learner, prog, command, final)
    write_report(run, cfg, prog, final, command, per_collection)
    return run, path, final


def save_student_file(run, cfg: StudentTrainConfig, learner, prog: dict, command: str, final: dict) -> Path:
    from dexray.learners.student_nets import save_student

    meta = {
        "command": command,
        "teacher": str(Path(cfg.teacher).expanduser().resolve()),
        "init_student": cfg.init_student or None,
        "env_steps": int(prog["env_steps"]),
        "collections": int(prog["collections"]),
        "alpha": cfg.alpha,
        "dr": cfg.dr,
        "eval": final,
    }
    return save_student(run.path / "student.npz", learner.policy, meta)


def write_report(
    run, cfg: StudentTrainConfig, prog: dict, final: dict, command: str, per_collection: int
) -> None:
    from dexray.actors.student_rollout import mixture_roles
    from dexray.cluster.metrics import read_metrics_csv
    from dexray.cluster.plots import plot_learning_curves
    from dexray.cluster.rundir import atomic_write_text

    try:
        cols = read_metrics_csv(run.metrics_csv)
    except (OSError, UserError):
        cols = {}
    curves = [
        "train/loss",
        "train/loss_teacher_driven",
        "train/loss_student_driven",
        "episode/student_cycle_success",
        "episode/student_stage_reached_mean",
        "episode/teacher_cycle_success",
    ]
    curves = [k for k in curves if k in cols and np.isfinite(cols[k]).any()]
    if curves:
        plot_learning_curves(run.metrics_csv, run.plots_dir / "learning_curves.png", curves, x="step")

    def last(key: str) -> str:
        values = cols.get(key, np.zeros(0))
        values = values[np.isfinite(values)]
        return f"{values[-1]:.4g}" if len(values) else "–"

    roles = mixture_roles(cfg.alpha, cfg.num_workers, cfg.envs_per_worker)
    drivers = "; ".join(f"worker {i}: {', '.join(r)}" for i, r in enumerate(roles))
    s = cfg.student
    lines = [
        f"# G1 student {cfg.name}",
        "",
        f"- teacher: `{cfg.teacher}`; α = {cfg.alpha} (env drivers: {drivers})",
        f"- env samples: {prog['env_steps']} in {prog['collections']} collections of {per_collection} "
        f"({cfg.num_workers} workers × {cfg.envs_per_worker} envs × {cfg.steps_per_collection} steps)",
        f"- student: encoder {s.encoder}, history {s.history} (K = {s.history_len}), {s.image_size}px; "
        f"visual DR: {cfg.dr}",
        f"- student file: `{run.path / 'student.npz'}` (command: `{command}`)",
        "- curves: `plots/learning_curves.png` (x: env samples)",
        "",
        "| last logged | value |",
        "|---|---|",
        f"| loss (MSE to the teacher's action) | {last('train/loss')} |",
        f"| loss on teacher-driven / student-driven steps | {last('train/loss_teacher_driven')} / "
        f"{last('train/loss_student_driven')} |",
        f"| student-driven cycle success (last {cfg.episode_window} episodes) | "
        f"{last('episode/student_cycle_success')} |",
        f"| teacher-driven cycle success (last {cfg.episode_window} episodes) | "
        f"{last('episode/teacher_cycle_success')} |",
        f"| aggregated dataset (env steps) | {last('train/dataset_steps')} |",
    ]
    if final:
        lines += [
            "",
            f"| evaluation (deterministic, fresh starts, DR {cfg.dr}) | value |",
            "|---|---|",
            *[f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |" for k, v in final.items()],
        ]
    atomic_write_text(run.report_path, "\n".join(lines) + "\n")
