"""A scripted demonstrator for `dexray/G1PlacePick-v0`: privileged state in, the env's own actions out.

It stands in for VIRAL's 200 teleoperated demonstrations (a 2-core machine has no teleoperator). It reads
the env's ground truth (stage, targets, object and palm positions), decides a WBC command for the step and
returns the action that moves the env's accumulated command towards it (delta mode: the largest step the
action scale allows; absolute mode: the command itself), so everything it does is reachable through the
policy's interface. The right hand does all the work; the left arm stays tucked.

Per stage: walk — a P-controller on the stand pose in the heading frame, hand in a carry (or ready) pose;
preplace — the held object to `preplace_height` above its target; place — lower at 0.15 m/s, open the
hand at the table, back the palm off to the right and up; grasp — hand off the table edge, side-step to
the grasp stand pose, palm beside the object, in, close, lift; turn — clockwise on the spot (the object
sweeps away from the table), raising it to the carry height. Cartesian palm goals move at a bounded speed
and are turned into arm joint targets by damped least-squares IK (`actors.wbc.arm_ik`).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from dexray.actors.envs import g1_obs as L
from dexray.actors.envs.g1_task import GRASP, PLACE, PREPLACE, TURN, WALK, wrap
from dexray.actors.wbc.arm_ik import solve_arm_ik
from dexray.actors.wbc.command import UPPER_SLICE
from dexray.assets.g1.layout import HAND_JOINT_NAMES, UPPER_BODY_JOINT_NAMES, hand_closure
from dexray.assets.g1.objects import object_spec

_RIGHT_ARM = np.array(
    [UPPER_SLICE.start + UPPER_BODY_JOINT_NAMES.index(n) for n in L.ARM_NAMES if n.startswith("right")]
)
_LEFT_TUCK = {
    "left_shoulder_pitch_joint": 0.0,
    "left_shoulder_roll_joint": 0.25,
    "left_shoulder_yaw_joint": 0.0,
    "left_elbow_joint": -0.9,
    "left_wrist_roll_joint": 0.0,
    "left_wrist_pitch_joint": 0.0,
    "left_wrist_yaw_joint": 0.0,
}
_FINGER0 = 4 + len(UPPER_BODY_JOINT_NAMES)
_REACH_SEED = np.array([-0.2, -0.15, 0.0, 0.5, 0.0, 0.0, 0.0])  # right arm, forearm forward


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class ScriptedDemonstrator:
    """Call `reset(env)` after each `env.reset`, then `action = demo(env)` every step."""

    def __init__(
        self,
        palm_speed: float = 0.3,
        slow_speed: float = 0.15,
        walk_speed: float = 0.5,
        turn_rate: float = 0.8,
        grasp_inset: float = 0.5,
        max_lag: float = 0.03,
        turn_clearance: float = 0.30,
    ):
        self.max_lag, self.turn_clearance = max_lag, turn_clearance
        self.palm_speed, self.slow_speed = palm_speed, slow_speed
        self.walk_speed, self.turn_rate = walk_speed, turn_rate
        self.grasp_inset = grasp_inset  # palm site this fraction of the object radius inside its side
        self.m = None

    def reset(self, env) -> None:
        env = env.unwrapped
        self.m = env.model
        self.scratch = mujoco.MjData(env.model)
        self.stage = -1
        self.phase = ""
        self.phase_time = 0.0
        pel, yaw = env.pelvis_pose()
        self.goal_rel = _rot_z(yaw).T @ (env.palm() - pel)  # palm goal in the pelvis heading frame
        self.goal = env.palm()
        self.world_goal = False
        self.q_arm = env.command[_RIGHT_ARM].copy()
        self.closure = 1.0 if env.task.held >= 0 and env.task.stage != 2 else 0.0  # resumes a carry

    # -- helpers ----------------------------------------------------------------------------------
    def _ik(self, env, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """Right-arm angles for a palm pose: warm-started from the last solution, re-solved from a
        nominal reaching posture when that gets stuck (DLS can settle in a poor local minimum)."""
        q, err = solve_arm_ik(env.model, env.data, "right", pos, rot, q_init=self.q_arm, iters=30)
        if err > 0.01:
            q2, err2 = solve_arm_ik(env.model, env.data, "right", pos, rot, q_init=_REACH_SEED, iters=80)
            if err2 < err:
                q = q2
        return q

    def _set_phase(self, phase: str) -> None:
        if phase != self.phase:
            self.phase, self.phase_time = phase, 0.0

    def _move_goal(self, aim: np.ndarray, speed: float, dt: float) -> bool:
        """Move the palm goal towards world point `aim` (waiting while the palm lags it); True once
        there. The goal is kept relative to the pelvis heading frame, so it travels with a walking body."""
        if np.linalg.norm(self.palm - self.goal) > self.max_lag:
            return False
        step = aim - self.goal
        dist = float(np.linalg.norm(step))
        arrived = dist <= speed * dt
        goal = aim.copy() if arrived else self.goal + step * (speed * dt / dist)
        self.goal = goal
        self.goal_rel = self.frame.T @ (goal - self.pel)
        return arrived

    def _drive(self, env, xy: np.ndarray, yaw: float, deadband: float = 0.025) -> np.ndarray:
        pel, now = env.pelvis_pose()
        e = _rot_z(now).T[:2, :2] @ (np.asarray(xy) - pel[:2])
        eyaw = float(wrap(yaw - now))
        if np.linalg.norm(e) < deadband and abs(eyaw) < 0.05:
            return np.zeros(3)
        return np.array(
            [
                np.clip(1.2 * e[0], -0.3, self.walk_speed),
                np.clip(1.2 * e[1], -0.25, 0.25),
                np.clip(1.5 * eyaw, -self.turn_rate, self.turn_rate),
            ]
        )

    def _held_offset(self, env) -> np.ndarray:
        """Held object centre minus palm site in the heading frame, measured now (closed loop: a
        slipping object is still brought to its target)."""
        if env.task.held < 0:
            return np.zeros(3)
        _, yaw = env.pelvis_pose()
        return _rot_z(yaw).T @ (env.object_pos(env.task.held) - env.palm())

    def _body_goal(self, env, rel_xy, z: float) -> np.ndarray:
        pel, yaw = env.pelvis_pose()
        p = pel + _rot_z(yaw) @ np.array([rel_xy[0], rel_xy[1], 0.0])
        p[2] = z
        return p

    # -- the policy -------------------------------------------------------------------------------
    def __call__(self, env) -> np.ndarray:
        """This step's action: the one that moves the env's command towards `command_target`."""
        return self.to_action(env.unwrapped, self.command_target(env))

    def command_target(self, env) -> np.ndarray:
        """The full WBC command vector the demonstrator wants this step (advances its phase state: call
        once per step)."""
        env = env.unwrapped
        if self.m is not env.model:
            self.reset(env)
        t, dt = env.task, env.cfg.policy_dt
        if t.stage != self.stage:
            self.stage, self.phase, self.phase_time = t.stage, "", 0.0
        self.phase_time += dt
        tg = env.targets()
        pel, yaw = env.pelvis_pose()
        self.palm = env.palm()
        self.pel, self.frame = pel, _rot_z(yaw)
        # world-fixed palm goals at the table (so body sway does not move them), body-fixed otherwise
        world = t.stage in (PREPLACE, PLACE) or (t.stage == GRASP and self.phase not in ("", "clear", "step"))
        if not (world and self.world_goal):
            self.goal = pel + self.frame @ self.goal_rel
        self.world_goal = world
        base = np.zeros(3)
        table_h = env.layout.heights[t.table]
        heading = _rot_z(env.layout.table_yaw(t.table))
        held_base = env.slot_base[t.held] if t.held >= 0 else 0.0
        carry_z = env.layout.carry_height(held_base)
        if t.stage == WALK:
            base = self._drive(env, tg["stand_xy"], tg["stand_yaw"])
            if t.held >= 0:
                aim = self._body_goal(env, (0.30, -0.17), carry_z) - _rot_z(yaw) @ self._held_offset(env)
            else:
                aim = self._body_goal(env, (0.22, -0.22), table_h + 0.18)
            self._move_goal(aim, self.palm_speed, dt)
        elif t.stage == PREPLACE:
            self._move_goal(tg["preplace"] - _rot_z(yaw) @ self._held_offset(env), self.palm_speed, dt)
        elif t.stage == PLACE:
            obj = env.object_pos(t.held)
            if self.phase in ("", "lower"):
                self._set_phase("lower")
                aim = tg["place"] - _rot_z(yaw) @ self._held_offset(env) + np.array([0.0, 0.0, -0.01])
                self._move_goal(aim, self.slow_speed, dt)
                if obj[2] - tg["place"][2] < 0.006 or self.phase_time > 3.0:
                    self._set_phase("open")
            if self.phase == "open":
                self.closure = 0.0
                if self.phase_time > 0.5:
                    self._set_phase("retract")
                    self.retract = self.goal + heading @ np.array([-0.03, -0.07, 0.0])
            if self.phase == "retract" and self._move_goal(self.retract, self.slow_speed, dt):
                self.retract = self.retract + np.array([0.0, 0.0, 0.06])
        elif t.stage == GRASP:
            base = self._grasp(env, tg, heading, table_h, dt)
        elif t.stage == TURN:
            origin = env.layout.frames[t.table][0]
            gap = -(heading.T @ (pel - origin))[0]  # pelvis distance in front of the table edge
            if self.phase in ("", "back") and gap < self.turn_clearance:
                self._set_phase("back")  # step back first: the tucked left arm would sweep the table
                base = np.array([-0.25, 0.0, 0.0])
            else:
                self._set_phase("spin")
                err = float(wrap(tg["turn_yaw"] - yaw))
                rate = (
                    -self.turn_rate
                    if abs(err) > 0.4
                    else float(np.clip(1.5 * err, -self.turn_rate, self.turn_rate))
                )
                base = np.array([0.0, 0.0, rate])  # clockwise: the held object swings away from the table
            aim = self._body_goal(env, (0.30, -0.17), carry_z) - _rot_z(yaw) @ self._held_offset(env)
            self._move_goal(aim, self.palm_speed, dt)
        self.q_arm = self._ik(env, self.goal, _rot_z(yaw))
        q = self.q_arm
        want = env.command.copy()
        want[:3] = base
        want[_RIGHT_ARM] = q
        for name, value in _LEFT_TUCK.items():
            want[4 + UPPER_BODY_JOINT_NAMES.index(name)] = value
        for name, value in hand_closure("right", self.closure).items():
            want[_FINGER0 + HAND_JOINT_NAMES.index(name)] = value
        for name, value in hand_closure("left", 0.0).items():
            want[_FINGER0 + HAND_JOINT_NAMES.index(name)] = value
        return want

    def _grasp(self, env, tg, heading, table_h, dt) -> np.ndarray:
        t = env.task
        slot = t.grasp_object()
        obj = env.object_pos(slot)
        radius = _grasp_radius(env.slots[slot])
        stand_xy, stand_yaw = tg["stand_xy"], tg["stand_yaw"]
        pel, yaw = env.pelvis_pose()
        at_stand = np.linalg.norm(pel[:2] - stand_xy) < 0.04 and abs(wrap(yaw - stand_yaw)) < 0.08
        grasp_z = max(obj[2], table_h + env.layout.surface[t.table, t.grasp_spot] + 0.045)
        side = obj + heading @ np.array([0.0, -(radius + 0.07), 0.0])
        side[2] = grasp_z + 0.02
        if self.phase == "":
            self._set_phase("clear" if not t.bootstrap else "approach")
            self.closure = 0.0
        base = np.zeros(3)
        if self.phase == "clear":  # palm off the table, in front of its edge, above the top
            origin = env.layout.frames[t.table][0]
            local = heading.T @ (self.goal - origin)
            local[0], local[2] = min(local[0], -0.02), max(local[2], 0.10)
            edge = origin + heading @ local
            if self._move_goal(edge, self.palm_speed, dt) or self.phase_time > 1.5:
                self._set_phase("step")
        elif self.phase == "step":
            base = self._drive(env, stand_xy, stand_yaw, deadband=0.02)
            aim = self._body_goal(env, (0.12, -0.24), table_h + 0.12)
            self._move_goal(aim, self.palm_speed, dt)
            if at_stand:
                self._set_phase("approach")
        if self.phase == "approach":
            if self._move_goal(side, self.palm_speed, dt):
                self._set_phase("in")
        elif self.phase == "in":
            aim = obj + heading @ np.array([0.0, -(1.0 - self.grasp_inset) * radius, 0.0])
            aim[2] = grasp_z
            if self._move_goal(aim, self.slow_speed, dt) and self.phase_time > 0.3:
                self._set_phase("close")
        elif self.phase == "close":
            self.closure = 1.0
            if self.phase_time > 0.8:
                self._set_phase("lift")
                self.lift_aim = self.goal + np.array([0.0, 0.0, env.cfg.geometry.lift_height + 0.03])
        elif self.phase == "lift":
            self._move_goal(self.lift_aim, self.slow_speed, dt)
        return base

    @staticmethod
    def to_action(env, want: np.ndarray) -> np.ndarray:
        """The action that moves the env's command towards `want` (clipped to [−1, 1])."""
        idx = L.ACTION_COMMAND_INDEX
        if env.cfg.action_mode == "delta":
            a = (want[idx] - env.command[idx]) / L.ACTION_SCALE
        else:
            a = 2.0 * (want[idx] - env._lo[idx]) / (env._hi[idx] - env._lo[idx]) - 1.0
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def _grasp_radius(name: str) -> float:
    """Half-width of an object across the grasp (its main part's lateral extent)."""
    part = max(object_spec(name).parts, key=lambda p: p.mass)
    return float(part.size[0] if part.gtype != mujoco.mjtGeom.mjGEOM_BOX else max(part.size[0], part.size[1]))
