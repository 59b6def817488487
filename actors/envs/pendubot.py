"""Pendubot envs: the seed's acceleration-input rig and the double_pendulum C.1 torque plant.

``dexray/Pendubot-v0`` follows seed-002 §7.1: u = θ̈1 ∈ [−100, 100] rad/s², RK4 at 1 ms with the action
held for 10 substeps (100 Hz), 10 s episodes, terminated when |θ̇1| > 25 rad/s, observation
[sin θ1, cos θ1, sin θ2, cos θ2, θ̇1, θ̇2, τ] with the target τ ∈ {−π/6, 0, π/6}, and the product reward in
the digest's corrected form (``reward_form="printed"`` gives eq. 7 as printed, whose link-2 factor peaks
off the equilibrium for τ ≠ 0).

``dexray/PendubotTorque-v0`` is the leaderboard plant: joint-1 torque ∈ [−6, 6] N·m on C.1 (Ir, b, cf = 0),
RK4 at the leaderboard's 2 ms with the action held for 5 substeps, so the policy acts at 100 Hz like the
seed's rig (and like double_pendulum's own SAC example); the leaderboard calls its controller every 2 ms, so
a 10 ms policy is held for 5 calls there. ``control_hz=500`` gives the policy every leaderboard step
(5000-step episodes; the reward is a rate, so returns match across rates). Target 0 only. Reward
(``TorqueReward``): tip-height shaping, a bonus inside the leaderboard's success region, and the v2 score's
cost terms.

Both run on an analytic ODE (``pendubot_dynamics``) or on MuJoCo (``backend="mujoco"``): the acceleration
plant there is enforced by computed torque on a stiff joint 1, so both backends integrate the same model.
All randomness (target, initial noise, domain randomisation, observation noise) comes from the env's seed;
the vector env seeds sub-env i with seed + i and then matches the single env exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from dexray.actors.envs.pendubot_dynamics import (
    AccelParams,
    TorqueParams,
    accel_rk4,
    tip_height,
    torque_rk4,
    wrap_angle,
)
from dexray.actors.envs.pendubot_leaderboard import DT, EPS_V2, steps_per_call, within_upright
from dexray.actors.envs.vector import episode_info, scatter
from dexray.assets.pendubot import PendubotBody, build_model
from dexray.cluster.errors import UserError

TARGETS = (-np.pi / 6, 0.0, np.pi / 6)
HANGING = np.array([np.pi, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class DomainRandomization:
    """Per-episode plant and sensing perturbations, drawn at reset from the env's seed. Off by default.

    ``scale`` multiplies plant-parameter fields (AccelParams / TorqueParams names, e.g.
    ``{"m2": (0.9, 1.1)}``), ``add`` adds to them (friction: ``{"c": (0, 1e-4), "coulomb": (0, 1e-3)}``),
    ``latency_steps`` delays the applied action by a whole number of control steps (inclusive range),
    ``obs_noise`` is the Gaussian σ added to the observed θ1, θ2, θ̇1, θ̇2.
    """

    scale: dict[str, tuple[float, float]] = field(default_factory=dict)
    add: dict[str, tuple[float, float]] = field(default_factory=dict)
    latency_steps: tuple[int, int] = (0, 0)
    obs_noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    @property
    def enabled(self) -> bool:
        return bool(self.scale or self.add or self.latency_steps[1] > 0 or any(self.obs_noise))

    @classmethod
    def rig(cls) -> DomainRandomization:
        """A moderate sim-to-real gap for the acceleration rig: link 2 ±10 %, friction, ≤ 2 steps, noise."""
        return cls(
            scale={"L1": (0.98, 1.02), "m2": (0.9, 1.1), "l2": (0.95, 1.05), "I2": (0.9, 1.1)},
            add={"c": (0.0, 1e-4), "coulomb": (0.0, 1e-3)},
            latency_steps=(0, 2),
            obs_noise=(0.002, 0.002, 0.02, 0.05),
        )

    @classmethod
    def leaderboard(cls) -> DomainRandomization:
        """The torque plant under roughly the robustness battery's model, friction and delay ranges."""
        return cls(
            scale={
                "m1": (0.85, 1.15),
                "I1": (0.85, 1.15),
                "m2": (0.85, 1.15),
                "r2": (0.9, 1.1),
                "I2": (0.85, 1.15),
            },
            add={"b1": (-0.05, 0.05), "b2": (-0.05, 0.05), "cf1": (-0.1, 0.1), "cf2": (-0.1, 0.1)},
            latency_steps=(0, 2),
            obs_noise=(0.0, 0.0, 0.1, 0.1),
        )

    @classmethod
    def leaderboard_wide(cls) -> DomainRandomization:
        """``leaderboard`` with the battery's harder ends in range: ≤ 40 ms latency, more velocity noise."""
        return replace(cls.leaderboard(), latency_steps=(0, 4), obs_noise=(0.0, 0.0, 0.25, 0.25))

    @classmethod
    def coerce(cls, value) -> DomainRandomization:
        """Accept an instance, None, or a dict (as from YAML config); unknown keys are user errors."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            known = {f.name for f in fields(cls)}
            unknown = set(value) - known
            if unknown:
                raise UserError(
                    f"unknown domain randomisation key(s) {sorted(unknown)}; known: {sorted(known)}"
                )
            return cls(**value)
        raise UserError(
            f"domain_randomization must be a DomainRandomization or a dict, not {type(value).__name__}"
        )

    def validate(self, base) -> None:
        """Every randomised name must be a field of the plant's parameters."""
        unknown = (set(self.scale) | set(self.add)) - {f.name for f in fields(base)}
        if unknown:
            known = [f.name for f in fields(base)]
            raise UserError(
                f"domain randomisation names unknown parameter(s) {sorted(unknown)}; known: {known}"
            )
        if not 0 <= self.latency_steps[0] <= self.latency_steps[1]:
            raise UserError(f"latency_steps must be 0 <= low <= high, not {self.latency_steps}")

    def sample(self, rng: np.random.Generator, base):
        """(params, latency) for one episode; draws in a fixed order so equal seeds give equal plants."""
        changes = {}
        for name in sorted(self.scale):
            lo, hi = self.scale[name]
            changes[name] = getattr(base, name) * rng.uniform(lo, hi)
        for name in sorted(self.add):
            lo, hi = self.add[name]
            changes[name] = changes.get(name, getattr(base, name)) + rng.uniform(lo, hi)
        lo, hi = self.latency_steps
        latency = int(rng.integers(lo, hi + 1)) if hi > 0 else 0
        return replace(base, **changes), latency

    def at_rate(self, factor: int) -> DomainRandomization:
        """The same randomisation for a controller ``factor`` times faster: latency is counted in control
        steps, so its range scales to stay the same in seconds."""
        lo, hi = self.latency_steps
        return replace(self, latency_steps=(lo * factor, hi * factor))


@dataclass(frozen=True)
class TorqueReward:
    """Reward weights for the torque plant, chosen against the leaderboard's criteria.

        r = ½(1 + h) + bonus·[h > 0.9] − cost·(π/5)·N·(u²Δt/20 + |Δθ1 u|/60 + θ̇ᵀθ̇Δt/400)
            − smooth·(Δu/τmax)²,

    with h the tip height over l1 + l2. Staying in the success region from early on is what the score
    rewards (success, short swing-up time), so the bonus dominates there; the cost terms are the v2 score's
    tau_cost, energy and velocity_cost, each per step divided by its norm and scaled by N = 1000 steps per
    episode and π/5 (the slope of the score's tanh over its 5 terms), so ``cost=1`` weighs them as the score
    does at small values. The default 0.1 lets swing-up be discovered first.

    ``still`` adds a bonus inside the robustness battery's v2 success region (both angles within 0.35 rad
    of upright, both rates within 1 rad/s): the height bonus alone pays as much for wobbling about the
    top as for balancing there, and the battery scores only the final state.
    """

    bonus: float = 1.0
    cost: float = 0.1
    smooth: float = 0.05
    still: float = 0.0


@dataclass(frozen=True)
class AccelReward:
    """Optional terms on top of the seed's product reward for the acceleration plant (both 0 = the seed's).

        r = r1·r2·exp(−0.1|θ̇1| − 0.1|θ̇2| − 0.003|u| − theta1_weight·|θ1 − τ| − rate_weight·|Δu|/u_max)

    The seed's link-1 factor ½(1 + cos(θ1 − τ)) is 0.99 at 0.2 rad of error, so it barely pays for holding
    link 1 at the target; ``theta1_weight`` makes that error cost (at 3, 0.2 rad costs 45 % of the reward).
    ``rate_weight`` prices bang-bang chatter between the ±100 rad/s² limits.
    """

    theta1_weight: float = 0.0
    rate_weight: float = 0.0


class _AccelTask:
    """The seed's acceleration-input plant and its product reward."""

    targets = TARGETS
    dt, substeps = 1e-3, 10
    default_steps = 1000

    def __init__(self, params: AccelParams, reward_form: str, extra: AccelReward):
        if reward_form not in ("corrected", "printed"):
            raise UserError(f"reward_form must be 'corrected' or 'printed', not {reward_form!r}")
        self.params, self.reward_form, self.extra = params, reward_form, extra
        self.u_max = 100.0
        self.vel_limit = 25.0

    def integrate(self, x, u, p):
        return accel_rk4(x, u, self.dt, p, self.substeps)

    def reward(self, x, x_prev, u, u_prev, target):
        th1, th2 = wrap_angle(x[:, 0]), wrap_angle(x[:, 1])
        # θ2* = −τ: corrected cos(θ2 − θ2*); printed eq. (7) has cos(θ2 + θ2*)
        sign = -1.0 if self.reward_form == "printed" else 1.0
        r1 = 0.5 + 0.5 * np.cos(th1 - target)
        r2 = 0.5 + 0.5 * np.cos(th2 + sign * target)
        exponent = -0.1 * np.abs(x[:, 2]) - 0.1 * np.abs(x[:, 3]) - 0.003 * np.abs(u)
        if self.extra.theta1_weight:
            exponent -= self.extra.theta1_weight * np.abs(wrap_angle(th1 - target))
        if self.extra.rate_weight:
            exponent -= self.extra.rate_weight * np.abs(u - u_prev) / self.u_max
        return r1 * r2 * np.exp(exponent)

    def terminated(self, x):
        return (np.abs(x[:, 2]) > self.vel_limit) | ~np.isfinite(x).all(axis=1)

    def at_goal(self, x, target, tol):
        return _angle_error(x, target) < tol

    def body(self, p: AccelParams) -> PendubotBody:
        """Link 1 gets placeholder mass (it cancels under computed torque) and a stiff drive.

        MuJoCo's RK4 holds qfrc_applied over its stages, so θ̈1 departs from u inside a step by the change
        of the coupling torque over the armature; at 1e4 kg m² the backends agree to ~1e-5 rad over seconds.
        """
        return PendubotBody(
            L1=p.L1, m1=0.1, r1=0.5 * p.L1, I1=1e-4, m2=p.m2, r2=p.l2, I2=p.I2, length2=2 * p.l2,
            damping2=p.c, armature1=1e4, g=p.g,
        )  # fmt: skip

    def mujoco_step(self, model, data, u, p, substeps):
        """Computed torque each substep so θ̈1 = u: τ1 = M11 u + M12 q̈2 − f1, q̈2 = (f2 − M21 u)/M22."""
        M = np.zeros((2, 2))
        for _ in range(substeps):
            mujoco.mj_forward(model, data)
            mujoco.mj_fullM(model, data, M)
            coulomb = -p.coulomb * np.tanh(data.qvel[1] / 1e-2)
            f = data.qfrc_passive - data.qfrc_bias + np.array([0.0, coulomb])
            qacc2 = (f[1] - M[1, 0] * u) / M[1, 1]
            data.qfrc_applied[:] = (M[0, 0] * u + M[0, 1] * qacc2 - f[0], coulomb)
            mujoco.mj_step(model, data)


class _TorqueTask:
    """The double_pendulum C.1 pendubot driven by joint-1 torque, rewarded for the leaderboard's criteria.

    ``control_hz`` is the policy's rate: 100 (the action held for 5 of the leaderboard's 2 ms steps) or up to
    500 (a new action every leaderboard step). The reward is a rate (× the control period / 10 ms) and the
    smoothness term prices the torque change per 10 ms, so one trajectory earns the same return at every
    rate and a discount of γ^(100 / control_hz) per step keeps the horizon in seconds.
    """

    targets = (0.0,)
    dt = DT
    episode_s = 10.0

    def __init__(
        self, params: TorqueParams, reward: TorqueReward, control_hz: float = 100, vel_limit: float = 30.0
    ):
        self.params, self.weights, self.vel_limit = params, reward, vel_limit
        self.u_max = params.torque_limit
        self.substeps = steps_per_call(control_hz)
        self.default_steps = int(round(self.episode_s / (self.dt * self.substeps)))
        self.rate_scale = self.dt * self.substeps / 0.01

    def integrate(self, x, u, p):
        return torque_rk4(x, u, self.dt, p, self.substeps)

    def reward(self, x, x_prev, u, u_prev, target):
        p, w = self.params, self.weights
        h = tip_height(x, p) / (p.l1 + p.l2)
        dt = self.dt * self.substeps
        n = self.default_steps
        costs = (
            u**2 * dt / 20.0
            + np.abs((x[:, 0] - x_prev[:, 0]) * u) / 60.0
            + (x[:, 2:] ** 2).sum(1) * dt / 400.0
        )
        r = 0.5 * (1.0 + h) + w.bonus * (h > 0.9) - w.cost * (np.pi / 5) * n * costs
        if w.still:
            r = r + w.still * within_upright(x, EPS_V2)
        r = r - w.smooth * ((u - u_prev) / (self.u_max * self.rate_scale)) ** 2
        return self.rate_scale * r

    def terminated(self, x):
        return (np.abs(x[:, 2:]) > self.vel_limit).any(axis=1) | ~np.isfinite(x).all(axis=1)

    def at_goal(self, x, target, tol):
        p = self.params
        return tip_height(x, p) > 0.9 * (p.l1 + p.l2)

    def body(self, p: TorqueParams) -> PendubotBody:
        if np.any(np.asarray(p.Ir) != 0):
            raise UserError(
                "the MuJoCo torque plant has no motor-inertia model; use backend='analytic' for Ir > 0"
            )
        return PendubotBody(
            L1=p.l1, m1=p.m1, r1=p.r1, I1=p.I1 - p.m1 * p.r1**2, m2=p.m2, r2=p.r2, I2=p.I2 - p.m2 * p.r2**2,
            length2=p.l2, damping1=p.b1, damping2=p.b2, g=p.g,
        )  # fmt: skip

    def mujoco_step(self, model, data, u, p, substeps):
        for _ in range(substeps):
            coulomb = -np.array([p.cf1, p.cf2]) * np.arctan(100 * data.qvel)
            data.qfrc_applied[:] = coulomb + np.array([u, 0.0])
            mujoco.mj_step(model, data)


def _angle_error(x, target):
    """‖(θ1 − θ1*, θ2 − θ2*)‖ with wrapped differences [rad]."""
    return np.hypot(wrap_angle(x[:, 0] - target), wrap_angle(x[:, 1] + target))


class _Batch:
    """N pendubots stepped together; the single env is N = 1, so both share every line of the semantics."""

    def __init__(
        self, task, n, backend, dr, reset_noise, max_steps, goal_tol, fixed_target, obs_dtype=np.float32
    ):
        if backend not in ("analytic", "mujoco"):
            raise UserError(f"backend must be 'analytic' or 'mujoco', not {backend!r}")
        self.task, self.n, self.backend, self.dr = task, n, backend, dr
        self.reset_noise, self.max_steps, self.goal_tol = reset_noise, max_steps, goal_tol
        self.fixed_target, self.obs_dtype = fixed_target, obs_dtype
        self.control_dt = task.dt * task.substeps
        base = task.params
        dr.validate(base)
        self._fields = [f.name for f in fields(base)]
        self._par = {k: np.full(n, float(getattr(base, k))) for k in self._fields}
        self.params = replace(base, **self._par)
        self.x = np.tile(HANGING, (n, 1))
        self.target = np.zeros(n)
        self.latency = np.zeros(n, dtype=int)
        depth = dr.latency_steps[1] + 1
        self.ubuf = np.zeros((n, depth))
        self.u_prev = np.zeros(n)
        self.steps = np.zeros(n, dtype=int)
        self.window = max(1, int(round(1.0 / self.control_dt)))  # last-second error window
        self.err_ring = np.zeros((n, self.window))
        self.acc = {k: np.zeros(n) for k in ("return", "goal_steps", "last_off", "abs_u", "max_u")}
        self.acc.update({k: np.zeros(n) for k in ("energy", "tau_cost", "velocity_cost")})
        self._models = None
        if backend == "mujoco":
            self._models = [build_model(task.body(base), task.dt) for _ in range(n)]
            self._datas = [mujoco.MjData(m) for m in self._models]

    def env_params(self, i: int):
        return replace(self.task.params, **{k: float(v[i]) for k, v in self._par.items()})

    def reset(self, idx, rngs, options: dict | None):
        """Reset envs ``idx`` from their generators ``rngs``: target, start noise, plant, first obs noise."""
        options = options or {}
        for j, i in enumerate(idx):
            rng = rngs[j]
            tau = _option(options.get("target"), j, len(idx))
            if tau is None:
                tau = self.fixed_target
            if tau is None:
                tau = self.task.targets[int(rng.integers(len(self.task.targets)))]
            self.target[i] = self._check_target(tau)
            x0 = _option(options.get("state"), j, len(idx), vector=True)
            noise = rng.uniform(-self.reset_noise, self.reset_noise, 4)
            self.x[i] = (HANGING + noise) if x0 is None else np.asarray(x0, dtype=float)
            if self.dr.scale or self.dr.add or self.dr.latency_steps[1] > 0:
                p, self.latency[i] = self.dr.sample(rng, self.task.params)
                for k in self._fields:
                    self._par[k][i] = getattr(p, k)
                if self.backend == "mujoco":
                    self._models[i] = build_model(self.task.body(p), self.task.dt)
                    self._datas[i] = mujoco.MjData(self._models[i])
        self.params = replace(self.task.params, **self._par)
        self.ubuf[idx] = 0.0
        self.u_prev[idx] = 0.0
        self.steps[idx] = 0
        self.err_ring[idx] = 0.0
        for v in self.acc.values():
            v[idx] = 0.0
        return self.observe(idx, rngs)

    def _check_target(self, tau: float) -> float:
        tau = float(tau)
        if not any(np.isclose(tau, t) for t in self.task.targets) and len(self.task.targets) == 1:
            raise UserError(f"this pendubot only balances at target {self.task.targets[0]}, not {tau}")
        if abs(tau) > np.pi / 6 + 1e-9:
            raise UserError(f"target τ must lie in [−π/6, π/6] rad, not {tau}")
        return tau

    def set_target(self, tau, idx) -> None:
        for i, t in zip(idx, np.broadcast_to(np.asarray(tau, dtype=float), (len(idx),)), strict=True):
            self.target[i] = self._check_target(t)

    def observe(self, idx, rngs):
        x = self.x[idx]
        sigma = np.asarray(self.dr.obs_noise, dtype=float)
        if sigma.any():
            x = x + np.stack([rng.normal(0.0, 1.0, 4) for rng in rngs]) * sigma
        obs = np.concatenate(
            [np.stack([np.sin(x[:, 0]), np.cos(x[:, 0]), np.sin(x[:, 1]), np.cos(x[:, 1])], 1), x[:, 2:]], 1
        )
        return np.concatenate([obs, self.target[idx, None]], 1).astype(self.obs_dtype)

    def step(self, action, rngs, idx=None):
        """Advance envs ``idx`` (default all) one control period, drawing from their ``rngs``.

        Returns (obs, reward, terminated, truncated, metrics or None) for those envs; metrics holds every
        episode statistic for them with ``mask`` marking the episodes that just ended.
        """
        task = self.task
        sel = slice(None) if idx is None else np.asarray(idx)
        rows = np.arange(self.n)[sel]
        u_cmd = np.asarray(action, dtype=float).reshape(self.n)[sel]
        u_cmd = np.clip(np.nan_to_num(u_cmd), -task.u_max, task.u_max)
        ubuf = self.ubuf[sel]
        ubuf[:, 1:] = ubuf[:, :-1]
        ubuf[:, 0] = u_cmd
        self.ubuf[sel] = ubuf
        u = ubuf[np.arange(len(rows)), self.latency[sel]]
        x_prev = self.x[sel].copy()
        if self.backend == "analytic":
            p = (
                self.params
                if idx is None
                else replace(self.params, **{k: v[sel] for k, v in self._par.items()})
            )
            self.x[sel] = task.integrate(x_prev, u, p)
        else:
            for j, i in enumerate(rows):
                m, d = self._models[i], self._datas[i]
                d.qpos[:], d.qvel[:] = self.x[i, :2], self.x[i, 2:]
                task.mujoco_step(m, d, float(u[j]), self.env_params(i), task.substeps)
                self.x[i] = np.concatenate([d.qpos, d.qvel])
        x = self.x[sel]
        target = self.target[sel]
        reward = task.reward(x, x_prev, u_cmd, self.u_prev[sel], target)
        self.u_prev[sel] = u_cmd
        self.steps[sel] += 1
        terminated = task.terminated(x)
        truncated = self.steps[sel] >= self.max_steps
        self._accumulate(sel, x, x_prev, target, reward, u)
        done = terminated | truncated
        metrics = self._metrics(sel, x, target, done, terminated) if done.any() else None
        return self.observe(rows, rngs), reward, terminated, truncated, metrics

    def _accumulate(self, sel, x, x_prev, target, reward, u):
        a, dt = self.acc, self.control_dt
        steps = self.steps[sel]
        err = _angle_error(x, target)
        ring = self.err_ring[sel]
        ring[np.arange(len(steps)), (steps - 1) % self.window] = err
        self.err_ring[sel] = ring
        goal = self.task.at_goal(x, target, self.goal_tol)
        a["return"][sel] += reward
        a["goal_steps"][sel] += goal
        a["last_off"][sel] = np.where(goal, a["last_off"][sel], steps)
        a["abs_u"][sel] += np.abs(u)
        a["max_u"][sel] = np.maximum(a["max_u"][sel], np.abs(u))
        a["energy"][sel] += np.abs((x[:, 0] - x_prev[:, 0]) * u)
        a["tau_cost"][sel] += u**2 * dt
        a["velocity_cost"][sel] += (x_prev[:, 2:] ** 2).sum(1) * dt

    def _metrics(self, sel, x, target, done, terminated):
        # copies: with sel = slice(None) these would be views that the autoreset zeroes right after
        a, dt = {k: v[sel].copy() for k, v in self.acc.items()}, self.control_dt
        steps = self.steps[sel]
        at_end = a["last_off"] < steps
        m = {
            "return": a["return"],
            "length": steps.copy(),
            "terminated": terminated.copy(),
            "target": target.copy(),
            "final_error": _angle_error(x, target),
            "mean_error_last_1s": self.err_ring[sel].sum(1) / np.clip(steps, 1, self.window),
            "time_at_goal": a["goal_steps"] * dt,
            "swingup_time": np.where(at_end, a["last_off"] * dt, np.nan),
            "success": at_end & ~terminated,
            "mean_abs_u": a["abs_u"] / np.maximum(steps, 1),
            "max_abs_u": a["max_u"],
        }
        if isinstance(self.task, _TorqueTask):
            m.update(energy=a["energy"], tau_cost=a["tau_cost"], velocity_cost=a["velocity_cost"])
        if self.dr.latency_steps[1] > 0:
            m["latency_steps"] = self.latency[sel].copy()
        return {"mask": done, **m}


def _option(value, j: int, count: int, vector: bool = False):
    """Per-env entry of a reset option given as a scalar (or one state) for all, or one per env."""
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if (arr.ndim == 2 if vector else arr.ndim == 1) and len(arr) == count:
        return arr[j]
    return arr


def _obs_space() -> gym.spaces.Box:
    """One layout for both plants, τ bounded by the seed's targets, so policies and wrappers are shared."""
    low = np.array([-1, -1, -1, -1, -np.inf, -np.inf, -np.pi / 6], dtype=np.float32)
    high = np.array([1, 1, 1, 1, np.inf, np.inf, np.pi / 6], dtype=np.float32)
    return gym.spaces.Box(low, high, dtype=np.float32)


def _make_task(kind, params, reward_form, torque_reward, accel_reward, control_hz):
    if kind == "accel":
        if control_hz not in (None, 100):
            raise UserError(f"the acceleration plant runs at 100 Hz (the seed's rig), not {control_hz}")
        return _AccelTask(params or AccelParams(), reward_form, accel_reward or AccelReward())
    return _TorqueTask(params or TorqueParams(), torque_reward or TorqueReward(), control_hz or 100)


class PendubotEnv(gym.Env):
    """dexray/Pendubot-v0: swing up and balance at θ1 = τ, θ1 + θ2 = 0 by commanding θ̈1 (seed-002).

    Options at reset: ``{"target": τ, "state": [θ1, θ2, θ̇1, θ̇2]}``; ``set_target(τ)`` switches online.
    ``info["metrics"]`` at episode end: return, length, final_error, mean_error_last_1s, time_at_goal,
    swingup_time (start of the final stretch within ``goal_tol`` rad of the target, NaN if it ends off it),
    success, effort.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}
    _kind = "accel"

    def __init__(
        self,
        backend: str = "analytic",
        params: AccelParams | TorqueParams | None = None,
        reward_form: str = "corrected",
        domain_randomization: DomainRandomization | dict | None = None,
        reset_noise: float = 0.02,
        target: float | None = None,
        max_episode_steps: int | None = None,
        goal_tol: float = 0.1,
        render_mode: str | None = None,
        width: int = 320,
        height: int = 320,
        torque_reward: TorqueReward | None = None,
        accel_reward: AccelReward | None = None,
        control_hz: float | None = None,
    ):
        self.task = _make_task(self._kind, params, reward_form, torque_reward, accel_reward, control_hz)
        max_episode_steps = max_episode_steps or self.task.default_steps
        self.dr = DomainRandomization.coerce(domain_randomization)
        self._batch = _Batch(self.task, 1, backend, self.dr, reset_noise, max_episode_steps, goal_tol, target)
        self.observation_space = _obs_space()
        u = self.task.u_max
        self.action_space = gym.spaces.Box(-u, u, (1,), dtype=np.float32)
        self.metadata = {**self.metadata, "render_fps": int(round(1 / self._batch.control_dt))}
        if render_mode not in (None, "rgb_array"):
            raise UserError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
        self.render_mode, self.width, self.height = render_mode, width, height
        self._renderer = None

    @property
    def state(self) -> np.ndarray:
        """The true (noise-free) state [θ1, θ2, θ̇1, θ̇2]."""
        return self._batch.x[0].copy()

    @property
    def target(self) -> float:
        return float(self._batch.target[0])

    def set_target(self, tau: float) -> None:
        self._batch.set_target(tau, [0])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        obs = self._batch.reset([0], [self.np_random], options)
        return obs[0], {}

    def step(self, action):
        obs, reward, terminated, truncated, metrics = self._batch.step(action, [self.np_random])
        info = {}
        if metrics is not None:
            info["metrics"] = {k: _scalar(v[0]) for k, v in metrics.items() if k != "mask"}
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            b = self._batch
            self._render_model = build_model(self.task.body(b.env_params(0)), self.task.dt)
            self._render_data = mujoco.MjData(self._render_model)
            self._renderer = mujoco.Renderer(self._render_model, self.height, self.width)
        self._render_data.qpos[:] = self._batch.x[0, :2]
        mujoco.mj_forward(self._render_model, self._render_data)
        self._renderer.update_scene(self._render_data, camera="side")
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class PendubotTorqueEnv(PendubotEnv):
    """dexray/PendubotTorque-v0: the C.1 pendubot, joint-1 torque in N·m, target 0, leaderboard-shaped reward.

    Metrics add the leaderboard's energy, tau_cost and velocity_cost at the control rate; time_at_goal and
    swingup_time use the leaderboard's success region (tip above 0.9 (l1 + l2)).
    """

    _kind = "torque"


def _scalar(v):
    v = np.asarray(v)
    return v.item() if v.ndim == 0 else v


class PendubotVecEnv(VectorEnv):
    """N Pendubot-v0 envs stepped as one numpy batch, with autoreset (next-step by default, or same-step).

    Equivalent to N single envs: ``reset(seed=s)`` seeds sub-env i like ``PendubotEnv.reset(seed=s + i)``.
    ``info["metrics"]`` (masked by ``info["_metrics"]``) reports finished episodes; in same-step mode it is
    under ``info["final_info"]`` next to ``info["final_obs"]``. ``set_target(τ, env_ids)`` switches targets.
    """

    _kind = "accel"

    def __init__(
        self,
        num_envs: int = 1,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        backend: str = "analytic",
        params: AccelParams | TorqueParams | None = None,
        reward_form: str = "corrected",
        domain_randomization: DomainRandomization | dict | None = None,
        reset_noise: float = 0.02,
        target: float | None = None,
        max_episode_steps: int | None = None,
        goal_tol: float = 0.1,
        torque_reward: TorqueReward | None = None,
        accel_reward: AccelReward | None = None,
        render_mode: str | None = None,
        control_hz: float | None = None,
    ):
        self.task = _make_task(self._kind, params, reward_form, torque_reward, accel_reward, control_hz)
        max_episode_steps = max_episode_steps or self.task.default_steps
        self.dr = DomainRandomization.coerce(domain_randomization)
        self.num_envs = int(num_envs)
        self._batch = _Batch(
            self.task, self.num_envs, backend, self.dr, reset_noise, max_episode_steps, goal_tol, target
        )
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        if self.autoreset_mode == AutoresetMode.DISABLED:
            raise UserError("PendubotVecEnv supports the next-step and same-step autoreset modes")
        self.metadata = {"autoreset_mode": self.autoreset_mode, "render_modes": []}
        self.render_mode = None
        self.single_observation_space = _obs_space()
        u = self.task.u_max
        self.single_action_space = gym.spaces.Box(-u, u, (1,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs = [seeding.np_random()[0] for _ in range(self.num_envs)]
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._obs = np.zeros((self.num_envs, 7), dtype=np.float32)

    @property
    def state(self) -> np.ndarray:
        return self._batch.x.copy()

    def set_target(self, tau, env_ids=None) -> None:
        ids = np.arange(self.num_envs) if env_ids is None else np.atleast_1d(env_ids)
        self._batch.set_target(tau, ids)

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        """Reset all envs, or those in ``options["reset_mask"]``; per-env options come one per reset env."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        ids = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            for i in ids:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        self._obs[ids] = self._batch.reset(ids, [self._rngs[i] for i in ids], options)
        self._needs_reset[ids] = False
        return self._obs.copy(), {}

    def step(self, actions):
        b, n = self._batch, self.num_envs
        reset_ids = np.flatnonzero(self._needs_reset)
        if len(reset_ids):
            # next-step autoreset: envs that finished last step only reset now, as gymnasium's vector envs do
            live = np.flatnonzero(~self._needs_reset)
            reward, terminated, truncated = np.zeros(n), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
            self._obs[reset_ids] = b.reset(reset_ids, [self._rngs[i] for i in reset_ids], None)
            metrics = None
            if len(live):
                obs, reward[live], terminated[live], truncated[live], sub = b.step(
                    actions, [self._rngs[i] for i in live], live
                )
                self._obs[live] = obs
                if sub is not None:
                    metrics = {k: scatter(v, live, n) for k, v in sub.items()}
        else:
            self._obs[:], reward, terminated, truncated, metrics = b.step(actions, self._rngs)
        done = terminated | truncated
        info = episode_info(
            metrics,
            self._obs,
            self.autoreset_mode,
            lambda ids: b.reset(ids, [self._rngs[i] for i in ids], None),
        )
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._needs_reset = done.copy()
        return self._obs.copy(), reward, terminated, truncated, info

    def close_extras(self, **kwargs):
        pass


class PendubotTorqueVecEnv(PendubotVecEnv):
    """N PendubotTorque-v0 envs as one numpy batch (see PendubotVecEnv)."""

    _kind = "torque"
