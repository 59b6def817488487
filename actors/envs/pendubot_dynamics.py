"""Pendubot equations of motion: the seed's acceleration-input model and the C.1 torque plant.

Convention everywhere in dexray: θ1 is link 1 measured from the upward vertical, θ2 is link 2
relative to link 1, so the upright equilibria are θ1 + θ2 = 0 with zero velocity. States are
``x = [θ1, θ2, θ̇1, θ̇2]``; all functions accept a batch ``[..., 4]`` so vectorised envs, the
rig's plant node and the leaderboard battery share one implementation.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

G = 9.81


@dataclass(frozen=True)
class AccelParams:
    """Link-2 parameters of the seed's rig (Table 1).

    Link 1 is driven in acceleration, so m1, l1, I1 never enter.
    """

    L1: float = 0.1645  # link-1 axis to link-2 axis [m]
    m2: float = 0.1592  # link-2 mass [kg]
    l2: float = 0.1512  # link-2 axis to link-2 COM [m]
    I2: float = 7.9454e-4  # link-2 inertia about its COM [kg m^2]
    c: float = 1.6626e-5  # link-2 viscous friction [N m s/rad]
    coulomb: float = 0.0  # link-2 Coulomb friction [N m] (unmodelled by the seed; the rig adds it)
    g: float = G

    def scaled(self, **factors: float) -> AccelParams:
        """A copy with some fields multiplied, e.g. ``p.scaled(m2=1.1)`` (domain randomisation)."""
        return replace(self, **{k: getattr(self, k) * v for k, v in factors.items()})


def accel_derivative(x: np.ndarray, u: np.ndarray | float, p: AccelParams) -> np.ndarray:
    """ẋ for u = θ̈1 (the digest's corrected eq. 5).

    θ̈2 = [g h6 s12 − h4 s2 θ̇1² − c θ̇2 − (h3 + h4 c2) u] / h3.
    """
    th1, th2, dth1, dth2 = np.moveaxis(np.asarray(x, dtype=float), -1, 0)
    u = np.asarray(u, dtype=float)
    h3 = p.m2 * p.l2**2 + p.I2
    h4 = p.m2 * p.L1 * p.l2
    h6 = p.m2 * p.l2
    friction = p.c * dth2 + p.coulomb * np.tanh(dth2 / 1e-2)
    ddth2 = (
        p.g * h6 * np.sin(th1 + th2) - h4 * np.sin(th2) * dth1**2 - friction - (h3 + h4 * np.cos(th2)) * u
    ) / h3
    return np.stack([dth1, dth2, np.broadcast_to(u, dth1.shape), ddth2], axis=-1)


@dataclass(frozen=True)
class TorqueParams:
    """A double_pendulum-style plant driven by torque on joint 1 (pendubot). Defaults: design C.1, model 1.0.

    I1, I2 are inertias about the joint axes (the double_pendulum convention); r_i are COM distances.
    The leaderboard simulates with Ir, b and cf set to zero and a 6 N m torque limit on joint 1.
    """

    m1: float = 0.5235
    m2: float = 0.6256
    l1: float = 0.2
    l2: float = 0.3
    r1: float = 0.2
    r2: float = 0.2557
    I1: float = 0.03189
    I2: float = 0.05087
    Ir: float = 0.0
    gr: float = 6.0
    b1: float = 0.0
    b2: float = 0.0
    cf1: float = 0.0
    cf2: float = 0.0
    torque_limit: float = 6.0
    g: float = G

    def scaled(self, **factors: float) -> TorqueParams:
        return replace(self, **{k: getattr(self, k) * v for k, v in factors.items()})


def torque_terms(x: np.ndarray, p: TorqueParams):
    """Mass matrix entries and the non-input forces h of M q̈ = τ + h, batched over x[..., 4].

    Controllers (partial feedback linearisation) and the derivative share this, so both see the same plant.
    The motor-inertia terms follow double_pendulum's ``DoublePendulumPlant``: M11 += (gr² + 1) Ir,
    M12 −= gr Ir, M22 += gr² Ir.
    """
    th1, th2, dth1, dth2 = np.moveaxis(np.asarray(x, dtype=float), -1, 0)
    q1 = th1 + np.pi
    c2, s2 = np.cos(th2), np.sin(th2)
    m11 = p.I1 + p.I2 + p.m2 * p.l1**2 + 2 * p.m2 * p.l1 * p.r2 * c2 + (p.gr**2 + 1) * p.Ir
    m12 = p.I2 + p.m2 * p.l1 * p.r2 * c2 - p.gr * p.Ir
    m22 = p.I2 + p.gr**2 * p.Ir
    coupling = p.m2 * p.l1 * p.r2 * s2
    # gravity torque −∂V/∂q with V = −m1 g r1 cos q1 − m2 g (l1 cos q1 + r2 cos(q1 + q2))
    g1 = -p.m1 * p.g * p.r1 * np.sin(q1) - p.m2 * p.g * (p.l1 * np.sin(q1) + p.r2 * np.sin(q1 + th2))
    g2 = -p.m2 * p.g * p.r2 * np.sin(q1 + th2)
    f1 = p.b1 * dth1 + p.cf1 * np.arctan(100 * dth1)
    f2 = p.b2 * dth2 + p.cf2 * np.arctan(100 * dth2)
    h1 = coupling * (2 * dth1 * dth2 + dth2**2) + g1 - f1
    h2 = -coupling * dth1**2 + g2 - f2
    return m11, m12, m22, h1, h2


def torque_derivative(
    x: np.ndarray, tau1: np.ndarray | float, p: TorqueParams, tau2: np.ndarray | float = 0.0
) -> np.ndarray:
    """ẋ for a torque on joint 1 (joint 2 passive), in dexray's upright-zero convention.

    The double_pendulum equations use q1 = θ1 + π (hanging at zero); gravity terms flip sign accordingly.
    ``tau2`` is an external torque on the passive joint (the leaderboard's perturbation pulses hit both
    joints).
    Parameter fields may be arrays broadcasting against x[..., 0], one plant per batch row.
    """
    x = np.asarray(x, dtype=float)
    m11, m12, m22, h1, h2 = torque_terms(x, p)
    rhs1 = np.asarray(tau1, dtype=float) + h1
    rhs2 = np.asarray(tau2, dtype=float) + h2
    det = m11 * m22 - m12 * m12
    ddth1 = (m22 * rhs1 - m12 * rhs2) / det
    ddth2 = (m11 * rhs2 - m12 * rhs1) / det
    return np.stack([x[..., 2], x[..., 3], ddth1, ddth2], axis=-1)


def tip_height(x: np.ndarray, p: TorqueParams) -> np.ndarray:
    """End-effector height above the base [m]; the leaderboard's "height" success test uses 0.9 (l1 + l2)."""
    x = np.asarray(x, dtype=float)
    return p.l1 * np.cos(x[..., 0]) + p.l2 * np.cos(x[..., 0] + x[..., 1])


def rk4_step(deriv, x: np.ndarray, u, dt: float, params) -> np.ndarray:
    """One classical RK4 step ("ode4") with u held (zero-order hold)."""
    k1 = deriv(x, u, params)
    k2 = deriv(x + 0.5 * dt * k1, u, params)
    k3 = deriv(x + 0.5 * dt * k2, u, params)
    k4 = deriv(x + dt * k3, u, params)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def accel_rk4(x: np.ndarray, u, dt: float, p: AccelParams, substeps: int = 1) -> np.ndarray:
    """``substeps`` RK4 steps of :func:`accel_derivative` with u held, fused for batched speed.

    θ̈1 = u is constant over a step, so the θ1, θ̇1 stages are written out; the result equals ``rk4_step``
    to rounding. Envs step with this; the reference form stays in ``accel_derivative``.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    h3 = p.m2 * p.l2**2 + p.I2
    G, H, C, F = p.g * p.m2 * p.l2 / h3, p.m2 * p.L1 * p.l2 / h3, p.c / h3, p.coulomb / h3
    th1, th2, w1, w2 = x[..., 0], x[..., 1], x[..., 2], x[..., 3]

    def acc2(t1, t2, v1, v2):
        return (
            G * np.sin(t1 + t2)
            - H * np.sin(t2) * v1 * v1
            - C * v2
            - F * np.tanh(v2 / 1e-2)
            - (1 + H * np.cos(t2)) * u
        )

    half = 0.5 * dt
    for _ in range(substeps):
        w1b, w1d = w1 + half * u, w1 + dt * u
        k1 = acc2(th1, th2, w1, w2)
        v2 = w2 + half * k1
        k2 = acc2(th1 + half * w1, th2 + half * w2, w1b, v2)
        v3 = w2 + half * k2
        k3 = acc2(th1 + half * w1b, th2 + half * v2, w1b, v3)
        v4 = w2 + dt * k3
        k4 = acc2(th1 + dt * w1b, th2 + dt * v3, w1d, v4)
        th1 = th1 + dt / 6.0 * (w1 + 4.0 * w1b + w1d)
        th2 = th2 + dt / 6.0 * (w2 + 2.0 * v2 + 2.0 * v3 + v4)
        w1 = w1d
        w2 = w2 + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return np.stack([th1, th2, w1, w2], axis=-1)


def torque_rk4(x: np.ndarray, tau1, dt: float, p: TorqueParams, substeps: int = 1, tau2=0.0) -> np.ndarray:
    """``substeps`` RK4 steps of :func:`torque_derivative` with the torques held, fused for batched speed."""
    x = np.asarray(x, dtype=float)
    tau1, tau2 = np.asarray(tau1, dtype=float), np.asarray(tau2, dtype=float)
    a0 = p.I1 + p.I2 + p.m2 * p.l1**2 + (p.gr**2 + 1) * p.Ir
    a1 = p.m2 * p.l1 * p.r2
    a2 = p.I2 - p.gr * p.Ir
    m22 = p.I2 + p.gr**2 * p.Ir
    g1, g2 = (p.m1 * p.r1 + p.m2 * p.l1) * p.g, p.m2 * p.r2 * p.g  # sin(θ1 + π) = −sin θ1

    def acc(t1, t2, v1, v2):
        c2, s2 = np.cos(t2), np.sin(t2)
        s12 = np.sin(t1 + t2)
        m11, m12 = a0 + 2 * a1 * c2, a2 + a1 * c2
        cs = a1 * s2
        r1 = (
            tau1
            + cs * (2 * v1 * v2 + v2 * v2)
            + g1 * np.sin(t1)
            + g2 * s12
            - p.b1 * v1
            - p.cf1 * np.arctan(100 * v1)
        )
        r2 = tau2 - cs * v1 * v1 + g2 * s12 - p.b2 * v2 - p.cf2 * np.arctan(100 * v2)
        det = m11 * m22 - m12 * m12
        return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    th1, th2, w1, w2 = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
    half = 0.5 * dt
    for _ in range(substeps):
        a1_1, a2_1 = acc(th1, th2, w1, w2)
        v1b, v2b = w1 + half * a1_1, w2 + half * a2_1
        a1_2, a2_2 = acc(th1 + half * w1, th2 + half * w2, v1b, v2b)
        v1c, v2c = w1 + half * a1_2, w2 + half * a2_2
        a1_3, a2_3 = acc(th1 + half * v1b, th2 + half * v2b, v1c, v2c)
        v1d, v2d = w1 + dt * a1_3, w2 + dt * a2_3
        a1_4, a2_4 = acc(th1 + dt * v1c, th2 + dt * v2c, v1d, v2d)
        th1 = th1 + dt / 6.0 * (w1 + 2.0 * v1b + 2.0 * v1c + v1d)
        th2 = th2 + dt / 6.0 * (w2 + 2.0 * v2b + 2.0 * v2c + v2d)
        w1 = w1 + dt / 6.0 * (a1_1 + 2.0 * a1_2 + 2.0 * a1_3 + a1_4)
        w2 = w2 + dt / 6.0 * (a2_1 + 2.0 * a2_2 + 2.0 * a2_3 + a2_4)
    return np.stack([th1, th2, w1, w2], axis=-1)


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap to [−π, π)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def target_state(tau: float) -> np.ndarray:
    """The upright equilibrium for target τ (Table 3): θ1* = τ, θ2* = −τ."""
    return np.array([tau, -tau, 0.0, 0.0])


OBS_NAMES = ["sin_th1", "cos_th1", "sin_th2", "cos_th2", "dth1", "dth2", "target"]


def observation(x: np.ndarray, tau: np.ndarray | float) -> np.ndarray:
    """The seed's 7-D observation ``[sin θ1, cos θ1, sin θ2, cos θ2, θ̇1, θ̇2, τ]`` for states ``[..., 4]``."""
    x = np.asarray(x, dtype=np.float32)
    tau = np.broadcast_to(np.asarray(tau, dtype=np.float32), x.shape[:-1])
    th1, th2, dth1, dth2 = np.moveaxis(x, -1, 0)
    return np.stack([np.sin(th1), np.cos(th1), np.sin(th2), np.cos(th2), dth1, dth2, tau], axis=-1)


def state_from_observation(obs: np.ndarray) -> np.ndarray:
    """The inverse of ``observation``: states ``[..., 4]`` (angles in [−π, π]) from 7-D observations."""
    obs = np.asarray(obs, dtype=float)
    th1, th2 = np.arctan2(obs[..., 0], obs[..., 1]), np.arctan2(obs[..., 2], obs[..., 3])
    return np.stack([th1, th2, obs[..., 4], obs[..., 5]], axis=-1)
