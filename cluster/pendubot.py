"""The pendubot pipeline: TQC in simulation → PolicyBundle → evaluation, plots and a report.

`train` is what `dexray pendubot train` runs (on the embedded cluster or any Ray cluster): it
trains with K rollout workers and one learner actor, evaluates the deterministic policy on every
target as it goes, checkpoints for `--resume`, and exports the bundle the rig's controller runs.
"""

from __future__ import annotations

import math
import shlex
import sys
from dataclasses import dataclass, field

import numpy as np

from dexray.actors.envs.pendubot_dynamics import state_from_observation
from dexray.cluster.errors import UserError
from dexray.cluster.offpolicy import OffPolicyConfig
from dexray.learners.tqc import TQCConfig

TARGETS = (-math.pi / 6, 0.0, math.pi / 6)


def _rig_randomization(latency_steps: tuple[int, int]):
    """The env's rig preset, with link-2 Coulomb friction widened to cover the simulated rig's (2e-3 N m)."""
    from dexray.actors.envs.pendubot import DomainRandomization

    base = DomainRandomization.rig()
    return DomainRandomization(
        scale=base.scale,
        add={**base.add, "coulomb": (0.0, 3e-3)},
        latency_steps=tuple(latency_steps),
        obs_noise=base.obs_noise,
    )


PLANTS = {"accel": "dexray/Pendubot-v0", "c1-torque": "dexray/PendubotTorque-v0"}


@dataclass
class PendubotEnvConfig:
    plant: str = "accel"  # "accel" (the seed's rig: u = θ̈1) or "c1-torque" (double_pendulum design C.1)
    backend: str = "analytic"  # "analytic" (RK4 ODE, as the seed trained) or "mujoco"
    reward_form: str = "corrected"  # "corrected" (the digest's) or "printed" (eq. 7 as printed)
    # domain randomisation: "rig" (link 2, friction, latency, noise), "leaderboard", "leaderboard-wide"
    # (0–4 steps of latency, velocity noise σ 0.25) or "none"
    randomize: str = "rig"
    latency_steps: tuple[int, int] = (0, 2)  # "rig": unobserved action delay, in 10 ms control steps
    # accel plant only, 0 = the seed's reward (see AccelReward): price link-1 error and action chatter
    theta1_weight: float = 0.0
    rate_weight: float = 0.0
    # c1-torque only, 0 = off: a bonus for being still at the top (TorqueReward.still)
    still_bonus: float = 0.0
    # c1-torque only: the policy's rate, 100 (held for 5 leaderboard steps) or 500 (every step); set
    # train.tqc.gamma to 0.99^(100 / control_hz) to keep the horizon in seconds
    control_hz: int = 100

    @property
    def env_id(self) -> str:
        if self.plant not in PLANTS:
            raise UserError(f"unknown plant {self.plant!r}; choose from {sorted(PLANTS)}")
        return PLANTS[self.plant]

    def env_kwargs(self) -> dict:
        from dexray.actors.envs.pendubot import AccelReward, DomainRandomization, TorqueReward

        presets = {
            "rig": _rig_randomization(self.latency_steps),
            "leaderboard": DomainRandomization.leaderboard(),
            "leaderboard-wide": DomainRandomization.leaderboard_wide(),
            "none": None,
        }
        if self.randomize not in presets:
            raise UserError(f"unknown randomisation {self.randomize!r}; choose from {sorted(presets)}")
        dr = presets[self.randomize]
        if self.plant == "c1-torque" and self.control_hz != 100 and dr is not None:
            dr = dr.at_rate(max(1, round(self.control_hz / 100)))  # the presets' latency is in 10 ms steps
        kwargs = {"backend": self.backend, "domain_randomization": dr}
        if self.plant == "accel":
            if self.control_hz != 100:
                raise UserError(f"the accel plant runs at 100 Hz, not env.control_hz={self.control_hz}")
            kwargs["reward_form"] = self.reward_form
            kwargs["accel_reward"] = AccelReward(self.theta1_weight, self.rate_weight)
        else:
            kwargs["torque_reward"] = TorqueReward(still=self.still_bonus)
            kwargs["control_hz"] = self.control_hz
        return kwargs


def _default_train() -> OffPolicyConfig:
    """Smaller than the seed's networks (actor 2×400, critics 3×512): those cost ~7 GFLOP per update,
    about 10 updates/s on one core here. 2×256 keeps the seed's N=3, M=25, d=2 and trains in minutes."""
    return OffPolicyConfig(
        algo="tqc",
        num_workers=2,
        envs_per_worker=8,
        steps_per_sample=25,
        total_env_steps=300_000,
        warmup_env_steps=10_000,
        utd=0.5,
        eval_every_steps=20_000,
        tqc=TQCConfig(actor_hidden=[256, 256], critic_hidden=[256, 256], batch_size=256),
    )


@dataclass
class PendubotTrainConfig:
    name: str = "tqc"
    env: PendubotEnvConfig = field(default_factory=PendubotEnvConfig)
    train: OffPolicyConfig = field(default_factory=_default_train)
    eval_seconds: float = 10.0
    solved_hold_error_rad: float = 0.05  # every target held this well over the last 3 s of evaluation
    # the energy+LQR teacher: LQR state weights (None: the plant baseline's own, diag(10, 10, 1, 1) on the
    # accel plant, diag(1.92, 1.92, 0.3, 0.3) on C.1), and for train.tqc.bc_weight the cost-to-go below
    # which its balancing action is a BC target (None: its own LQR hand-over threshold)
    teacher_q: list[float] | None = None
    teacher_bc_gate: float | None = None
    teacher_bc_swingup: bool = False  # outside the gate, regularise towards the baseline's swing-up law too


class ObservationTeacher:
    """A state-feedback pendubot controller driven from the 7-D observation (θ from sin/cos), for workers."""

    def __init__(self, controller):
        self.controller = controller

    def reset(self, n: int) -> None:
        self.controller.reset(n)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.controller(state_from_observation(obs), obs[:, 6])[:, None]


def _baseline(plant: str, q=None, control_hz: float = 100):
    """The plant's energy-swing-up + LQR baseline at the policy's rate, with LQR weights ``q`` if given."""
    from dexray.planners.pendubot_control import EnergyLQRAccel, EnergyLQRTorque

    kwargs = {}
    if q is not None:
        if len(q) != 4:
            raise UserError(f"teacher_q needs 4 state weights (θ1, θ2, θ̇1, θ̇2), not {list(q)}")
        kwargs["Q"] = np.diag(np.asarray(q, dtype=float))
    return EnergyLQRAccel(**kwargs) if plant == "accel" else EnergyLQRTorque(dt=1.0 / control_hz, **kwargs)


def teacher_for(plant: str, q=None, control_hz: float = 100) -> ObservationTeacher:
    """The plant's baseline acting on observations (a behaviour policy for ``train.teacher_fraction``)."""
    return ObservationTeacher(_baseline(plant, q, control_hz))


def bc_teacher_for(cfg: PendubotTrainConfig):
    """The LQR balancing law the TQC actor is regularised towards (``train.tqc.bc_weight > 0``)."""
    from dexray.cluster.pendubot_teacher import LQRTeacher

    targets = TARGETS if cfg.env.plant == "accel" else (0.0,)
    baseline = _baseline(cfg.env.plant, cfg.teacher_q, cfg.env.control_hz)
    return LQRTeacher(baseline, targets, cfg.teacher_bc_gate, with_swing_up=cfg.teacher_bc_swingup)


def bundle_from_weights(
    weights: dict, cfg: PendubotTrainConfig, command: str, extra_meta: dict | None = None
):
    from dexray.actors.envs.pendubot_dynamics import OBS_NAMES
    from dexray.learners.bundle import PolicyBundle

    torque = cfg.env.plant == "c1-torque"
    limit = 6.0 if torque else 100.0
    return PolicyBundle.from_torch_actor(
        weights,
        "tanh_gaussian" if cfg.train.algo == "tqc" else "deterministic",
        obs_names=list(OBS_NAMES),
        action_names=["tau1_Nm" if torque else "ddth1_rad_s2"],
        action_low=np.array([-limit], np.float32),
        action_high=np.array([limit], np.float32),
        meta={
            "observation": "pendubot",
            "env_id": cfg.env.env_id,
            "plant": cfg.env.plant,
            "units": {
                "angles": "rad, θ1 from upward vertical, θ2 relative",
                "rates": "rad/s",
                "target": "rad",
            },
            "control_hz": cfg.env.control_hz,
            "algorithm": cfg.train.algo,
            "command": command,
            **(extra_meta or {}),
        },
    )


def evaluate_accel(controller, seconds: float = 10.0, hold_window_s: float = 3.0, tol: float = 0.15) -> dict:
    """Swing-up from hanging to each target on the nominal analytic plant, all targets in one batch."""
    from dexray.actors.envs.pendubot_dynamics import wrap_angle
    from dexray.planners.pendubot_control import simulate_accel

    targets = np.array(TARGETS)
    x0 = np.tile([math.pi, 0.0, 0.0, 0.0], (len(targets), 1))
    t, X, U = simulate_accel(controller, x0, targets, seconds=seconds)
    X = X[1:]
    e1 = np.abs(wrap_angle(X[..., 0] - targets))
    e12 = np.abs(wrap_angle(X[..., 0] + X[..., 1]))
    window = t >= seconds - hold_window_s
    hold = 0.5 * (e1[window] + e12[window]).mean(axis=0)
    up = (e1 < tol) & (e12 < tol)
    # swing-up time: from when the state stays up until the end
    stays = np.flip(np.cumprod(np.flip(up, 0), 0), 0).astype(bool)
    swing = np.where(stays.any(0), t[np.argmax(stays, 0)], np.nan)
    out = {"score": float(-hold.mean()), "hold_error_rad": float(hold.max()), "solved": False}
    for tau, h, s in zip(targets, hold, swing):
        deg = int(round(math.degrees(tau)))
        out[f"hold_error_rad_{deg:+d}deg"] = float(h)
        out[f"swingup_time_s_{deg:+d}deg"] = float(s)
    return out


def evaluate(controller, cfg: PendubotTrainConfig) -> dict:
    """Deterministic evaluation for training progress and the report; sets ``solved``."""
    if cfg.env.plant == "accel":
        result = evaluate_accel(controller, cfg.eval_seconds)
        result["solved"] = bool(result["hold_error_rad"] <= cfg.solved_hold_error_rad)
        return result
    from dexray.actors.envs.pendubot_leaderboard import evaluate_controller

    result = evaluate_controller(controller, control_hz=cfg.env.control_hz)
    return {
        **result,
        "score": float(result.get("score_v2", 0.0)),
        "solved": bool(result.get("success", False)),
    }


def current_command() -> str:
    return (
        shlex.join(["dexray", *sys.argv[1:]]) if sys.argv and sys.argv[0].endswith("dexray") else "python API"
    )


def train(
    cfg: PendubotTrainConfig,
    run_root: str = "runs",
    resume: str | None = None,
    address: str | None = None,
    max_seconds: float | None = None,
    command: str | None = None,
    init_from: str | None = None,
    relabel_replay: bool = False,
):
    """Train, checkpoint, export ``policy.npz``, write plots and a report; returns (run dir, bundle path).

    ``resume`` continues a run (same replay, step count and schedule); ``init_from`` starts a new run
    from another run's networks and optimisers, for fine-tuning under a changed reward. Its replay is
    dropped, or with ``relabel_replay`` kept with every reward recomputed under this run's reward: a
    critic fine-tuned on fresh, narrow on-policy data alone tends to drift away from the good policy.
    """
    from dexray.cluster.config import save_config
    from dexray.cluster.metrics import MetricsLogger
    from dexray.cluster.offpolicy import train_offpolicy
    from dexray.cluster.progress import progress
    from dexray.cluster.rundir import RunDir, load_latest_checkpoint, save_checkpoint
    from dexray.cluster.runtime import connect

    command = command or current_command()
    cfg.env.env_id  # noqa: B018  (validates the plant before anything starts)
    connect(address)
    if resume:
        run = RunDir.open(resume)
        found = load_latest_checkpoint(run, weights_only=False)
        if found is None:
            raise UserError(f"{resume} has no checkpoint to resume from")
        _, state = found
        save_config(cfg, run.config_path)  # overrides given with --resume apply from here on
    else:
        state = None
        if init_from:
            state = {"learner": _learner_state(init_from, cfg.env if relabel_replay else None)}
        run = RunDir.create("pendubot", cfg.name, root=run_root)
        save_config(cfg, run.config_path)

    def on_checkpoint(env_steps: int, full_state: dict) -> None:
        save_checkpoint(run, env_steps, full_state)

    def on_eval(weights: dict) -> dict:
        return evaluate(bundle_from_weights(weights, cfg, command).controller(), cfg)

    done = 0 if state is None or "driver" not in state else state["driver"]["env_steps"]
    bc_wanted = cfg.train.algo == "tqc" and cfg.train.tqc.bc_weight > 0
    with MetricsLogger(run) as logger, progress(cfg.train.total_env_steps, "pendubot TQC", start=done) as bar:
        driver, weights = train_offpolicy(
            cfg.train,
            cfg.env.env_id,
            cfg.env.env_kwargs(),
            logger=logger,
            on_checkpoint=on_checkpoint,
            evaluate=on_eval,
            resume=state,
            bar=bar,
            max_seconds=max_seconds,
            teacher=teacher_for(cfg.env.plant, cfg.teacher_q, cfg.env.control_hz)
            if cfg.train.teacher_fraction > 0
            else None,
            bc_teacher=bc_teacher_for(cfg) if bc_wanted else None,
        )
    final = evaluate(bundle_from_weights(weights, cfg, command).controller(), cfg)
    bundle = bundle_from_weights(
        weights,
        cfg,
        command,
        {"env_steps": driver.env_steps, "solved_at_env_steps": driver.solved_at_env_steps, "eval": final},
    )
    path = bundle.save(run.path / "policy.npz")
    write_report(run, cfg, driver, final, bundle)
    return run, path


def _learner_state(run_path: str, relabel_for: PendubotEnvConfig | None) -> dict:
    """The latest checkpoint's networks, optimisers and entropy weight; its replay relabelled or dropped."""
    from dexray.cluster.rundir import RunDir, load_latest_checkpoint

    found = load_latest_checkpoint(RunDir.open(run_path), weights_only=False)
    if found is None:
        raise UserError(f"{run_path} has no checkpoint to start from")
    learner = dict(found[1]["learner"])
    replay = learner.pop("replay", None)
    if relabel_for is not None:
        if replay is None:
            raise UserError(f"{run_path}'s checkpoint holds no replay to relabel")
        learner["replay"] = {**replay, "rewards": relabel_rewards(replay, relabel_for)}
    return learner


def relabel_rewards(replay: dict, env: PendubotEnvConfig) -> np.ndarray:
    """Rewards of stored accel-plant transitions recomputed under ``env``'s reward.

    The reward is a function of the next state, the action and the target, all in the transition, so this
    is exact up to the observation noise (σ ≈ 2 mrad) and the randomised action latency (the |u| term then
    uses the commanded, not the applied, action). The action-rate term needs the previous action, which a
    transition does not hold, so it cannot be relabelled.
    """
    from dexray.actors.envs.pendubot import AccelReward, PendubotEnv

    if env.plant != "accel" or env.rate_weight:
        raise UserError("replay relabelling supports the accel plant without env.rate_weight")
    task = PendubotEnv(reward_form=env.reward_form, accel_reward=AccelReward(env.theta1_weight)).task
    x = state_from_observation(replay["next_obs"])
    u = task.u_max * replay["actions"][:, 0].astype(float)
    return task.reward(x, x, u, u, replay["obs"][:, 6].astype(float)).astype(np.float32)


def write_report(run, cfg: PendubotTrainConfig, driver, final: dict, bundle) -> None:
    """Learning curves, evaluation traces and a short markdown report in the run directory."""
    from dexray.cluster.plots import plot_learning_curves
    from dexray.cluster.rundir import atomic_write_text

    keys = [k for k in ("episode/return_mean", "eval/hold_error_rad") if _has_column(run.metrics_csv, k)]
    if keys:
        plot_learning_curves(run.metrics_csv, run.plots_dir / "learning_curves.png", keys, x="step")
    if cfg.env.plant == "accel":
        plot_evaluation_traces(bundle.controller(), run.plots_dir / "eval_traces.png", cfg.eval_seconds)
    lines = [
        f"# pendubot {cfg.name}",
        "",
        f"- plant: {cfg.env.plant} ({cfg.env.env_id}), randomised: {cfg.env.randomize}",
        f"- env steps: {driver.env_steps}, worker restarts: {driver.worker_restarts}",
        f"- solved at env steps: {driver.solved_at_env_steps}",
        f"- policy: `{run.path / 'policy.npz'}` (command: `{bundle.meta['command']}`)",
        "",
        "| metric | value |",
        "|---|---|",
        *[f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |" for k, v in final.items()],
    ]
    atomic_write_text(run.report_path, "\n".join(lines) + "\n")


def _has_column(csv_path, key: str) -> bool:
    from dexray.cluster.metrics import read_metrics_csv

    try:
        col = read_metrics_csv(csv_path).get(key)
    except (OSError, UserError):
        return False
    return col is not None and bool(np.isfinite(col).any())


def plot_evaluation_traces(controller, out_png, seconds: float = 10.0):
    """θ1, θ1+θ2 and u against time for the swing-up to each target (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dexray.actors.envs.pendubot_dynamics import wrap_angle
    from dexray.cluster.rundir import atomic_path
    from dexray.planners.pendubot_control import simulate_accel

    targets = np.array(TARGETS)
    t, X, U = simulate_accel(controller, np.tile([math.pi, 0, 0, 0], (3, 1)), targets, seconds=seconds)
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, tau in enumerate(targets):
        label = f"τ = {math.degrees(tau):+.0f}°"
        axes[0].plot(t, wrap_angle(X[1:, i, 0]), label=label)
        axes[1].plot(t, wrap_angle(X[1:, i, 0] + X[1:, i, 1]), label=label)
        axes[2].plot(t, U[:, i], label=label, lw=0.8)
    axes[0].set_ylabel("θ1 [rad]")
    axes[1].set_ylabel("θ1 + θ2 [rad]")
    axes[2].set_ylabel("u = θ̈1 [rad/s²]")
    axes[2].set_xlabel("time [s]")
    axes[0].legend(loc="upper right")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle("Swing-up from hanging, nominal analytic plant")
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return out_png
