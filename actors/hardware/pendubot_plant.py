"""The pendubot plant node: the simulated LW-RCP rig stepping in real time and talking only over the bus.

Each period (1 kHz by default, 2 kHz like LW-RCP's maximum) the plant samples its encoders and
publishes the state (after the gap's sensor delay), applies the newest command it has received
(after the command delay; zero-order hold in between), runs the drive and integrates the physics.
The schedule is absolute (tick k is due at start + k/rate): a late tick runs as soon as it can and
the ticks after it catch up, so physics time keeps pace with wall time. A tick that starts more than
one period late is a *missed deadline*.

Watchdog: armed by the first valid command. When no valid command has arrived for
``watchdog_timeout_s`` the command is zeroed and the speed reference is driven to zero with time
constant ``stop_time_constant_s`` (a controlled stop: the PI loop stays on and brakes link 1, as a
drive does on a stop request, rather than letting an unpowered arm swing). A status message goes out
at once. The next valid command re-arms it. Malformed and out-of-order commands never reach the
drive (see :class:`~dexray.cluster.bus.Inbox`) and so cannot feed the watchdog.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from dexray.actors.hardware.pendubot_keys import PendubotKeys
from dexray.actors.hardware.pendubot_physics import PendubotRigPhysics, RigGap
from dexray.cluster.bus import Inbox, Outbox
from dexray.cluster.codecs import Command, EncoderState, MotorStatus, Push


@dataclass(frozen=True)
class PlantConfig:
    """Timing and safety settings of the plant node (the physical gap is in :class:`RigGap`)."""

    rig: str = "pendubot"
    rate_hz: float = 1000.0
    watchdog_timeout_s: float = 0.05
    stop_time_constant_s: float = 0.05
    status_rate_hz: float = 50.0
    x0: tuple[float, float, float, float] = (math.pi, 0.0, 0.0, 0.0)  # hanging at rest
    seed: int = 0
    duration_s: float | None = None  # stop by itself after this long; None: run until stopped
    truth_every: int = 10  # keep every n-th true state in the statistics
    max_backlog_s: float = 0.1  # further behind than this, the schedule is reset (counted as a stall)
    push_limit_nm: float = 1.0  # a push request is clipped to this torque and to 1 s


def _percentiles(values, qs=(50, 99)) -> list[float]:
    return [float(v) for v in np.percentile(values, qs)] if len(values) else [math.nan] * len(qs)


class PendubotPlantNode:
    """The plant as a node: ``setup(session)`` then ``run(stop)``; see the module docstring."""

    def __init__(self, config: PlantConfig = PlantConfig(), gap: RigGap | None = None) -> None:
        self.config, self.gap = config, gap or RigGap()

    def setup(self, session) -> None:
        cfg, keys = self.config, PendubotKeys(self.config.rig)
        self.dt = 1.0 / cfg.rate_hz
        self.physics = PendubotRigPhysics(self.gap, cfg.x0, self.dt, cfg.seed)
        self.state_out = Outbox(session, keys.state, EncoderState.codec, realtime=True)
        self.status_out = Outbox(session, keys.status, MotorStatus.codec)
        self.cmd_in = Inbox(Command.codec).subscribe(session, keys.command)
        self.push_in = Inbox(Push.codec).subscribe(session, keys.push)

    # --- one period -------------------------------------------------------------------------------------

    def _reset_counters(self) -> None:
        self.u_hold = 0.0
        self.armed = self.tripped = False
        self.trips = self.applied = self.pushes = self.missed = 0
        self.last_cmd_recv_ns = 0
        self.push_torque, self.push_end = 0.0, -1
        self.cmd_line: deque = deque()
        self.sensor_line: deque = deque()
        self.latency_ns: list[int] = []
        self.apply_ns: list[int] = []
        self.truth: list[tuple[float, ...]] = []

    def _publish_status(self, now_ns: int) -> None:
        ph = self.physics
        self.status_out.send(
            stamp_ns=now_ns,
            watchdog_tripped=self.tripped,
            watchdog_trips=self.trips,
            motor_torque_nm=ph.torque,
            torque_saturated=ph.saturated,
            speed_ref=ph.speed_ref,
            speed=ph.x[2],
            u_applied=0.0 if self.tripped else self.u_hold,
            cmd_accepted=self.cmd_in.accepted,
            cmd_malformed=self.cmd_in.malformed,
            cmd_out_of_order=self.cmd_in.out_of_order,
            missed_deadlines=self.missed,
        )

    def _tick(self, k: int, now_ns: int) -> None:
        cfg, ph = self.config, self.physics
        status_now = k % self.status_every == 0
        pushed = self.push_in.take()
        if pushed is not None:
            limit = cfg.push_limit_nm
            self.push_torque = min(max(pushed[0].torque_nm, -limit), limit)
            self.push_end = k + max(1, round(min(max(pushed[0].duration_s, 0.0), 1.0) / self.dt))
            self.pushes += 1
        got = self.cmd_in.take()
        if got is not None:
            msg, recv_ns = got
            self.cmd_line.append((recv_ns + self.cmd_delay_ns, msg))
            self.last_cmd_recv_ns, self.armed = recv_ns, True
        while self.cmd_line and self.cmd_line[0][0] <= now_ns:
            msg = self.cmd_line.popleft()[1]
            self.u_hold = msg.u
            self.applied += 1
            self.latency_ns.append(now_ns - msg.state_stamp_ns)
            self.apply_ns.append(now_ns)
            if self.tripped:
                self.tripped, status_now = False, True
        if self.armed and not self.tripped and now_ns - self.last_cmd_recv_ns > self.timeout_ns:
            self.tripped, status_now = True, True
            self.trips += 1
            self.cmd_line.clear()
        u = -ph.speed_ref / cfg.stop_time_constant_s if self.tripped else self.u_hold
        self.sensor_line.append((k + self.sensor_delay_steps, now_ns, ph.measure()))
        while self.sensor_line and self.sensor_line[0][0] <= k:
            _, stamp, (th1, th2, w1, w2) = self.sensor_line.popleft()
            self.state_out.send(stamp_ns=stamp, theta1=th1, theta2=th2, dtheta1=w1, dtheta2=w2)
        if status_now:
            self._publish_status(now_ns)
        if k % cfg.truth_every == 0:
            self.truth.append((k * self.dt, *ph.x))
        ph.step(u, self.push_torque if k < self.push_end else 0.0)

    # --- the real-time loop -----------------------------------------------------------------------------

    def run(self, stop) -> dict:
        cfg = self.config
        self._reset_counters()
        self.status_every = max(1, round(cfg.rate_hz / cfg.status_rate_hz))
        self.timeout_ns = int(cfg.watchdog_timeout_s * 1e9)
        self.cmd_delay_ns = int(self.gap.command_delay_s * 1e9)
        self.sensor_delay_steps = round(self.gap.sensor_delay_s * cfg.rate_hz)
        period_ns = round(1e9 / cfg.rate_hz)
        backlog_ns = int(cfg.max_backlog_s * 1e9)
        n_steps = None if cfg.duration_s is None else round(cfg.duration_s * cfg.rate_hz)
        lateness = np.zeros(1 << 16, dtype=np.int64)
        stalls, k = 0, 0
        t0 = time.monotonic_ns()
        while n_steps is None or k < n_steps:
            if k % 50 == 0 and stop.is_set():
                break
            due = t0 + k * period_ns
            now = time.monotonic_ns()
            if now < due:
                time.sleep((due - now) * 1e-9)
                now = time.monotonic_ns()
            late = now - due
            if late > period_ns:
                self.missed += 1
            if late > backlog_ns:
                stalls += 1
                t0 = now - k * period_ns
            if k >= len(lateness):
                lateness = np.concatenate([lateness, np.zeros_like(lateness)])
            lateness[k] = late
            self._tick(k, time.time_ns())
            k += 1
        self._publish_status(time.time_ns())
        return self._stats(k, lateness[:k], stalls)

    def _stats(self, steps: int, lateness: np.ndarray, stalls: int) -> dict:
        lat_ms = np.asarray(self.latency_ns, dtype=float) / 1e6
        intervals_ms = np.diff(np.asarray(self.apply_ns, dtype=float)) / 1e6
        p50, p99 = _percentiles(lat_ms)
        late_us = lateness / 1e3
        return {
            "steps": steps,
            "rate_hz": self.config.rate_hz,
            "missed_deadlines": self.missed,
            "stalls": stalls,
            "lateness_p50_us": _percentiles(late_us)[0],
            "lateness_p99_us": _percentiles(late_us)[1],
            "lateness_max_us": float(late_us.max()) if steps else math.nan,
            "lateness_std_us": float(late_us.std()) if steps else math.nan,
            "cmd_latency_p50_ms": p50,
            "cmd_latency_p99_ms": p99,
            "cmd_latency_ms": lat_ms,
            "cmd_interval_std_ms": float(intervals_ms.std()) if len(intervals_ms) else math.nan,
            "commands_applied": self.applied,
            "cmd_inbox": self.cmd_in.stats(),
            "push_inbox": self.push_in.stats(),
            "pushes_applied": self.pushes,
            "watchdog_trips": self.trips,
            "watchdog_tripped_at_end": self.tripped,
            "states_published": self.state_out.seq,
            "final_speed_ref": self.physics.speed_ref,
            "final_state": list(self.physics.x),
            "truth": np.asarray(self.truth, dtype=float),
        }
