"""The HandelBot piano pipeline (digest 001): Stage 0 in simulation, then the rig stages and the evaluation.

One run directory per song, ``runs/piano/<date-time>-<song>/``:

    config.yaml, metrics.csv, tb/, checkpoints/, plots/, recordings/, report.md   (RunDir's layout)
    stage0/trajectory_sim.npz   τ_sim: the single best-F1 deterministic rollout (servo targets per step)
    stage0/policy_best.pt       π_sim: the PPO policy that produced it
    stage1/…, stage2/…, eval/…  from ``dexray piano refine / resrl / eval`` (cluster/piano_stages.py)

Stage 0 (``train``): PPO on rollout workers of the cluster (``cluster/onpolicy.py``), the reward, observation
and delta-joint actions of ``dexray/Piano-v0``. Every ``eval_every`` iterations the driver plays the song once
with the deterministic policy (the Gaussian's mean) and keeps the rollout with the best F1 ever seen, with the
policy that played it. ``--resume`` continues from the newest checkpoint (learner, counters, best rollout).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexray.actors.hardware.piano_physics import PianoGap
from dexray.actors.hardware.piano_rig import RigConfig
from dexray.cluster.errors import UserError
from dexray.cluster.onpolicy import OnPolicyConfig
from dexray.learners.piano_refinement import RefinementConfig
from dexray.learners.piano_residual import ResidualConfig
from dexray.learners.ppo import PPOConfig
from dexray.learners.td3 import TD3Config

PIANO_ENV_ID = "dexray.actors.envs.piano:dexray/Piano-v0"


@dataclass
class PianoEnvConfig:
    """The Piano-v0 options Stage 0 trains with (the env's own defaults where not listed)."""

    lookahead: int = 10
    action_fingers: str = "index,middle,ring"  # the three fingers the public code plays with
    key_shaping: str = "tolerance"
    key_on: float = 0.7
    coef_finger: float = 1.0
    coef_energy: float = 5e-3
    fingering_bounds: float = 0.01
    fingering_margin: float = 0.1

    def kwargs(self, song: str, train: bool = False) -> dict:
        out = {"song": song, **vars(self)}
        if train:
            out["stagger_start"] = True
        return out


def _default_onpolicy() -> OnPolicyConfig:
    return OnPolicyConfig(
        num_workers=2,
        envs_per_worker=16,
        steps_per_iteration=32,
        iterations=300,
        worker_cpus=1.0,
        ppo=PPOConfig(
            hidden=[256, 256, 256],
            lr=3e-4,
            schedule="fixed",
            clip_param=0.2,
            clip_value_loss=False,
            value_loss_coef=0.5,
            entropy_coef=0.0,
            gamma=0.8,  # the public code's γ and GAE λ
            lam=0.9,
            epochs=5,
            mini_batches=4,
            max_grad_norm=0.5,
            init_std=0.3,
        ),
    )


@dataclass
class RigSection:
    """The simulated rig every rig stage of a run uses (one gap per run, so methods compare fairly)."""

    gap: PianoGap = field(default_factory=PianoGap)
    rig: RigConfig = field(default_factory=RigConfig)
    budget_steps: int = 18_000  # 30 min at 10 Hz, for stages 1 and 2 together
    record: bool = True  # every rig stage writes its bus traffic to recordings/<stage>.mcap
    eval_episodes: int = 5


@dataclass
class ResRLConfig:
    """Stage 2: residual TD3 on the rig (public-code values where they fit a CPU; see the report)."""

    residual: ResidualConfig = field(default_factory=ResidualConfig)
    td3: TD3Config = field(
        default_factory=lambda: TD3Config(
            actor_hidden=[256, 256],
            critic_hidden=[256, 256],
            lr=3e-4,
            gamma=0.8,
            tau=0.005,
            batch_size=256,
            buffer_size=100_000,
            policy_noise=0.1,
            noise_clip=0.3,
            policy_delay=2,
            exploration_noise=0.0,
            layer_norm=True,
        )
    )
    utd: float = 1.0  # gradient updates per rig step
    learning_starts: int = 480  # transitions before updates start (the actor acts as zero until then)
    transition_batch: int = 32  # transitions per message from the rig actor to the learner
    eval_every: int = 10  # training episodes between deterministic evaluation episodes (in the budget)
    learner_cpus: float = 1.0
    seed: int = 8


@dataclass
class PianoConfig:
    song: str = "twinkle"
    name: str = ""  # run name (default: the song)
    env: PianoEnvConfig = field(default_factory=PianoEnvConfig)
    train: OnPolicyConfig = field(default_factory=_default_onpolicy)
    eval_every: int = 5  # iterations between deterministic evaluation rollouts
    checkpoint_every: int = 20  # iterations between checkpoints
    small_init: bool = True  # actor's last layer ×0.01: the initial policy holds still instead of drifting
    init_std_lateral: float = (
        0.1  # initial exploration std of the lateral joints (normalised; the wrist aims)
    )
    rig: RigSection = field(default_factory=RigSection)
    refine: RefinementConfig = field(default_factory=RefinementConfig)
    resrl: ResRLConfig = field(default_factory=ResRLConfig)


def song_id(song: str) -> str:
    from dexray.assets.piano.songs import get_song

    return get_song(song).name


# ----------------------------------------------------------------------------------------------- π_sim files


def _policy(obs_dim: int, act_dim: int, hidden: list[int]):
    from dexray.learners.networks import GaussianActorCritic

    return GaussianActorCritic(obs_dim, act_dim, hidden)


def save_sim_policy(path: Path, ppo, env_kwargs: dict, meta: dict) -> None:
    import torch

    from dexray.cluster.rundir import atomic_path

    net = ppo.policy
    blob = {
        "state_dict": {k: v.detach().clone() for k, v in net.state_dict().items()},
        "obs_dim": int(net.actor[0].in_features),
        "act_dim": int(net.actor[-1].out_features),
        "hidden": [int(m.out_features) for m in list(net.actor)[:-1] if hasattr(m, "out_features")],
        "env_kwargs": {k: v for k, v in env_kwargs.items() if k != "stagger_start"},
        "meta": meta,
    }
    with atomic_path(path) as tmp:
        torch.save(blob, tmp)


def load_sim_policy(path: str | Path):
    """(act_fn(obs) -> normalised action, env kwargs, meta) of a saved π_sim; the mean of the Gaussian."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise UserError(f"no Stage-0 policy at {path} (run `dexray piano train` first)")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        net = _policy(blob["obs_dim"], blob["act_dim"], blob["hidden"])
        net.load_state_dict(blob["state_dict"])
    except Exception as exc:
        raise UserError(f"{path} is not a piano Stage-0 policy ({type(exc).__name__}: {exc})") from None
    net.eval()

    @torch.no_grad()
    def act(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(1, -1)
        return net.actor(x).numpy()[0]

    return act, blob["env_kwargs"], blob["meta"]


def save_trajectory(path: Path, rollout: dict) -> None:
    from dexray.cluster.rundir import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **{k: np.asarray(v) for k, v in rollout.items()})


def load_trajectory(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"no trajectory at {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise UserError(f"{path} is not a trajectory file ({exc})") from None
    if "fingers" not in out or out["fingers"].ndim != 2 or out["fingers"].shape[1] != 30:
        raise UserError(f"{path} holds no (T, 30) finger trajectory")
    return out


# ------------------------------------------------------------------------------------- deterministic rollout


def deterministic_rollout(act_fn, env) -> dict:
    """Play the song once with the policy's mean; returns the servo targets, activations and metrics."""
    obs, _ = env.reset(seed=0)
    scale = env.cfg["action_scale"]
    fingers, wrist, done = [], [], False
    while not done:
        a = np.clip(np.asarray(act_fn(obs), dtype=float), -1, 1) * scale
        wrist.append(env._batch.wrist_target(env.t).copy())
        obs, _, term, trunc, info = env.step(a)
        fingers.append(env.data.ctrl[env.scene.finger_ctrl].copy())
        done = term or trunc
    m = info["metrics"]
    return {
        "fingers": np.array(fingers),
        "wrist": np.array(wrist),
        "pressed": env.activation_history,
        "goal": env.goal,
        **{k: float(m[k]) for k in m},
    }


def _torch_act(ppo):
    import torch

    @torch.no_grad()
    def act(obs):
        return ppo.policy.actor(torch.as_tensor(np.asarray(obs, np.float32)).reshape(1, -1)).numpy()[0]

    return act


# ---------------------------------------------------------------------------------------------------- Stage 0


def stage0_dir(run) -> Path:
    p = Path(run.path) / "stage0"
    p.mkdir(exist_ok=True)
    return p


def train(
    cfg: PianoConfig,
    run_root: str = "runs",
    resume: str | None = None,
    address: str | None = None,
    max_seconds: float | None = None,
):
    """Stage 0 (module doc); returns the run directory."""
    import torch

    from dexray.actors.envs.piano import PianoEnv
    from dexray.actors.rollout import make_vector_env
    from dexray.cluster.config import save_config
    from dexray.cluster.metrics import MetricsLogger
    from dexray.cluster.onpolicy import train_onpolicy
    from dexray.cluster.progress import progress
    from dexray.cluster.rundir import RunDir, load_latest_checkpoint, save_checkpoint
    from dexray.cluster.runtime import connect
    from dexray.learners.ppo import PPO

    sid = song_id(cfg.song)  # validates the song before anything starts
    env_kwargs = cfg.env.kwargs(cfg.song, train=True)  # a song id or a .mid path (the workers load it)
    eval_env = PianoEnv(**cfg.env.kwargs(cfg.song))
    connect(address)
    probe = make_vector_env(PIANO_ENV_ID, 1, seed=0, env_kwargs=env_kwargs)
    obs_dim, act_dim = probe.single_observation_space.shape[0], probe.single_action_space.shape[0]
    probe.close()
    ppo = PPO(obs_dim, act_dim, cfg.train.ppo, seed=cfg.train.seed)
    state = {"iteration": -1, "env_steps": 0, "best_f1": -1.0, "best_env_steps": 0}
    if resume:
        run = RunDir.open(resume)
        found = load_latest_checkpoint(run, weights_only=False)
        if found is None:
            raise UserError(f"{resume} has no checkpoint to resume from")
        _, saved = found
        ppo.load_state_dict(saved["ppo"])
        state.update(saved["driver"])
        save_config(cfg, run.config_path)
    else:
        run = RunDir.create("piano", cfg.name or sid, root=run_root)
        save_config(cfg, run.config_path)
        if cfg.small_init:
            with torch.no_grad():
                ppo.policy.actor[-1].weight.mul_(0.01)
                ppo.policy.actor[-1].bias.zero_()
        if cfg.init_std_lateral > 0:
            with torch.no_grad():
                ppo.policy.log_std[0::3] = float(np.log(cfg.init_std_lateral))
    out = stage0_dir(run)
    act = _torch_act(ppo)

    def checkpoint() -> None:
        save_checkpoint(run, state["env_steps"], {"ppo": ppo.state_dict(), "driver": dict(state)})

    def evaluate(it: int, env_steps: int) -> dict:
        rollout = deterministic_rollout(act, eval_env)
        if rollout["f1"] > state["best_f1"]:
            state["best_f1"], state["best_env_steps"] = rollout["f1"], env_steps
            meta = {"song": sid, "env_steps": env_steps, "iteration": it, "f1": rollout["f1"]}
            save_trajectory(out / "trajectory_sim.npz", {**rollout, "env_steps": env_steps, "iteration": it})
            save_sim_policy(out / "policy_best.pt", ppo, env_kwargs, meta)
        return rollout

    start_it = state["iteration"] + 1
    with (
        MetricsLogger(run) as logger,
        progress(cfg.train.iterations, f"piano PPO {sid}", start=start_it) as bar,
    ):

        def on_iteration(it: int, row: dict) -> None:
            state["iteration"], state["env_steps"] = it, row["env_steps"]
            if (it + 1) % cfg.eval_every == 0 or it == cfg.train.iterations - 1:
                r = evaluate(it, row["env_steps"])
                scores = {f"eval/{k}": r[k] for k in ("f1", "precision", "recall", "f1_left", "f1_right")}
                logger.log(row["env_steps"], **scores, **{"eval/best_f1": state["best_f1"]})
                bar.advance(0, f1=r["f1"], best=state["best_f1"])
            if (it + 1) % cfg.checkpoint_every == 0:
                checkpoint()

        train_onpolicy(
            cfg.train,
            PIANO_ENV_ID,
            env_kwargs,
            logger=logger,
            bar=bar,
            on_iteration=on_iteration,
            ppo=ppo,
            start_iteration=start_it,
            start_env_steps=state["env_steps"],
            max_seconds=max_seconds,
        )
    if state["best_f1"] < 0:  # (nothing evaluated yet: a very short run) evaluate once
        evaluate(state["iteration"], state["env_steps"])
    checkpoint()
    write_stage0_report(run, cfg, state)
    return run


def write_stage0_report(run, cfg: PianoConfig, state: dict) -> None:
    from dexray.cluster.plots import plot_learning_curves
    from dexray.cluster.rundir import atomic_write_text

    keys = ["eval/f1", "eval/best_f1", "episode/f1_mean", "episode/return_mean"]
    try:
        from dexray.cluster.metrics import read_metrics_csv

        cols = read_metrics_csv(run.metrics_csv)
        keys = [k for k in keys if k in cols and np.isfinite(cols[k]).any()]
        if keys:
            plot_learning_curves(run.metrics_csv, run.plots_dir / "learning_curves.png", keys, x="step")
    except (OSError, UserError):
        pass
    traj = Path(run.path) / "stage0" / "trajectory_sim.npz"
    lines = [
        f"# piano Stage 0 — {cfg.song}",
        "",
        f"- env steps: {state['env_steps']}, iterations: {state['iteration'] + 1}",
        f"- best deterministic F1 in sim: {state['best_f1']:.3f} (at {state['best_env_steps']} env steps)",
        f"- open-loop trajectory τ_sim: `{traj}`",
        f"- learning curves: `{run.plots_dir / 'learning_curves.png'}`",
        f"- finished: {time.strftime('%Y-%m-%d %H:%M:%S')}",
    ]
    atomic_write_text(run.report_path, "\n".join(lines) + "\n")
