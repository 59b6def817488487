"""The simulated LW-RCP pendubot's physics: two-link dynamics, the motor's PI speed loop and the encoders.

The seed trains on θ̈1 = u (only link 2's parameters matter). The rig instead closes the chain the
paper describes: u is integrated into a speed reference, a PI speed loop drives a torque-limited
motor, and the motor torque moves link 1 of the *full* two-link model (the digest's corrected
eq. 1-3). Everything that makes this rig differ from the training model lives in :class:`RigGap`.

Link 1 and the motor are not given by the seed; the defaults below are placeholders of plausible size
for a benchtop pendubot with a geared DC motor. With them the effective link-1 inertia seen by the
motor (link 2 free) is about 5.2e-3 kg m², so u = 100 rad/s² needs about 0.5 N m plus about 0.4 N m
of link-1 gravity torque, well inside the 3 N m limit. The speed loop is tuned from that nominal
inertia as a critically damped second-order loop; being type 2 it tracks the ramp that a constant u
makes in the speed reference with no steady-state error, so θ̈1 ≈ u within about 1/ω_n ≈ 7 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from dexray.actors.envs.pendubot_dynamics import AccelParams


@dataclass(frozen=True)
class RigGap:
    """The sim-to-real gap of the simulated rig: ``RigGap()`` is the default gap, ``RigGap.ideal()`` none."""

    # Actuator path: u -> ∫ -> speed reference -> PI -> torque limit -> motor -> link 1.
    ideal_actuator: bool = False  # True: link 1 follows θ̈1 = u exactly (the seed's training model)
    m1: float = 0.25  # link-1 mass [kg] (placeholder)
    l1: float = 0.07  # link-1 axis to link-1 COM [m] (placeholder)
    I1: float = 4.0e-4  # link-1 inertia about its COM [kg m^2] (placeholder)
    motor_inertia: float = 2.0e-3  # rotor + gearbox inertia reflected to link 1 [kg m^2] (placeholder)
    b1: float = 2.0e-3  # link-1 viscous friction incl. gearbox [N m s/rad]
    speed_loop_wn: float = 150.0  # PI speed-loop natural frequency [rad/s], damping 1
    torque_limit: float = 3.0  # motor torque limit at link 1 [N m]
    speed_limit: float = 30.0  # speed-reference limit [rad/s]
    u_limit: float = 100.0  # command limit |u| [rad/s^2] (the seed's actuator limit)
    # Link 2: the seed's Table 1, plus Coulomb friction the seed does not model.
    link2: AccelParams = field(default_factory=AccelParams)
    coulomb2: float = 2.0e-3  # link-2 Coulomb friction [N m] (~1% of the link's gravity torque)
    # Sensing.
    counts_per_rev: int = 4096  # encoder resolution, both joints; 0 = exact angles
    velocity_cutoff_hz: float = 50.0  # velocities = low-passed difference of encoder counts; 0 = exact
    velocity_noise: float = 0.01  # extra white noise on measured velocities [rad/s]
    angle_offsets: tuple[float, float] = (0.0, 0.0)  # encoder zero offsets [rad]
    # Transport (on top of the bus's own latency).
    sensor_delay_s: float = 0.001  # sampling -> state published
    command_delay_s: float = 0.001  # command received -> applied

    @classmethod
    def ideal(cls) -> RigGap:
        """No gap: θ̈1 = u, no Coulomb friction, exact sensing, no added delay (the paper-faithful case)."""
        return cls(
            ideal_actuator=True,
            coulomb2=0.0,
            counts_per_rev=0,
            velocity_cutoff_hz=0.0,
            velocity_noise=0.0,
            sensor_delay_s=0.0,
            command_delay_s=0.0,
        )

    def with_(self, **changes) -> RigGap:
        return replace(self, **changes)


class PendubotRigPhysics:
    """One simulated rig: true state ``x = [θ1, θ2, θ̇1, θ̇2]``, the drive and the encoders; no bus or clock."""

    def __init__(self, gap: RigGap, x0, dt: float, seed: int = 0) -> None:
        g, p = gap, gap.link2
        self.gap, self.dt = gap, dt
        self.x = [float(v) for v in x0]
        self.h1 = p.m2 * p.L1**2
        self.h2 = g.m1 * g.l1**2 + g.I1
        self.h3 = p.m2 * p.l2**2 + p.I2
        self.h4 = p.m2 * p.L1 * p.l2
        self.gh5 = p.g * (p.m2 * p.L1 + g.m1 * g.l1)
        self.gh6 = p.g * p.m2 * p.l2
        self.c2, self.cf2 = p.c, g.coulomb2
        j_eff = (
            g.motor_inertia + self.h1 + self.h2 + self.h3 + 2 * self.h4 - (self.h3 + self.h4) ** 2 / self.h3
        )
        self.kp = 2.0 * g.speed_loop_wn * j_eff
        self.ki = g.speed_loop_wn**2 * j_eff
        self.speed_ref = float(self.x[2])
        self.integral = 0.0
        self.torque = 0.0
        self.saturated = False
        self._rng = np.random.default_rng(seed)
        self._q = 2 * math.pi / g.counts_per_rev if g.counts_per_rev else 0.0
        self._alpha = (
            1.0 - math.exp(-2 * math.pi * g.velocity_cutoff_hz * dt) if g.velocity_cutoff_hz else 0.0
        )
        self._prev_angles: tuple[float, float] | None = None
        self._vel = [self.x[2], self.x[3]]

    # --- dynamics -----------------------------------------------------------------------------------------

    def _deriv(self, s, torque: float, u: float, push: float):
        th1, th2, w1, w2 = s
        c2, s2 = math.cos(th2), math.sin(th2)
        m12 = self.h3 + self.h4 * c2
        grav2 = self.gh6 * math.sin(th1 + th2)
        r2 = self.h4 * s2 * w1 * w1 - grav2 + self.c2 * w2 + self.cf2 * math.tanh(w2 / 1e-2)
        if self.gap.ideal_actuator:
            a1 = u
            a2 = (push - r2 - m12 * u) / self.h3
        else:
            m11 = self.h1 + self.h2 + self.h3 + 2 * self.h4 * c2 + self.gap.motor_inertia
            r1 = -self.h4 * s2 * (w2 * w2 + 2 * w1 * w2) - self.gh5 * math.sin(th1) - grav2 + self.gap.b1 * w1
            f1, f2 = torque + push - r1, push - r2  # an external torque on link 2 acts on both coordinates
            det = m11 * self.h3 - m12 * m12
            a1 = (self.h3 * f1 - m12 * f2) / det
            a2 = (m11 * f2 - m12 * f1) / det
        return (w1, w2, a1, a2)

    def step(self, u: float, push_torque: float = 0.0) -> None:
        """Advance one period with u (rad/s²) held: integrate into the speed reference, PI, RK4."""
        g, dt = self.gap, self.dt
        u = min(max(float(u), -g.u_limit), g.u_limit)
        push_torque = float(push_torque)
        if g.ideal_actuator:
            torque = 0.0
            self.speed_ref = self.x[2]
        else:
            self.speed_ref = min(max(self.speed_ref + u * dt, -g.speed_limit), g.speed_limit)
            err = self.speed_ref - self.x[2]
            raw = self.kp * err + self.ki * self.integral
            torque = min(max(raw, -g.torque_limit), g.torque_limit)
            self.saturated = torque != raw
            if not self.saturated:  # conditional integration: no wind-up while clipped
                self.integral += err * dt
        self.torque = torque
        s = self.x
        k1 = self._deriv(s, torque, u, push_torque)
        k2 = self._deriv([a + 0.5 * dt * b for a, b in zip(s, k1, strict=True)], torque, u, push_torque)
        k3 = self._deriv([a + 0.5 * dt * b for a, b in zip(s, k2, strict=True)], torque, u, push_torque)
        k4 = self._deriv([a + dt * b for a, b in zip(s, k3, strict=True)], torque, u, push_torque)
        self.x = [
            a + dt / 6.0 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)
        ]

    # --- sensing ------------------------------------------------------------------------------------------

    def measure(self) -> tuple[float, float, float, float]:
        """Encoder reading of the current state: quantised angles, filtered count-difference velocities."""
        g = self.gap
        angles = [self.x[0] + g.angle_offsets[0], self.x[1] + g.angle_offsets[1]]
        if self._q:
            angles = [round(a / self._q) * self._q for a in angles]
        if self._alpha:
            if self._prev_angles is not None:
                for i in range(2):
                    raw = (angles[i] - self._prev_angles[i]) / self.dt
                    self._vel[i] += self._alpha * (raw - self._vel[i])
            vel = list(self._vel)
        else:
            vel = [self.x[2], self.x[3]]
        self._prev_angles = (angles[0], angles[1])
        if g.velocity_noise:
            noise = self._rng.normal(0.0, g.velocity_noise, 2)
            vel = [vel[0] + noise[0], vel[1] + noise[1]]
        return angles[0], angles[1], vel[0], vel[1]
