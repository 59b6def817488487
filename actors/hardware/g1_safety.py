"""The G1 rig's safety node: what stands between a policy's delta actions and the robot's WBC.

Per action from the controller (in this order): a non-finite output (``valid`` false: JSON carries no NaN,
so the sender flags it) is a fault (stop); an action computed
from an observation less than ``min_action_interval_s`` of plant time after the previous one is a rate
violation (a controller flooding the WBC; the ``max_rate_violations``-th one stops the robot); every entry
is clipped to ±``action_limit`` (the env's delta range) and passed on as a `RigCommand`.

Per proprioception message: a non-finite entry is a fault; a pelvis tilt (from the IMU's projected
gravity) above ``tilt_limit_rad`` is a fall. Both stop the robot.

Watchdog (wall time, from the first command of an episode on): no camera frame for ``frame_timeout_s``
or no action for ``command_timeout_s`` stops the robot. A stop is one `RigCommand(stop=True)` with the
reason; then the node ignores actions until the next reset: it never replays or extrapolates stale
commands. `SafetyStatus` goes out on every change and every ``status_every_s``.
"""

from __future__ import annotations

import math
import queue
import time
from dataclasses import dataclass

import numpy as np

from dexray.actors.hardware.g1_messages import (
    CameraFrame,
    G1Keys,
    PolicyAction,
    Proprio,
    RigCommand,
    RigControl,
    SafetyStatus,
)
from dexray.cluster.bus import Inbox, Outbox

FAULTS = ("fall", "nan", "rate", "camera_watchdog", "command_watchdog")


@dataclass(frozen=True)
class SafetyConfig:
    rig: str = "g1"
    action_limit: float = 1.0
    min_action_interval_s: float = 0.05  # plant time; the policy acts every 0.1 s
    max_rate_violations: int = 3
    tilt_limit_rad: float = 0.5  # the env calls 0.6 rad a fall; stop before it
    frame_timeout_s: float = 1.5  # wall time without a camera frame (25 Hz nominal)
    command_timeout_s: float = 1.5  # wall time without an action (10 Hz nominal)
    status_every_s: float = 0.5


def tilt_of(proprio: np.ndarray) -> float:
    """Pelvis tilt from vertical, rad, from the proprio's projected gravity (g1_obs: entries 3:6)."""
    from dexray.actors.envs.g1_obs import PROPRIO_LAYOUT, slices

    g = np.asarray(proprio, dtype=float)[slices(PROPRIO_LAYOUT)["projected_gravity"]]
    n = float(np.linalg.norm(g))
    return math.acos(float(np.clip(-g[2] / n, -1.0, 1.0))) if n > 0 else math.pi


class G1SafetyNode:
    """The safety layer on the bus (module doc); ``setup(session)`` then ``run(stop)``."""

    def __init__(self, config: SafetyConfig = SafetyConfig()):
        self.config = config

    def setup(self, session) -> None:
        keys = G1Keys(self.config.rig)
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.cmd_out = Outbox(session, keys.command, RigCommand.codec, realtime=True, block=True)
        self.status_out = Outbox(session, keys.safety_status, SafetyStatus.codec, block=True)
        self.action_in = Inbox(PolicyAction.codec, lambda m, t: self.events.put(("action", m, t)))
        self.proprio_in = Inbox(Proprio.codec, lambda m, t: self.events.put(("proprio", m, t)))
        self.control_in = Inbox(RigControl.codec, lambda m, t: self.events.put(("control", m, t)))
        self.frame_in = Inbox(CameraFrame.codec, self._on_frame)
        self.action_in.subscribe(session, keys.action)
        self.proprio_in.subscribe(session, keys.proprio)
        self.control_in.subscribe(session, keys.control)
        self.frame_in.subscribe(session, keys.frame)

    def _on_frame(self, msg: CameraFrame, recv_ns: int) -> None:
        if msg.episode == self.episode:
            self.last_frame_ns = recv_ns

    # --- state -------------------------------------------------------------------------------------
    def _reset(self, episode: int) -> None:
        self.episode, self.stopped, self.reason, self.fault = episode, False, "", ""
        self.commands = self.clipped = self.violations = 0
        self.max_tilt = 0.0
        self.last_obs_time: float | None = None
        self.last_frame_ns = self.last_action_ns = 0
        self.in_episode = False

    def _age(self, ns: int, now: int) -> float:
        return (now - ns) / 1e9 if ns else -1.0

    def _status(self) -> None:
        now = time.time_ns()
        self.status_out.send(
            episode=self.episode,
            state="stopped" if self.stopped else "ok",
            reason=self.reason,
            fault=self.fault,
            commands=self.commands,
            clipped_entries=self.clipped,
            rate_violations=self.violations,
            max_tilt_rad=self.max_tilt,
            frame_age_s=self._age(self.last_frame_ns, now),
            command_age_s=self._age(self.last_action_ns, now),
        )
        self.last_status_ns = now

    def _stop(self, fault: str, reason: str) -> None:
        self.stopped, self.fault, self.reason = True, fault, reason
        self.stops += 1
        self.events_log.append({"episode": self.episode, "fault": fault, "reason": reason})
        self.cmd_out.send(episode=self.episode, obs_tick=-1, action=(), stop=True, reason=reason)
        self._status()

    # --- checks ------------------------------------------------------------------------------------
    def _on_action(self, msg: PolicyAction, recv_ns: int) -> None:
        cfg = self.config
        if self.stopped or msg.episode != self.episode:
            return
        self.last_action_ns, self.in_episode = recv_ns, True
        a = np.asarray(msg.action, dtype=float)
        if not msg.valid or not np.all(np.isfinite(a)):
            self._stop("nan", f"the controller sent a non-finite action (obs tick {msg.obs_tick})")
            return
        if (
            self.last_obs_time is not None
            and msg.obs_sim_time - self.last_obs_time < cfg.min_action_interval_s
        ):
            self.violations += 1
            gap = msg.obs_sim_time - self.last_obs_time
            if self.violations >= cfg.max_rate_violations:
                self._stop(
                    "rate",
                    f"{self.violations} actions came less than {cfg.min_action_interval_s:.3f} s of plant "
                    f"time after the previous one (last gap {gap:.3f} s)",
                )
                return
            self._status()
            return  # a flooding action is dropped, not applied
        self.last_obs_time = msg.obs_sim_time
        safe = np.clip(a, -cfg.action_limit, cfg.action_limit)
        self.clipped += int(np.count_nonzero(safe != a))
        self.cmd_out.send(
            episode=self.episode, obs_tick=msg.obs_tick, action=tuple(map(float, safe)), stop=False, reason=""
        )
        self.commands += 1

    def _on_proprio(self, msg: Proprio) -> None:
        if self.stopped or msg.episode != self.episode:
            return
        p = np.asarray(msg.proprio, dtype=float)
        if not msg.valid or not np.all(np.isfinite(p)):
            self._stop("nan", f"the robot reported non-finite proprioception (tick {msg.tick})")
            return
        tilt = tilt_of(p)
        self.max_tilt = max(self.max_tilt, tilt)
        if tilt > self.config.tilt_limit_rad:
            self._stop(
                "fall", f"the pelvis tilted {tilt:.2f} rad (limit {self.config.tilt_limit_rad:.2f}): a fall"
            )

    def _watchdog(self, now: int) -> None:
        cfg = self.config
        if self.stopped or not self.in_episode:
            return
        frame_age = self._age(self.last_frame_ns, now)
        if self.last_frame_ns == 0:
            frame_age = self._age(self.first_action_ns, now)
        if frame_age > cfg.frame_timeout_s:
            self._stop("camera_watchdog", f"the camera sent no frame for {frame_age:.1f} s")
        elif self._age(self.last_action_ns, now) > cfg.command_timeout_s:
            self._stop(
                "command_watchdog",
                f"the controller sent no action for {self._age(self.last_action_ns, now):.1f} s",
            )

    def run(self, stop) -> dict:
        cfg = self.config
        self._reset(-1)
        self.stops, self.events_log, self.last_status_ns, self.first_action_ns = 0, [], 0, 0
        while not stop.is_set():
            try:
                kind, msg, recv = self.events.get(timeout=0.02)
            except queue.Empty:
                kind = None
            if kind == "action":
                if not self.in_episode and msg.episode == self.episode:
                    self.first_action_ns = recv
                self._on_action(msg, recv)
            elif kind == "proprio":
                self._on_proprio(msg)
            elif kind == "control":
                if msg.command == "reset":
                    self._reset(msg.episode)
                    self._status()
                elif msg.command == "idle":
                    self.in_episode = False
            now = time.time_ns()
            if self.episode < 0:
                continue
            self._watchdog(now)
            if now - self.last_status_ns > cfg.status_every_s * 1e9:
                self._status()
        return {
            "stops": self.stops,
            "events": self.events_log,
            "action_inbox": self.action_in.stats(),
            "frame_inbox": self.frame_in.stats(),
            "proprio_inbox": self.proprio_in.stats(),
        }
