"""The piano rig's safety layer: what stands between a policy's joint targets and the hands.

It stands in for the paper's PyRoki projection (digest §4): the piano is flat and fixed, so safety reduces to
a planar contact constraint plus self-collision. Per 10 Hz policy target, in this order:

1. joint limits: clip every finger target to its joint range;
2. residual bound: when the target comes with a base trajectory, clip it to base ± ``residual_bound``;
3. planar non-penetration: a fingertip whose forward-kinematics position lies below the plane
   ``plane_depth`` under the white keys' top is lifted onto it (flex-1 found by bisection);
4. self-collision: adjacent fingertips of one hand closer than two fingertip radii plus ``finger_gap`` are
   pushed apart by turning both lateral joints; the two hands' fingertips closer than that are counted.

Then the safe target is linearly interpolated from the previous one into 8 hand commands at 80 Hz.

``SafetyLayer`` is plain numpy (vectorised over the 10 fingers); ``PianoSafetyNode`` runs it on the bus with
the watchdogs: when the keyboard's MIDI stream (notes or its active-sensing heartbeat) falls silent, or the
controller stops sending targets in the middle of an episode, the node sends one protective stop (hold the
measured pose) and ignores targets until the next reset: it never replays or extrapolates stale commands.
"""

from __future__ import annotations

import queue
import time
from dataclasses import dataclass

import numpy as np

from dexray.actors.hardware.piano_messages import (
    HandCommand,
    JointState,
    MidiEvent,
    PianoKeys,
    PolicyTarget,
    RigControl,
    SafetyStatus,
)
from dexray.actors.hardware.piano_physics import TICKS_PER_STEP
from dexray.assets.piano import hands
from dexray.assets.piano.keyboard import WHITE_KEY_HEIGHT
from dexray.assets.piano.scene import Scene
from dexray.cluster.bus import Inbox, Outbox


@dataclass(frozen=True)
class SafetyConfig:
    rig: str = "piano"
    plane_depth: float = (
        0.012  # m below the white keys' top: 5 mm under a fully pressed key at the press point
    )
    residual_bound: tuple[float, float, float] = (0.15, 0.15, 0.15)  # rad: lateral, flex-1, flex-2
    finger_gap: float = 0.001  # m of clearance between adjacent fingertips beyond touching
    midi_timeout_s: float = 1.5  # wall time without any MIDI message (active sensing every 0.3 s)
    target_timeout_s: float = 10.0  # wall time without a target in the middle of an episode


class FingerKinematics:
    """Fingertip positions of both hands (10 fingers) from joint angles and wrist positions, vectorised."""

    def __init__(self, scene: Scene):
        self.scene = scene
        segs = np.array([hands._segments(hands.finger_of(f)[1]) for f in range(10)])  # (10, 4)
        self.l1, self.l2, self.l3, self.l4 = segs.T
        base = np.zeros((10, 3))
        yaw = np.zeros(10)
        for f in range(10):
            side, finger = hands.finger_of(f)
            b, y = hands._base(finger)
            s = 1.0 if side == "right" else -1.0
            base[f] = b * np.array([1.0, s, 1.0])
            yaw[f] = s * y
        self.base, self.yaw = base, yaw
        self.home = scene.home  # (2, 3) world wrist position at zero slide

    def tips(self, q: np.ndarray, wrist_world: np.ndarray) -> np.ndarray:
        """(..., 10, 3) world fingertips for joints ``q`` (..., 30) and world wrists (..., 4)."""
        q = np.asarray(q, dtype=float).reshape(*np.shape(q)[:-1], 10, 3)
        lat, a1 = q[..., 0], q[..., 1]
        a2 = a1 + q[..., 2]
        a3 = a2 + hands.DISTAL_ANGLE
        tip_len = self.l4 + hands.FINGER_RADIUS
        reach = self.l1 + self.l2 * np.cos(a1) + self.l3 * np.cos(a2) + tip_len * np.cos(a3)
        drop = self.l2 * np.sin(a1) + self.l3 * np.sin(a2) + tip_len * np.sin(a3)
        heading = self.yaw + lat
        local = self.base + np.stack([reach * np.cos(heading), reach * np.sin(heading), -drop], -1)
        w = np.asarray(wrist_world, dtype=float).reshape(*np.shape(wrist_world)[:-1], 2, 2)
        origin = np.concatenate([w, np.broadcast_to(self.home[:, 2:], (*w.shape[:-1], 1))], -1)  # (..., 2, 3)
        return local + np.repeat(origin, 5, axis=-2)


@dataclass
class SafetyCounts:
    joint_limit_clips: int = 0
    residual_clips: int = 0
    penetration_projections: int = 0
    collision_projections: int = 0
    hand_collisions: int = 0


class SafetyLayer:
    """``safe(target, wrist, base) -> safe target`` (module doc), counting what it changed."""

    def __init__(self, scene: Scene, config: SafetyConfig = SafetyConfig()):
        self.scene, self.config = scene, config
        self.kin = FingerKinematics(scene)
        self.lo, self.hi = scene.finger_range[:, 0], scene.finger_range[:, 1]
        self.z_plane = scene.layout.base_z + WHITE_KEY_HEIGHT - config.plane_depth
        self.bound = np.tile(np.asarray(config.residual_bound, dtype=float), 10)
        self.min_sep = 2 * hands.FINGER_RADIUS + config.finger_gap
        reach = []
        for f in range(10):
            b, _ = hands._base(hands.finger_of(f)[1])
            tip = hands.planar_tip(hands.finger_of(f)[1], **hands.nominal_pose(hands.finger_of(f)[1]))
            reach.append(np.hypot(*(tip - b)[:2]))
        self.reach = np.array(reach)
        self.counts = SafetyCounts()

    def reset_counts(self) -> None:
        self.counts = SafetyCounts()

    def safe(self, target: np.ndarray, wrist: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
        c = self.counts
        q = np.asarray(target, dtype=float).copy()
        if not np.all(np.isfinite(q)):
            q = np.where(np.isfinite(q), q, self.lo.clip(min=0.0) if base is None else base)
        clipped = np.clip(q, self.lo, self.hi)
        c.joint_limit_clips += int((clipped != q).sum())
        q = clipped
        if base is not None and len(base):
            b = np.asarray(base, dtype=float)
            bounded = np.clip(q, b - self.bound, b + self.bound)
            c.residual_clips += int((bounded != q).sum())
            q = np.clip(bounded, self.lo, self.hi)
        q = self._non_penetration(q, wrist)
        q = self._self_collision(q, wrist)
        return q

    def _non_penetration(self, q: np.ndarray, wrist: np.ndarray) -> np.ndarray:
        z = self.kin.tips(q, wrist)[:, 2]
        low = np.flatnonzero(z < self.z_plane)
        if not len(low):
            return q
        self.counts.penetration_projections += len(low)
        # flex-1 raises the tip monotonically over its range near the keys: bisect each low finger's flex-1
        lo = np.full(len(low), self.lo[3 * low + 1])
        hi = q[3 * low + 1].copy()
        trial = q.copy()
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            trial[3 * low + 1] = mid
            ok = self.kin.tips(trial, wrist)[low, 2] >= self.z_plane
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        q = q.copy()
        q[3 * low + 1] = lo
        return q

    def _self_collision(self, q: np.ndarray, wrist: np.ndarray) -> np.ndarray:
        q = q.copy()
        for _ in range(3):  # pushing one pair apart can close the next; a few passes settle it
            tips = self.kin.tips(q, wrist)
            moved = False
            for h in range(2):
                for a in range(5 * h, 5 * h + 4):  # keyboard-adjacent pairs: thumb-index … ring-pinky
                    b = a + 1
                    dy = tips[b, 1] - tips[a, 1]
                    gap = np.hypot(tips[b, 0] - tips[a, 0], dy)
                    if gap >= self.min_sep:
                        continue
                    need = self.min_sep - gap
                    sgn = 1.0 if dy >= 0 else -1.0
                    # + lateral moves a tip towards +y; push b along +sgn·y and a along −sgn·y
                    q[3 * b] += sgn * 0.5 * need / self.reach[b]
                    q[3 * a] -= sgn * 0.5 * need / self.reach[a]
                    moved = True
                    self.counts.collision_projections += 1
            q = np.clip(q, self.lo, self.hi)
            if not moved:
                break
        tips = self.kin.tips(q, wrist)
        d = np.linalg.norm(tips[:5, None, :2] - tips[None, 5:, :2], axis=-1)
        if d.min() < self.min_sep:
            self.counts.hand_collisions += 1
        return q


def interpolate(prev: np.ndarray, new: np.ndarray, n: int = TICKS_PER_STEP) -> np.ndarray:
    """(n, D) commands moving linearly from ``prev`` to ``new``; the last one is ``new``."""
    frac = (np.arange(1, n + 1) / n)[:, None]
    return prev[None] + frac * (np.asarray(new) - prev)[None]


class PianoSafetyNode:
    """The safety layer on the bus (module doc); ``setup(session)`` then ``run(stop)``."""

    def __init__(self, config: SafetyConfig = SafetyConfig()):
        self.config = config

    def setup(self, session) -> None:
        from dexray.actors.hardware.piano_physics import PianoGap
        from dexray.assets.piano.scene import build_scene

        keys = PianoKeys(self.config.rig)
        self.layer = SafetyLayer(build_scene(PianoGap().scene_params()), self.config)
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.cmd_out = Outbox(session, keys.command, HandCommand.codec, realtime=True, block=True)
        self.status_out = Outbox(session, keys.safety_status, SafetyStatus.codec, block=True)
        self.target_in = Inbox(PolicyTarget.codec, lambda m, t: self.events.put(("target", m, t)))
        self.control_in = Inbox(RigControl.codec, lambda m, t: self.events.put(("control", m, t)))
        self.state_in = Inbox(JointState.codec)
        self.midi_in = Inbox(MidiEvent.codec, self._on_midi)
        self.target_in.subscribe(session, keys.target)
        self.control_in.subscribe(session, keys.control)
        self.state_in.subscribe(session, keys.joint_state)
        self.midi_in.subscribe(session, keys.midi)
        self.last_midi_ns = 0

    def _on_midi(self, msg: MidiEvent, recv_ns: int) -> None:
        self.last_midi_ns = recv_ns

    def _status(self) -> None:
        c = self.layer.counts
        self.status_out.send(
            episode=self.episode,
            step=self.step,
            state="stopped" if self.stopped else "ok",
            reason=self.reason,
            joint_limit_clips=c.joint_limit_clips,
            residual_clips=c.residual_clips,
            penetration_projections=c.penetration_projections,
            collision_projections=c.collision_projections,
            hand_collisions=c.hand_collisions,
        )

    def _stop(self, reason: str) -> None:
        """One protective stop: hold the measured pose (or the last safe target), then accept nothing."""
        self.stopped, self.reason = True, reason
        self.stops += 1
        got = self.state_in.latest()
        fingers = np.asarray(got[0].q) if got is not None else self.prev[:30]
        wrist = self.prev[30:]
        self.cmd_out.send(
            episode=self.episode,
            tick=-1,
            fingers=tuple(map(float, fingers)),
            wrist=tuple(map(float, wrist)),
            stop=True,
        )
        self._status()

    def _on_target(self, msg: PolicyTarget) -> None:
        if self.stopped or msg.episode != self.episode:
            return
        base = np.asarray(msg.base) if len(msg.base) else None
        wrist = np.asarray(msg.wrist, dtype=float)
        safe = self.layer.safe(np.asarray(msg.fingers), wrist, base)
        new = np.concatenate([safe, wrist])
        cmds = interpolate(self.prev, new)
        for k, c in enumerate(cmds):
            self.cmd_out.send(
                episode=self.episode,
                tick=TICKS_PER_STEP * msg.step + k,
                fingers=tuple(map(float, c[:30])),
                wrist=tuple(map(float, c[30:])),
                stop=False,
            )
        self.prev = new
        self.step = msg.step
        self.last_target_ns = time.time_ns()
        self.in_episode = True
        self.targets += 1
        self._status()

    def _on_control(self, msg: RigControl) -> None:
        if msg.command == "reset":
            self.episode, self.step = msg.episode, -1
            self.prev = np.concatenate([np.asarray(msg.fingers, float), np.asarray(msg.wrist, float)])
            self.stopped, self.reason, self.in_episode = False, "", False
            self.layer.reset_counts()
            self._status()
        elif msg.command == "idle":  # the episode is over: silence from the controller is expected
            self.in_episode = False

    def run(self, stop) -> dict:
        cfg = self.config
        self.episode, self.step, self.prev = -1, -1, np.zeros(34)
        self.stopped, self.reason, self.in_episode = False, "", False
        self.stops = self.targets = 0
        self.last_target_ns = time.time_ns()
        midi_timeout_ns, target_timeout_ns = int(cfg.midi_timeout_s * 1e9), int(cfg.target_timeout_s * 1e9)
        while not stop.is_set():
            try:
                kind, msg, _ = self.events.get(timeout=0.05)
            except queue.Empty:
                kind = None
            if kind == "target":
                self._on_target(msg)
            elif kind == "control":
                self._on_control(msg)
            now = time.time_ns()
            if self.stopped or self.episode < 0:
                continue
            if self.last_midi_ns and now - self.last_midi_ns > midi_timeout_ns:
                silent = (now - self.last_midi_ns) / 1e9
                self._stop(f"the keyboard sent no MIDI for {silent:.1f} s (no notes, no active sensing)")
            elif self.in_episode and now - self.last_target_ns > target_timeout_ns:
                self._stop(f"the controller sent no target for {(now - self.last_target_ns) / 1e9:.1f} s")
        return {
            "targets": self.targets,
            "stops": self.stops,
            "target_inbox": self.target_in.stats(),
            "midi_inbox": self.midi_in.stats(),
        }
