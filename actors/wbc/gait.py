"""A kinematic stepping gait and the closed-form leg inverse kinematics of dexray's G1.

`StepGait` keeps both feet as world-frame poses. A stance foot never moves (its target is re-anchored to
where the foot really is); a swing foot travels from where it lifted off to a landing pose predicted from
the commanded base motion (the foot's home pose under the base at the middle of its coming stance, so it
passes under the hip then), on a raised sine arc. With zero command and the feet home it stands still in
double support; after the command stops it takes at most `settle_steps` steps to bring the feet home.
`leg_ik` turns foot poses relative to the pelvis into the six leg joint angles of each leg: with the hip
axes meeting in a point and the ankle axes in another (see ``assets.g1.robot``), knee, ankle roll and
pitch follow from the hip–ankle vector in the foot frame and the hip angles from the remaining rotation
R_hip = R_foot · Rx(-ankle_roll) · Ry(-(ankle_pitch + knee)) = Ry(hip_pitch) · Rx(hip_roll) · Rz(hip_yaw).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexray.assets.g1.robot import HIP_OFFSET, SHIN_LENGTH, SOLE_DEPTH, THIGH_LENGTH

SIDES = ("left", "right")


def _rot_z(yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros(yaw.shape + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


def leg_ik(
    ankle_pos: np.ndarray, foot_rot: np.ndarray, thigh: float = THIGH_LENGTH, shin: float = SHIN_LENGTH
) -> np.ndarray:
    """Joint angles [2, 6] (hip pitch, roll, yaw, knee, ankle pitch, roll) for both legs.

    `ankle_pos` [2, 3] is the ankle centre relative to each hip centre and `foot_rot` [2, 3, 3] the foot
    orientation, both in the pelvis frame. Out-of-reach targets are pulled onto the reachable sphere.
    """
    r = np.einsum("nji,nj->ni", foot_rot, -ankle_pos)  # hip minus ankle, in the foot frame
    dist = np.sqrt(np.einsum("ni,ni->n", r, r))
    reach = 0.999 * (thigh + shin)
    scale = np.minimum(1.0, reach / np.maximum(dist, 1e-9))
    r *= scale[:, None]
    dist *= scale
    knee = np.arccos(np.clip((dist * dist - thigh * thigh - shin * shin) / (2 * thigh * shin), -1.0, 1.0))
    ankle_roll = np.arctan2(r[:, 1], r[:, 2])
    ankle_pitch = np.arctan2(-thigh * np.sin(knee), thigh * np.cos(knee) + shin) - np.arctan2(
        r[:, 0], np.hypot(r[:, 1], r[:, 2])
    )
    # hip rotation = R_foot · Rx(-ankle_roll) · Ry(-(ankle_pitch + knee)), written out
    cf, sf = np.cos(-ankle_roll), np.sin(-ankle_roll)
    b = -(ankle_pitch + knee)
    cb, sb = np.cos(b), np.sin(b)
    m = np.empty((r.shape[0], 3, 3))
    m[:, 0, 0], m[:, 0, 1], m[:, 0, 2] = cb, 0.0, sb
    m[:, 1, 0], m[:, 1, 1], m[:, 1, 2] = sf * sb, cf, -sf * cb
    m[:, 2, 0], m[:, 2, 1], m[:, 2, 2] = -cf * sb, sf, cf * cb
    hip = foot_rot @ m
    out = np.empty((r.shape[0], 6))
    out[:, 0] = np.arctan2(hip[:, 0, 2], hip[:, 2, 2])
    out[:, 1] = np.arcsin(np.clip(-hip[:, 1, 2], -1.0, 1.0))
    out[:, 2] = np.arctan2(hip[:, 1, 0], hip[:, 1, 1])
    out[:, 3], out[:, 4], out[:, 5] = knee, ankle_pitch, ankle_roll
    return out


HIPS = np.array(
    [[HIP_OFFSET[0], HIP_OFFSET[1], HIP_OFFSET[2]], [HIP_OFFSET[0], -HIP_OFFSET[1], HIP_OFFSET[2]]]
)


def feet_to_joints(
    pelvis_pos: np.ndarray, pelvis_rot: np.ndarray, feet_pos: np.ndarray, feet_yaw: np.ndarray
):
    """Leg joint angles [2, 6] putting flat soles at world `feet_pos` [2, 3] with yaw `feet_yaw` [2]."""
    foot_rot_world = _rot_z(feet_yaw)
    ankle_world = feet_pos + foot_rot_world @ np.array([0.0, 0.0, SOLE_DEPTH])
    ankle_pelvis = (ankle_world - pelvis_pos) @ pelvis_rot  # = R^T (p - pelvis)
    foot_rot_pelvis = pelvis_rot.T[None] @ foot_rot_world
    return leg_ik(ankle_pelvis - HIPS, foot_rot_pelvis)


@dataclass(frozen=True)
class GaitParams:
    """Timing and geometry of the stepping gait (seconds, metres)."""

    step_time: float = 0.36  # touchdown to touchdown
    double_support: float = 0.15  # fraction of a step with both feet down
    lift: float = 0.06  # swing apex above the floor
    stance_width: float = 0.125  # foot centre to the pelvis centre line
    home_tolerance: float = 0.04  # m: feet this close to home let the gait stand still
    home_yaw_tolerance: float = 0.10  # rad
    settle_steps: int = 3  # after the command stops, stand after at most this many steps
    sway: float = 0.015  # m: pelvis shift towards the stance foot at mid-step


class StepGait:
    """Foot placement state machine: stand (double support) or walk (alternating steps)."""

    def __init__(self, params: GaitParams = GaitParams()):
        self.p = params
        self.feet_pos = np.zeros((2, 3))
        self.feet_yaw = np.zeros(2)
        self.swing = -1  # index of the swinging foot, -1 when standing
        self.phase = 0.0  # time into the current step [s]
        self.settling = 0  # steps taken since the command stopped
        self._liftoff_pos = np.zeros(3)
        self._liftoff_yaw = 0.0

    def home(self, base_xy: np.ndarray, base_yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """Home poses of both feet under a base at `base_xy`, `base_yaw`."""
        off = np.array([[0.0, self.p.stance_width], [0.0, -self.p.stance_width]])
        c, s = np.cos(base_yaw), np.sin(base_yaw)
        xy = base_xy + off @ np.array([[c, s], [-s, c]])
        return np.column_stack([xy, np.zeros(2)]), np.full(2, base_yaw)

    def reset(self, feet_pos: np.ndarray, feet_yaw: np.ndarray) -> None:
        """Start standing (double support) on feet at `feet_pos` (z ignored: both down) and `feet_yaw`."""
        self.feet_pos = np.array(feet_pos, dtype=float)
        self.feet_pos[:, 2] = 0.0
        self.feet_yaw = np.array(feet_yaw, dtype=float)
        self.swing, self.phase, self.settling = -1, 0.0, 0

    _STATE = ("feet_pos", "feet_yaw", "swing", "phase", "settling", "_liftoff_pos", "_liftoff_yaw")

    def state(self) -> dict:
        """Everything `update` depends on, as plain copies (for snapshots)."""
        return {
            k: np.array(getattr(self, k)) if isinstance(getattr(self, k), np.ndarray) else getattr(self, k)
            for k in self._STATE
        }

    def restore(self, state: dict) -> None:
        for k in self._STATE:
            v = state[k]
            setattr(self, k, np.array(v, dtype=float) if isinstance(v, np.ndarray | list) else v)

    def _landing(self, base_xy, base_yaw, v_world, yaw_rate, side: int):
        """Where the swing foot should land: the foot's home pose under the base as predicted for the
        middle of its coming stance (touchdown to the next lift-off), so it passes under the hip then."""
        swing_time = self.p.step_time * (1.0 - self.p.double_support)
        ahead = 0.5 * (swing_time + 2.0 * self.p.step_time) - self.phase
        pos, yaw = self.home(base_xy + v_world * ahead, base_yaw + yaw_rate * ahead)
        return pos[side], yaw[side]

    def _far_from_home(self, base_xy, base_yaw) -> bool:
        pos, yaw = self.home(base_xy, base_yaw)
        d = np.linalg.norm(self.feet_pos[:, :2] - pos[:, :2], axis=1)
        dyaw = np.abs(np.angle(np.exp(1j * (self.feet_yaw - yaw))))
        return bool((d > self.p.home_tolerance).any() or (dyaw > self.p.home_yaw_tolerance).any())

    def update(self, dt: float, base_xy, base_yaw: float, v_world, yaw_rate: float, moving: bool) -> None:
        """Advance the gait by `dt` for a base at (`base_xy`, `base_yaw`) moving at `v_world`, `yaw_rate`."""
        base_xy, v_world = np.asarray(base_xy, float), np.asarray(v_world, float)
        if moving:
            self.settling = 0
        if self.swing < 0:
            if not (moving or (self.settling == 0 and self._far_from_home(base_xy, base_yaw))):
                return
            self.settling = 0 if moving else 1
            # first swing: the foot on the side of the motion leads, else the one further from home
            lateral = v_world @ np.array([-np.sin(base_yaw), np.cos(base_yaw)])
            if abs(yaw_rate) > 0.05 or abs(lateral) > 0.02:
                self.swing = 0 if (yaw_rate + lateral) > 0 else 1
            else:
                pos, _ = self.home(base_xy, base_yaw)
                self.swing = int(np.argmax(np.linalg.norm(self.feet_pos[:, :2] - pos[:, :2], axis=1)))
            self._start_step()
        self.phase += dt
        swing_time = self.p.step_time * (1.0 - self.p.double_support)
        if self.phase - dt < swing_time:  # in the air (the foot stays put once it has landed)
            target, target_yaw = self._landing(base_xy, base_yaw, v_world, yaw_rate, self.swing)
            s = min(self.phase / swing_time, 1.0)
            blend = 0.5 - 0.5 * np.cos(np.pi * s)
            self.feet_pos[self.swing, :2] = (1 - blend) * self._liftoff_pos[:2] + blend * target[:2]
            self.feet_pos[self.swing, 2] = self.p.lift * np.sin(np.pi * s)
            dyaw = np.angle(np.exp(1j * (target_yaw - self._liftoff_yaw)))
            self.feet_yaw[self.swing] = self._liftoff_yaw + blend * dyaw
        if self.phase >= self.p.step_time - 1e-9:
            self.feet_pos[self.swing, 2] = 0.0
            if not moving:
                self.settling += 1
            settle = self._far_from_home(base_xy, base_yaw) and self.settling < self.p.settle_steps
            if moving or settle:
                self.swing = 1 - self.swing
                self._start_step()
            else:
                self.swing, self.phase = -1, 0.0

    def sway(self) -> tuple[float, float]:
        """Lateral pelvis shift towards the stance foot (m, heading frame) and its rate (m/s).

        A half sine over each step, in the spirit of a linear-inverted-pendulum sway (the ZMP sits at
        y − (z/g)·ÿ). It is not planned from dynamics; measured, the 1.5 cm default lowers the assist's
        mean roll torque by under 10 %, so the lateral balance still comes mostly from the assist.
        """
        if self.swing < 0:
            return 0.0, 0.0
        side = -1.0 if self.swing == 0 else 1.0  # left swings → lean right (towards the stance foot)
        w = np.pi / self.p.step_time
        x = min(self.phase, self.p.step_time)
        return self.p.sway * side * np.sin(w * x), self.p.sway * side * w * np.cos(w * x)

    def anchor(self, feet_pos: np.ndarray, feet_yaw: np.ndarray) -> None:
        """Move the targets of the feet on the ground to where those feet really are.

        A servo lags, so a swing foot lands a little off its target, and a stance foot can creep; if
        the targets stayed put the stance legs would then fight the base reference through the floor.
        """
        swing_time = self.p.step_time * (1.0 - self.p.double_support)
        down = np.ones(2, dtype=bool)
        if self.swing >= 0 and self.phase < swing_time:
            down[self.swing] = False
        self.feet_pos[down, :2] = feet_pos[down, :2]
        self.feet_yaw[down] = feet_yaw[down]

    def _start_step(self) -> None:
        self.phase = 0.0
        self._liftoff_pos = self.feet_pos[self.swing].copy()
        self._liftoff_yaw = float(self.feet_yaw[self.swing])
