"""The default whole-body controller: a kinematic stepping gait with an *assisted* floating base.

What it is. The pelvis follows a reference pose integrated from the command (velocity in the heading
frame, yaw rate, height; acceleration-limited like a real WBC's response). The legs play a stepping gait
(`gait.StepGait`): stance feet stay fixed in the world, swing feet land where the base will be, and the
closed-form leg IK puts the pelvis at the reference pose relative to the feet, so the stance legs carry
the weight and push the body along through real foot contacts. Waist, arm and finger servos track the
command's targets directly, with a gravity feed-forward. Hands grasp through contacts and friction only.

What it simplifies, deliberately. There is no balance control: no centre-of-mass planning, no ZMP or
capture-point reasoning, no whole-body dynamics. Instead a 6-DoF spring-damper (`assets.g1.assist`)
pulls the pelvis towards the reference pose, which keeps an open-loop gait upright whatever the arms do.
That is an external wrench a real G1 does not have. Its magnitude is bounded (`ASSIST_LIMITS`) and
reported after every call in `diagnostics` (force N, torque N·m, running mean and max, and the mean
vertical force as a fraction of body weight), so nobody mistakes this for a balance controller. The
reference pose is leashed to the measured pelvis (`leash`), so a robot blocked by a table is not dragged
through it. Measured walking at 0.5 m/s (tests/test_g1_wbc.py): mean assist force ≈ 34 N (10 % of
the robot's weight), mean torque ≈ 23 N·m (mostly the roll moment of single support, which a real
robot handles by shifting its centre of pressure), vertical share ≈ 4 % of the weight: the legs carry
the robot, the assist balances it. Its job is to make the teacher's command interface behave like a
competent WBC (HOMIE in VIRAL) at thousands of physics steps per second on one CPU core, not to be one;
a learned WBC replaces it through `protocol.WholeBodyController` (see `learned.load_wbc_policy`).

Other simplifications: the robot does not collide with itself; the leg IK is exact for dexray's
procedural G1 and a few centimetres off on another G1 model (e.g. Menagerie's), which the assist
absorbs; `reset` starts in double support on the measured feet unless a `state()` saved with a
snapshot is `restore`d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from dexray.actors.wbc.command import DEFAULT_HEIGHT, FINGER_SLICE, UPPER_SLICE, WBCCommand, bounds
from dexray.actors.wbc.gait import GaitParams, StepGait, feet_to_joints
from dexray.actors.wbc.protocol import servo_limits, upper_body_ctrl
from dexray.assets.g1.assist import ASSIST_TARGET_BODY, assist_ids
from dexray.assets.g1.mapping import G1JointMap
from dexray.assets.g1.robot import SOLE_DEPTH
from dexray.cluster.errors import UserError


@dataclass(frozen=True)
class AssistedWBCConfig:
    """Response and safety limits of the assisted WBC (SI units)."""

    control_dt: float = 0.02
    accel_limit: tuple[float, float, float] = (1.0, 1.0, 2.5)  # vx, vy (m/s²), yaw rate (rad/s²)
    height_rate: float = 0.25  # m/s
    leash: tuple[float, float] = (0.10, 0.25)  # m, rad: reference kept this close to the measured pelvis
    moving_threshold: tuple[float, float] = (0.02, 0.05)  # m/s, rad/s: below both the gait may stand
    gait: GaitParams = field(default_factory=GaitParams)


def _yaw_of(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class AssistedWBC:
    """Default `WholeBodyController`: kinematic stepping gait + bounded base assist (see module doc)."""

    def __init__(self, config: AssistedWBCConfig = AssistedWBCConfig()):
        self.cfg = config
        self.control_dt = config.control_dt
        self.gait = StepGait(config.gait)
        self.diagnostics: dict[str, float] = {}

    # -- protocol -------------------------------------------------------------------------------
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.jmap = G1JointMap.from_model(model)
        ids = assist_ids(model)
        if ids is None:
            raise UserError("the assisted WBC needs the base-assist rig: build the scene with assist=True")
        self.assist = ids
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ASSIST_TARGET_BODY)
        self.mocap = int(model.body_mocapid[body])
        self.limits = servo_limits(self.jmap, model)
        leg = self.jmap.leg
        self._leg_act, self._leg_lo, self._leg_hi = (
            self.jmap.actuator_ids[leg],
            self.limits[0][leg],
            self.limits[1][leg],
        )
        self._dv = np.array(self.cfg.accel_limit) * self.control_dt
        kp, kv = model.actuator_gainprm[ids, 0], -model.actuator_biasprm[ids, 2]
        self.lead = np.divide(kv, kp, out=np.zeros_like(kp), where=kp > 0)
        self.weight = float(model.body_subtreemass[self.jmap.pelvis_body] * -model.opt.gravity[2])
        mujoco.mj_kinematics(model, data)
        pelvis = self.jmap.pelvis_body
        self.ref_xy = data.xpos[pelvis, :2].copy()
        self.ref_yaw = _yaw_of(data.xquat[pelvis])
        self.ref_h = float(np.clip(data.xpos[pelvis, 2], 0.5, 0.8))
        self.v_ref = np.zeros(3)
        self.gait.reset(*self._measured_feet(data))
        self._f_sum = self._t_sum = self._fz_sum = 0.0
        self._f_max = self._t_max = 0.0
        self._n = 0
        self._set_target(data)

    def __call__(self, command: WBCCommand, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        cfg, dt = self.cfg, self.control_dt
        vec = np.clip(command.to_vector(), *bounds())
        self._log(data)
        want = vec[:3]
        self.v_ref += np.clip(want - self.v_ref, -self._dv, self._dv)
        self.ref_h += min(max(vec[3] - self.ref_h, -cfg.height_rate * dt), cfg.height_rate * dt)
        c, s = math.cos(self.ref_yaw), math.sin(self.ref_yaw)
        vx, vy, wz = self.v_ref
        v_world = np.array([c * vx - s * vy, s * vx + c * vy])
        self.ref_xy = self.ref_xy + v_world * dt
        self.ref_yaw += wz * dt
        self._leash(data)
        lin, ang = cfg.moving_threshold
        moving = (
            max(math.hypot(vx, vy), math.hypot(want[0], want[1])) > lin or max(abs(wz), abs(want[2])) > ang
        )
        self.gait.anchor(*self._measured_feet(data))
        self.gait.update(dt, self.ref_xy, self.ref_yaw, v_world, wz, moving)
        sway, sway_rate = self.gait.sway()
        c, s = math.cos(self.ref_yaw), math.sin(self.ref_yaw)
        lateral = np.array([-s, c])
        self._set_target(data, sway * lateral)
        ctrl = data.ctrl.copy()
        # velocity feed-forward: the target body has no velocity, so the damper would otherwise drag
        ctrl[self.assist] = self.lead * np.array([vx, vy + sway_rate, 0.0, 0.0, 0.0, wz])
        # legs: put the pelvis at the reference pose (mid-way through the coming control period)
        mid_xy = self.ref_xy + 0.5 * dt * v_world + sway * lateral
        mid_yaw = self.ref_yaw + 0.5 * dt * wz
        cm, sm = math.cos(mid_yaw), math.sin(mid_yaw)
        rot = np.array([[cm, -sm, 0.0], [sm, cm, 0.0], [0.0, 0.0, 1.0]])
        legs = feet_to_joints(
            np.array([mid_xy[0], mid_xy[1], self.ref_h]), rot, self.gait.feet_pos, self.gait.feet_yaw
        )
        ctrl[self._leg_act] = np.clip(legs.reshape(-1), self._leg_lo, self._leg_hi)
        upper_body_ctrl(self.jmap, model, data, vec[UPPER_SLICE], vec[FINGER_SLICE], ctrl, self.limits)
        return ctrl

    # -- snapshots ------------------------------------------------------------------------------
    def state(self) -> dict:
        """The controller's internal state (base reference, smoothed command, gait phase and feet).

        Store it with a simulation snapshot and `restore` it after `reset` to resume mid-step exactly;
        without it, `reset` starts in double support on the measured feet.
        """
        return {
            "ref_xy": self.ref_xy.copy(),
            "ref_yaw": self.ref_yaw,
            "ref_h": self.ref_h,
            "v_ref": self.v_ref.copy(),
            "gait": self.gait.state(),
        }

    def restore(self, state: dict) -> None:
        """Resume from `state` (call `reset` on the restored simulation first)."""
        self.ref_xy = np.array(state["ref_xy"], dtype=float)
        self.ref_yaw, self.ref_h = float(state["ref_yaw"]), float(state["ref_h"])
        self.v_ref = np.array(state["v_ref"], dtype=float)
        self.gait.restore(state["gait"])

    # -- internals ------------------------------------------------------------------------------
    def _measured_feet(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Sole centres (below the ankle centres) and yaws of both feet."""
        feet = self.jmap.foot_bodies
        rot = data.xmat[list(feet)].reshape(2, 3, 3)
        return data.xpos[list(feet)] - rot[:, :, 2] * SOLE_DEPTH, np.arctan2(rot[:, 1, 0], rot[:, 0, 0])

    def _set_target(self, data: mujoco.MjData, offset=(0.0, 0.0)) -> None:
        data.mocap_pos[self.mocap] = [self.ref_xy[0] + offset[0], self.ref_xy[1] + offset[1], self.ref_h]
        data.mocap_quat[self.mocap] = [math.cos(self.ref_yaw / 2), 0.0, 0.0, math.sin(self.ref_yaw / 2)]

    def _leash(self, data: mujoco.MjData) -> None:
        pelvis = self.jmap.pelvis_body
        err = self.ref_xy - data.xpos[pelvis, :2]
        dist = math.hypot(err[0], err[1])
        if dist > self.cfg.leash[0]:
            self.ref_xy = data.xpos[pelvis, :2] + err * (self.cfg.leash[0] / dist)
        yaw_err = _wrap(self.ref_yaw - _yaw_of(data.xquat[pelvis]))
        if abs(yaw_err) > self.cfg.leash[1]:
            self.ref_yaw -= yaw_err - math.copysign(self.cfg.leash[1], yaw_err)

    def _log(self, data: mujoco.MjData) -> None:
        f = data.actuator_force[self.assist]
        force, torque = math.hypot(f[0], f[1], f[2]), math.hypot(f[3], f[4], f[5])
        self._n += 1
        self._f_sum += force
        self._t_sum += torque
        self._fz_sum += float(f[2])
        self._f_max, self._t_max = max(self._f_max, force), max(self._t_max, torque)
        self.diagnostics = {
            "assist_force": force,
            "assist_torque": torque,
            "assist_force_mean": self._f_sum / self._n,
            "assist_torque_mean": self._t_sum / self._n,
            "assist_force_max": self._f_max,
            "assist_torque_max": self._t_max,
            "assist_weight_fraction": self._fz_sum / self._n / self.weight,
        }


def default_command(**kw) -> WBCCommand:
    """The default standing command (arms forward, hands open), with fields overridden by `kw`."""
    kw.setdefault("height", DEFAULT_HEIGHT)
    return WBCCommand(**kw)
