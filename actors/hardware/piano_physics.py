"""The "real" piano: a second MuJoCo instance of the piano scene with a deliberate sim-to-real gap.

The gap (digest §8.3, the sources the paper names: controller mismatch, key-press dynamics, systematic
lateral misalignment from hand size):

* per-finger lateral calibration offsets: each lateral joint's encoder zero is off by a fraction of a key
  width (converted to an angle through that finger's lateral reach). The hand servos to *encoder* angles, so
  proprioception looks perfect while the fingertip lands beside the key; only MIDI shows the error;
* PD gain and damping mismatch of the finger servos (``kp_scale``, ``dampratio``);
* command latency: a hand command takes effect ``latency_ticks`` 80 Hz ticks after it arrives;
* key dynamics: stiffer key springs and a deeper activation point (the MIDI keyboard registers a key only
  when it is pressed further than the simulator's 0.5° threshold);
* a different physics step (1/240 s, three per 80 Hz tick, against the simulator's 5 ms), small reset
  noise on the finger joints and encoder noise.

The hands take 80 Hz position commands (``tick``); the keyboard reports MIDI-like note events, with a
velocity from the key's speed at onset. ``PianoGap.ideal()`` removes every deliberate difference (the
physics step and the 80 Hz interpolation upstream remain), for checking that the rig reproduces the sim.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from dexray.assets.piano import hands
from dexray.assets.piano.keyboard import ACTIVATION_MARGIN, KEY_STIFFNESS, MIDI_LOW, WHITE_PITCH, KeyParams
from dexray.assets.piano.scene import Scene, SceneParams, build_scene

TICK_HZ = 80
TICKS_PER_STEP = 8  # 10 Hz policy → 80 Hz hand commands
PHYSICS_DT = 1.0 / 240.0
USED_FINGERS = ("index", "middle", "ring")


def lateral_reach(finger: str) -> float:
    """Horizontal distance from a finger's lateral joint to its tip at the nominal pose [m]."""
    base, _ = hands._base(finger)
    tip = hands.planar_tip(finger, **hands.nominal_pose(finger))
    return float(np.hypot(*(tip - base)[:2]))


@dataclass(frozen=True)
class PianoGap:
    """What differs between the rig and the simulator (module doc). Offsets are in key widths (23.5 mm)."""

    lateral_offsets: tuple[float, ...] | None = None  # (10,) per finger id, + = towards +y; None: drawn
    offset_range: tuple[float, float] = (0.65, 0.9)  # |offset| drawn for index/middle/ring, random sign
    kp_scale: float = 0.7
    dampratio: float = 0.7
    latency_ticks: int = 2
    key_stiffness_scale: float = 2.0
    activation_margin: float = 0.5 * ACTIVATION_MARGIN  # rad below full travel at which MIDI registers
    physics_dt: float = PHYSICS_DT
    reset_noise: float = 0.005  # rad, uniform on every finger joint at reset
    encoder_noise: float = 0.001  # rad, Gaussian on the reported joint angles
    seed: int = 0  # draws the offsets

    @classmethod
    def ideal(cls) -> PianoGap:
        return cls(
            lateral_offsets=(0.0,) * 10,
            kp_scale=1.0,
            dampratio=1.0,
            latency_ticks=0,
            key_stiffness_scale=1.0,
            activation_margin=ACTIVATION_MARGIN,
            reset_noise=0.0,
            encoder_noise=0.0,
        )

    def offsets_keys(self) -> np.ndarray:
        """(10,) lateral offsets in key widths."""
        if self.lateral_offsets is not None:
            out = np.asarray(self.lateral_offsets, dtype=float)
            if out.shape != (10,):
                raise ValueError(f"lateral_offsets needs 10 values (one per finger), not {out.shape}")
            return out
        rng = np.random.default_rng(self.seed)
        out = np.zeros(10)
        for fid in range(10):
            if hands.finger_of(fid)[1] in USED_FINGERS:
                out[fid] = rng.choice([-1.0, 1.0]) * rng.uniform(*self.offset_range)
        return out

    def offsets_rad(self) -> np.ndarray:
        """(10,) lateral-joint calibration offsets [rad] that move each fingertip by its key-width offset."""
        keys = self.offsets_keys()
        reach = np.array([lateral_reach(hands.finger_of(f)[1]) for f in range(10)])
        return np.arcsin(np.clip(keys * WHITE_PITCH / reach, -1, 1))

    def scene_params(self) -> SceneParams:
        keys = KeyParams(
            stiffness=KEY_STIFFNESS * self.key_stiffness_scale, activation_margin=self.activation_margin
        )
        hp = replace(
            hands.HandParams(),
            finger_kp=hands.HandParams().finger_kp * self.kp_scale,
            finger_dampratio=self.dampratio,
        )
        return SceneParams(keys=keys, hands=hp, timestep=self.physics_dt)


@dataclass
class TickResult:
    events: list[tuple[str, int, int]] = field(default_factory=list)  # (kind, midi note, velocity)


class PianoRigPhysics:
    """The plant's physics: ``reset`` to a pose, then ``tick`` once per 80 Hz hand command."""

    def __init__(self, gap: PianoGap | None = None):
        self.gap = gap or PianoGap()
        self.scene: Scene = build_scene(self.gap.scene_params())
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.substeps = int(round(1.0 / (TICK_HZ * self.model.opt.timestep)))
        if abs(self.substeps * self.model.opt.timestep * TICK_HZ - 1.0) > 1e-9:
            raise ValueError(f"physics step {self.model.opt.timestep} must divide the 80 Hz tick")
        sc = self.scene
        self.lo, self.hi = sc.finger_range[:, 0], sc.finger_range[:, 1]
        self.offset = np.zeros(30)
        self.offset[0::3] = self.gap.offsets_rad()  # lateral joints are every third, finger-major
        self.line: deque = deque()
        self.active = np.zeros(88, dtype=bool)
        self.rng = np.random.default_rng(0)
        self.ticks = 0

    def reset(self, fingers: np.ndarray, wrist: np.ndarray, seed: int = 0) -> None:
        """Fingers at encoder angles ``fingers`` (30,) (+ reset noise), wrists at world ``wrist`` (4,)."""
        sc, d = self.scene, self.data
        self.rng = np.random.default_rng(seed)
        sc.reset_data(d, np.asarray(wrist, dtype=float).reshape(2, 2))
        q = np.asarray(fingers, dtype=float) + self.rng.uniform(-1, 1, 30) * self.gap.reset_noise
        true = np.clip(q + self.offset, self.lo, self.hi)
        d.qpos[sc.finger_qpos] = true
        d.ctrl[sc.finger_ctrl] = true
        mujoco.mj_forward(self.model, d)
        self.line = deque([(np.asarray(fingers, float), np.asarray(wrist, float))] * self.gap.latency_ticks)
        self.active = self._activation()
        self.ticks = 0

    def _activation(self) -> np.ndarray:
        return self.data.qpos[self.scene.key_qpos] >= self.scene.activation_angles

    def tick(self, fingers: np.ndarray, wrist: np.ndarray) -> list[tuple[str, int, int]]:
        """Apply one hand command (after the latency line), run 1/80 s; returns the MIDI note events."""
        sc, d = self.scene, self.data
        self.line.append((np.asarray(fingers, dtype=float), np.asarray(wrist, dtype=float)))
        f, w = self.line.popleft()
        d.ctrl[sc.finger_ctrl] = np.clip(f + self.offset, self.lo, self.hi)
        d.ctrl[sc.wrist_ctrl.ravel()] = (w.reshape(2, 2) - sc.home[:, :2]).ravel()
        mujoco.mj_step(self.model, d, nstep=self.substeps)
        now = self._activation()
        events = []
        on, off = np.flatnonzero(now & ~self.active), np.flatnonzero(self.active & ~now)
        if len(on):
            speed = np.abs(d.qvel[sc.key_dof[on]]) * sc.layout.max_angle.max() / sc.layout.max_angle[on]
            vel = np.clip(np.round(127 * speed / 1.5), 1, 127).astype(int)  # 1.5 rad/s of key travel = ff
            events += [("note_on", int(k) + MIDI_LOW, int(v)) for k, v in zip(on, vel)]
        events += [("note_off", int(k) + MIDI_LOW, 0) for k in off]
        self.active = now
        self.ticks += 1
        return events

    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Encoder angles (30,) (true − calibration offset + noise), velocities (30,), wrist slides (4,)."""
        sc, d = self.scene, self.data
        q = d.qpos[sc.finger_qpos] - self.offset
        if self.gap.encoder_noise > 0:
            q = q + self.rng.normal(0.0, self.gap.encoder_noise, 30)
        return q, d.qvel[sc.finger_dof].copy(), d.qpos[sc.wrist_qpos.ravel()].copy()
