"""The pendubot controller node: the PC side of the LW-RCP loop, running a controller at 100 Hz.

It subscribes to the encoder state and to the operator's target (entered in degrees, converted to
radians as in the paper; 0° until one arrives), and publishes u = θ̈1 in rad/s². A controller is any
object with ``reset(n)`` and ``__call__(x[n, 4], target[n]) -> u[n]`` in plant units; it sees the
angles wrapped to [−π, π), as the seed's policy was trained on. A PolicyBundle path is loaded inside
this process (``PolicyBundle.load(path).controller()``), so the driver never needs torch.

Triggering: ``"state"`` (default) runs on the first state of every control period of the plant's
clock (state seq // decimation increases), like a Simulink model sampled synchronously with its I/O
board; ``"timer"`` runs on this process's own 100 Hz clock with the newest state, like a separate
computer. A cycle is *missed* when one or more control periods pass without a command.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dexray.actors.envs.pendubot_dynamics import wrap_angle
from dexray.actors.hardware.pendubot_keys import PendubotKeys
from dexray.cluster.bus import Inbox, Outbox
from dexray.cluster.codecs import Command, EncoderState, Target


@dataclass(frozen=True)
class ControllerConfig:
    rig: str = "pendubot"
    rate_hz: float = 100.0
    plant_rate_hz: float = 1000.0  # for the state trigger's decimation
    trigger: str = "state"  # "state" or "timer"
    u_limit: float = 100.0  # the seed's actuator limit [rad/s^2]
    duration_s: float | None = None


def load_controller(controller_or_path: Any):
    """A controller object as is, or the controller of the PolicyBundle stored at a path."""
    if isinstance(controller_or_path, str | os.PathLike):
        from dexray.learners.bundle import PolicyBundle

        return PolicyBundle.load(Path(controller_or_path)).controller()
    if not (callable(controller_or_path) and hasattr(controller_or_path, "reset")):
        raise TypeError("a controller needs reset(n) and __call__(x, target), or pass a PolicyBundle path")
    return controller_or_path


def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else math.nan


class PendubotControllerNode:
    """The controller as a node: ``setup(session)`` then ``run(stop)``; see the module docstring."""

    def __init__(self, controller_or_path: Any, config: ControllerConfig = ControllerConfig()) -> None:
        if config.trigger not in ("state", "timer"):
            raise ValueError(f"trigger must be 'state' or 'timer', not {config.trigger!r}")
        self.spec, self.config = controller_or_path, config

    def setup(self, session) -> None:
        keys = PendubotKeys(self.config.rig)
        self.controller = load_controller(self.spec)
        if "torch" in sys.modules:  # one torch thread per node (DESIGN: performance habits)
            sys.modules["torch"].set_num_threads(1)
        self.decimation = max(1, round(self.config.plant_rate_hz / self.config.rate_hz))
        self.wake = threading.Event()
        self._last_period = -1
        self.state_in = Inbox(EncoderState.codec, self._on_state).subscribe(session, keys.state)
        self.target_in = Inbox(Target.codec).subscribe(session, keys.target)
        self.cmd_out = Outbox(session, keys.command, Command.codec, realtime=True)
        self.state_latency_ns: list[int] = []

    def _on_state(self, msg: EncoderState, recv_ns: int) -> None:
        if len(self.state_latency_ns) < 1_000_000:
            self.state_latency_ns.append(recv_ns - msg.stamp_ns)
        if self.config.trigger == "state":
            period = msg.seq // self.decimation
            if period > self._last_period:
                self._last_period = period
                self.wake.set()

    def _cycle(self, state: EncoderState) -> float:
        target = self.target_in.latest()
        tau = math.radians(target[0].degrees) if target else 0.0
        x = np.array([[state.theta1, state.theta2, state.dtheta1, state.dtheta2]])
        x[:, :2] = wrap_angle(x[:, :2])
        t = time.perf_counter()
        u = float(np.asarray(self.controller(x, np.array([tau])), dtype=float).reshape(-1)[0])
        compute_us = (time.perf_counter() - t) * 1e6
        if not math.isfinite(u):
            self.nonfinite += 1
            u = 0.0
        u = min(max(u, -self.config.u_limit), self.config.u_limit)
        self.cmd_out.send(
            u=u,
            state_seq=state.seq,
            state_stamp_ns=state.stamp_ns,
            target_rad=tau,
            compute_us=compute_us,
        )
        return compute_us

    def run(self, stop) -> dict:
        cfg = self.config
        self.controller.reset(1)
        self.nonfinite = 0
        compute_us: list[float] = []
        missed = cycles = 0
        last_seq = None
        period = 1.0 / cfg.rate_hz
        t0 = time.monotonic()
        end = None if cfg.duration_s is None else t0 + cfg.duration_s
        k = 0
        while not stop.is_set() and (end is None or time.monotonic() < end):
            if cfg.trigger == "state":
                if not self.wake.wait(0.05):
                    continue
                self.wake.clear()
            else:
                k += 1
                delay = t0 + k * period - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif -delay > period:
                    missed += int(-delay / period)
                    k += int(-delay / period)
            got = self.state_in.latest()
            if got is None:
                continue
            state = got[0]
            if cfg.trigger == "state" and last_seq is not None:
                missed += max(0, state.seq // self.decimation - last_seq // self.decimation - 1)
            last_seq = state.seq
            compute_us.append(self._cycle(state))
            cycles += 1
        comp = np.asarray(compute_us)
        lat_ms = np.asarray(self.state_latency_ns, dtype=float) / 1e6
        return {
            "cycles": cycles,
            "missed_cycles": missed,
            "compute_p50_us": _pct(comp, 50),
            "compute_p99_us": _pct(comp, 99),
            "state_latency_p50_ms": _pct(lat_ms, 50),
            "state_latency_p99_ms": _pct(lat_ms, 99),
            "nonfinite_u": self.nonfinite,
            "state_inbox": self.state_in.stats(),
            "target_inbox": self.target_in.stats(),
            "commands_sent": self.cmd_out.seq,
        }
