"""Model-based pendubot baselines: energy-pumping swing-up handing over to LQR balance.

Both plants share one idea. Link 2 is a pendulum hung from the tip of link 1; its energy about that
pivot, E = ½ J φ̇² + m g r (cos φ − 1) with φ = θ1 + θ2 the absolute link-2 angle, is zero exactly at the
upright with a still pivot. Moving the pivot changes E at the rate −φ̇ m L1 r (cos θ2 θ̈1 + sin θ2 θ̇1²),
so commanding θ̈1 ∝ E φ̇ cos θ2 pumps E towards zero (the Åström–Furuta law for a cart-pole, the cart here
moving on a circle), while a PD term parks link 1 at its target. Near the target a discrete LQR,
designed on the model linearised there, takes over; the hand-over uses the LQR's cost-to-go eᵀSe with
hysteresis, and a run that leaves the region goes back to swing-up.

On the acceleration plant (the seed's rig) θ̈1 is the input itself. On the C.1 torque plant the same θ̈1
command becomes a joint-1 torque by collocated partial feedback linearisation, clipped to the limit.

Every controller implements the interface the rig, the leaderboard and the policy wrapper share:
``reset(n)`` and ``__call__(x[n, 4], target[n]) -> u[n]`` in plant units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from dexray.actors.envs.pendubot_dynamics import (
    AccelParams,
    TorqueParams,
    accel_derivative,
    accel_rk4,
    target_state,
    torque_derivative,
    torque_terms,
    wrap_angle,
)


def linearise(deriv, params, x_eq: np.ndarray, u_eq: float = 0.0, eps: float = 1e-6):
    """Central-difference Jacobians (A, B) of ẋ = f(x, u) at an equilibrium."""
    x_eq = np.asarray(x_eq, dtype=float)
    A = np.zeros((4, 4))
    for i in range(4):
        d = np.zeros(4)
        d[i] = eps
        A[:, i] = (deriv(x_eq + d, u_eq, params) - deriv(x_eq - d, u_eq, params)) / (2 * eps)
    B = ((deriv(x_eq, u_eq + eps, params) - deriv(x_eq, u_eq - eps, params)) / (2 * eps))[:, None]
    return A, B


def discrete_lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, dt: float):
    """LQR for the zero-order-hold discretisation at the control period: returns (K, S), u = −K e.

    Q and R weigh ∫(eᵀQe + uᵀRu) dt, so they enter the per-step cost multiplied by dt and S approximates the
    continuous cost-to-go whatever the period: region thresholds on eᵀSe carry over between rates.
    """
    n, m = B.shape
    Q, R = Q * dt, R * dt
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * dt)
    Ad, Bd = E[:n, :n], E[:n, n:]
    S = solve_discrete_are(Ad, Bd, Q, R)
    K = np.linalg.solve(R + Bd.T @ S @ Bd, Bd.T @ S @ Ad)
    return K, S


def state_error(x: np.ndarray, target: np.ndarray) -> np.ndarray:
    """x − x*(τ) with both angles wrapped, batched."""
    e = np.asarray(x, dtype=float) - np.stack([target, -target, 0 * target, 0 * target], axis=-1)
    e[..., :2] = wrap_angle(e[..., :2])
    return e


@dataclass
class SwingUpGains:
    """Energy pumping and link-1 PD gains in θ̈1 units (rad/s²), plus the hand-over thresholds."""

    k_energy: float  # θ̈1 per (normalised energy × rad/s)
    pump_max: float  # cap on the pumping part, leaving headroom for the PD
    kp: float
    kd: float
    rho_in: float  # cost-to-go below which LQR takes over
    rho_out: float  # cost-to-go above which swing-up resumes
    energy_target: float = 0.0  # normalised pumping target; a little above 0 overshoots model error


class _EnergyLQR:
    """Shared switching logic; subclasses define the plant, the pendulum energy and the input map."""

    u_max: float

    def __init__(self, gains: SwingUpGains, Q: np.ndarray, R: np.ndarray, dt: float):
        self.gains, self.Q, self.R, self.dt = gains, np.asarray(Q, float), np.atleast_2d(R).astype(float), dt
        self._lqr: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self.balancing = np.zeros(0, dtype=bool)

    slew: float | None = None  # output rate limit [input units / s]

    def reset(self, n: int) -> None:
        self.balancing = np.zeros(n, dtype=bool)
        self.u_last = np.zeros(n)

    def lqr(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """(K, S) for target τ, designed once and cached."""
        key = round(float(tau), 9)
        if key not in self._lqr:
            A, B = linearise(self._deriv, self.params, target_state(key), self._u_eq(key))
            self._lqr[key] = discrete_lqr(A, B, self.Q, self.R, self.dt)
        return self._lqr[key]

    def _gains_for(self, target: np.ndarray):
        keys, inv = np.unique(np.round(target, 9), return_inverse=True)
        Ks, Ss = zip(*(self.lqr(k) for k in keys), strict=True)
        return np.stack(Ks)[inv, 0], np.stack(Ss)[inv]

    def __call__(self, x: np.ndarray, target: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(np.asarray(x, dtype=float))
        target = np.broadcast_to(np.asarray(target, dtype=float), x.shape[:1])
        if self.balancing.shape != target.shape:
            self.reset(len(target))
        e = state_error(x, target)
        K, S = self._gains_for(target)
        cost = np.einsum("ni,nij,nj->n", e, S, e)
        g = self.gains
        self.balancing = np.where(self.balancing, cost < g.rho_out, cost < g.rho_in)
        u_lqr = self._u_eq(target) - np.einsum("ni,ni->n", K, e)
        u_swing = self.swing_up(x, e)
        u = np.clip(np.nan_to_num(np.where(self.balancing, u_lqr, u_swing)), -self.u_max, self.u_max)
        if self.slew is not None:
            step = self.slew * self.dt
            u = np.clip(u, self.u_last - step, self.u_last + step)
        self.u_last = u
        return u

    def _pump_accel(self, x: np.ndarray, e: np.ndarray, energy: np.ndarray) -> np.ndarray:
        """Desired θ̈1: pump link-2 energy towards its upright value and park link 1 at its target."""
        g = self.gains
        dphi = x[:, 2] + x[:, 3]
        pump = g.k_energy * (energy - g.energy_target) * dphi * np.cos(x[:, 1])
        pump = np.clip(pump, -g.pump_max, g.pump_max)
        return pump - g.kp * e[:, 0] - g.kd * x[:, 2]

    def _u_eq(self, tau):
        return 0.0 * np.asarray(tau, dtype=float)


class EnergyLQRAccel(_EnergyLQR):
    """Baseline for the seed's acceleration plant (u = θ̈1, rad/s²), all three targets."""

    def __init__(
        self,
        params: AccelParams = AccelParams(),
        dt: float = 0.01,
        u_max: float = 100.0,
        gains: SwingUpGains | None = None,
        Q=np.diag([10.0, 10.0, 1.0, 1.0]),
        R=0.01,
    ):
        self.params, self.u_max = params, u_max
        # tuned on the nominal plant and on ±10 % link-2 errors: all three targets succeed from noisy
        # hanging starts
        gains = gains or SwingUpGains(
            k_energy=60.0, pump_max=60.0, kp=25.0, kd=5.0, rho_in=20.0, rho_out=40.0
        )
        super().__init__(gains, Q, R, dt)

    @staticmethod
    def _deriv(x, u, p):
        return accel_derivative(x, u, p)

    def energy(self, x: np.ndarray) -> np.ndarray:
        """Link-2 energy about its pivot, normalised so hanging at rest is −1 and upright at rest is 0."""
        p = self.params
        J, mgr = p.m2 * p.l2**2 + p.I2, p.g * p.m2 * p.l2
        phi, dphi = x[:, 0] + x[:, 1], x[:, 2] + x[:, 3]
        return (0.5 * J * dphi**2 + mgr * (np.cos(phi) - 1.0)) / (2 * mgr)

    def swing_up(self, x, e):
        """The swing-up law alone (stateless; the hand-over to LQR is ``__call__``'s)."""
        return self._pump_accel(x, e, self.energy(x))


class EnergyLQRTorque(_EnergyLQR):
    """Baseline for the double_pendulum C.1 torque plant (u = joint-1 torque, N·m), target 0.

    ``dt`` is the period the controller is called at: the leaderboard calls every 2 ms.
    """

    def __init__(
        self,
        params: TorqueParams = TorqueParams(),
        dt: float = 0.002,
        gains: SwingUpGains | None = None,
        Q=np.diag([1.92, 1.92, 0.3, 0.3]),
        R=0.82,
        slew: float | None = None,
    ):
        self.params, self.u_max = params, params.torque_limit
        # tuned on the leaderboard (sim v2 and the full robustness battery); ``slew=100`` N·m/s trades
        # robustness for smoothness (sim v2 0.40 → 0.44, robustness v2 0.87 → 0.78)
        gains = gains or SwingUpGains(k_energy=60.0, pump_max=50.0, kp=20.0, kd=5.0, rho_in=4.0, rho_out=8.0)
        super().__init__(gains, Q, R, dt)
        self.slew = slew

    @staticmethod
    def _deriv(x, u, p):
        return torque_derivative(x, u, p)

    def energy(self, x: np.ndarray) -> np.ndarray:
        """Link-2 energy about its pivot (I2 is about the joint axis here), normalised as above."""
        p = self.params
        mgr = p.g * p.m2 * p.r2
        phi, dphi = x[:, 0] + x[:, 1], x[:, 2] + x[:, 3]
        return (0.5 * p.I2 * dphi**2 + mgr * (np.cos(phi) - 1.0)) / (2 * mgr)

    def swing_up(self, x, e):
        """The swing-up law alone (stateless; the hand-over to LQR is ``__call__``'s)."""
        v = self._pump_accel(x, e, self.energy(x))
        m11, m12, m22, h1, h2 = torque_terms(x, self.params)
        # collocated PFL: the torque that makes θ̈1 = v given the passive joint's row of M q̈ = τ + h
        return (m11 - m12**2 / m22) * v + m12 * h2 / m22 - h1


class LQRHold:
    """The upright LQR's catch for another controller, handed over inside its cost-to-go gate.

    A row whose state error e reaches eᵀSe < ``rho_in`` takes u = −K e until eᵀSe exceeds ``rho_out``
    (hysteresis); the other rows keep the caller's u. This is how the leaderboard's learned entries
    balance (SAC-LQR hands over at 1.1ρ). A low-gain design (large R) with a wide gate tolerates the
    robustness battery's 40 ms delay, which a learned balance does not. Designed for the C.1 plant's
    upright (target 0); rows with another target keep the caller's u.
    """

    def __init__(self, K, S, rho_in: float, rho_out: float, r: float | None = None):
        self.K, self.S = np.asarray(K, float).reshape(4), np.asarray(S, float).reshape(4, 4)
        if not 0.0 < rho_in <= rho_out:
            raise ValueError(f"LQR gate needs 0 < rho_in <= rho_out, not {rho_in}, {rho_out}")
        self.rho_in, self.rho_out, self.r = float(rho_in), float(rho_out), r
        self.balancing = np.zeros(0, dtype=bool)

    @classmethod
    def design(cls, r: float, rho_in: float, dt: float = 0.002, params: TorqueParams = TorqueParams()):
        """The baseline's Q, control weight ``r``, designed at the call period ``dt``; leaves at 2·rho_in."""
        K, S = EnergyLQRTorque(params=params, dt=dt, R=r).lqr(0.0)
        return cls(K, S, rho_in, 2.0 * rho_in, r=r)

    def to_meta(self) -> dict:
        return {
            "K": self.K.tolist(),
            "S": self.S.tolist(),
            "rho_in": self.rho_in,
            "rho_out": self.rho_out,
            "r": self.r,
        }

    @classmethod
    def from_meta(cls, meta: dict) -> LQRHold:
        return cls(meta["K"], meta["S"], meta["rho_in"], meta["rho_out"], meta.get("r"))

    def reset(self, n: int) -> None:
        self.balancing = np.zeros(n, dtype=bool)

    def __call__(self, x: np.ndarray, target: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(np.asarray(x, dtype=float))
        target = np.broadcast_to(np.asarray(target, dtype=float), x.shape[:1])
        if self.balancing.shape != target.shape:
            self.reset(len(target))
        e = state_error(x, target)
        cost = np.einsum("ni,ij,nj->n", e, self.S, e)
        inside = np.where(self.balancing, cost < self.rho_out, cost < self.rho_in) & (target == 0.0)
        self.balancing = inside
        return np.where(inside, -(e @ self.K), u)


def simulate_accel(
    controller,
    x0: np.ndarray,
    target: np.ndarray,
    seconds: float = 10.0,
    params: AccelParams = AccelParams(),
    dt: float = 1e-3,
    substeps: int = 10,
    u_max: float = 100.0,
):
    """Closed loop on the analytic acceleration plant as the env runs it (RK4, ZOH).

    Returns (t [T], X [T + 1, n, 4], U [T, n]).
    """
    x = np.array(np.atleast_2d(x0), dtype=float)
    target = np.broadcast_to(np.asarray(target, dtype=float), x.shape[:1]).copy()
    controller.reset(len(x))
    steps = int(round(seconds / (dt * substeps)))
    X, U = [x.copy()], []
    for _ in range(steps):
        u = np.clip(controller(x, target), -u_max, u_max)
        for _ in range(substeps):
            x = accel_rk4(x, u, dt, params)
        X.append(x.copy())
        U.append(u)
    return np.arange(steps) * dt * substeps, np.stack(X), np.stack(U)
