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

The fingertip grip is not rigid (MuJoCo's soft contacts let a held object creep down the fingers and
pivot while the body steps), which made 10 of the 12 failed cycles of the clean demonstrator (40 episodes):
a box or tall prism that arrived tilted, held near its top, toppled when set down. Hence, all closed loop
on measured state: the palm is rolled up under the carried object during the turn and walk (less creep),
stood back up before placing by a wrist correction measured from the object's tilt (`stand_up`), a
tilted object waits above its target until upright, and the hand opens once the object's lowest point
touches down (pressing on an object resting on an edge tips it over). A palm goal out of reach gives up
orientation before position, and a palm blocked for `max_stall` seconds has its goal re-seated.

An object wider across the grasp than the hand closes around (the 8 cm box) is held in a two-fingertip
pinch, a hinge: it swings ~28° about the palm normal as the palm unrolls, and the pinch creeps open over
seconds. Stood fully upright by a 28° wrist pitch, it landed flat, but once the surface carried it the
fingers turned it square to the palm again, past its 31° tipping angle, and it toppled (traced: seeds
10007, 10009; 7 of 46 box-episode cycles failed over seeds 10000-10029). For such objects the wrist's pitch
is held to half the tipping angle and lowering starts below three quarters of it (`_tilt_limits`): the box
lands and is turned within it, and settles, before the pinch opens.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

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
_CARRY_XY = (0.30, -0.17)  # held object relative to the pelvis while walking and turning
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
        carry_roll: float = 0.7,
        unroll_distance: float = 0.3,
        stand_up: bool = True,
        max_tilt_fix: float = 0.5,
        tilt_gate: float = 0.15,
        max_stall: float = 1.0,
        pinch_width: float = 0.075,
    ):
        self.pinch_width = pinch_width  # m: objects wider across the grasp are held in a fingertip pinch
        self.carry_roll, self.unroll_distance = carry_roll, unroll_distance
        self.stand_up, self.max_tilt_fix, self.tilt_gate = stand_up, max_tilt_fix, tilt_gate
        self.max_stall = max_stall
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
        self.stall = 0.0  # seconds the palm has lagged its goal by more than max_lag
        self.q_arm = env.command[_RIGHT_ARM].copy()
        self.closure = 1.0 if env.task.held >= 0 and env.task.stage != 2 else 0.0  # resumes a carry
        self.tilt_fix = np.zeros(3)  # world-frame rotation vector added to the palm's nominal orientation

    # -- helpers ----------------------------------------------------------------------------------
    def _ik(self, env, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """Right-arm angles for a palm pose: warm-started from the last solution, re-solved from a
        nominal reaching posture when that gets stuck (DLS can settle in a poor local minimum)."""
        q, err = solve_arm_ik(env.model, env.data, "right", pos, rot, q_init=self.q_arm, iters=30)
        if err > 0.01:
            q2, err2 = solve_arm_ik(env.model, env.data, "right", pos, rot, q_init=_REACH_SEED, iters=80)
            if err2 < err:
                q, err = q2, err2
        for weight in (0.1, 0.0) if err > 0.01 else ():
            # the palm pose is out of reach (low tables): give up orientation before position, warm-started
            # from the compromise so the arm moves on continuously (else the palm lags its goal for ever)
            q2, err2 = solve_arm_ik(
                env.model,
                env.data,
                "right",
                pos,
                rot if weight else None,
                q_init=q,
                iters=40,
                rot_weight=weight,
            )
            if err2 < err:
                q, err = q2, err2
            if err <= 0.01:
                break
        return q

    def _update_tilt_fix(self, env, yaw: float) -> None:
        """Closed loop on the held object's tilt: the palm rotation that would stand it upright now.

        The grip is not rigid (fingertip contacts let the object pivot while the body turns and walks); a
        tilted tall or flat-sided object lands on an edge and topples when the hand opens. The correction
        is measured from the object's and the palm's actual orientations, low-passed and bounded."""
        d, t = env.data, env.task
        z = d.xmat[env.slot_bodies[t.held]].reshape(3, 3)[:, 2]
        axis = np.cross(z, [0.0, 0.0, 1.0])
        s = float(np.linalg.norm(axis))
        angle = math.atan2(s, float(z[2]))
        align = Rotation.from_rotvec(axis / s * angle).as_matrix() if s > 1e-9 else np.eye(3)
        palm = d.site_xmat[env.palm_sites[1]].reshape(3, 3)
        want = Rotation.from_matrix(align @ palm @ _rot_z(yaw).T).as_rotvec()
        want[2] = 0.0  # tilt only: the palm's yaw stays the heading's
        self.tilt_fix = self.tilt_fix + 0.5 * (want - self.tilt_fix)
        n = float(np.linalg.norm(self.tilt_fix))
        cap, _ = self._tilt_limits(env.slots[t.held])
        if n > cap:
            self.tilt_fix *= cap / n

    def _tilt_limits(self, name: str) -> tuple[float, float]:
        """(wrist tilt correction bound, tilt a lowered object may have) for a held object.

        A pinched object (wider than `pinch_width` across the grasp) turns square to the palm once set
        down, so the palm's own tilt must be one it stands at: half its tipping angle. It is lowered once
        below three quarters of it (held in the hand until turned): waiting longer, the pinch creeps open."""
        if 2.0 * _grasp_radius(name) <= self.pinch_width:
            return self.max_tilt_fix, self.tilt_gate
        tip = _tipping_angle(name)
        return min(self.max_tilt_fix, 0.5 * tip), max(self.tilt_gate, 0.75 * tip)

    def _set_phase(self, phase: str) -> None:
        if phase != self.phase:
            self.phase, self.phase_time = phase, 0.0

    def _move_goal(self, aim: np.ndarray, speed: float, dt: float) -> bool:
        """Move the palm goal towards world point `aim` (waiting while the palm lags it); True once
        there. The goal is kept relative to the pelvis heading frame, so it travels with a walking body."""
        if np.linalg.norm(self.palm - self.goal) > self.max_lag:
            self.stall += dt
            if self.stall > self.max_stall:  # blocked (contact, out of reach): re-seat the goal at the palm
                self.goal, self.stall = self.palm.copy(), 0.0
                self.goal_rel = self.frame.T @ (self.goal - self.pel)
            return False
        self.stall = 0.0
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
                aim = self._body_goal(env, _CARRY_XY, carry_z) - _rot_z(yaw) @ self._held_offset(env)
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
                up = env.data.xmat[env.slot_bodies[t.held]].reshape(3, 3)[2, 2]
                gate = self._tilt_limits(env.slots[t.held])[1]
                level = env.slot_sphere[t.held] or math.acos(min(1.0, up)) < gate
                if level or self.phase_time > 2.0:  # a tilted object waits until the hand has stood it up
                    self._move_goal(aim, self.slow_speed, dt)
                # landed: centre at its resting height, or (tilted, centre high) the lowest corner on the
                # surface; pressing on then would tip it over
                surface = tg["place"][2] - env.slot_base[t.held]
                landed = obj[2] - tg["place"][2] < 0.006 or _lowest_point(env, t.held) - surface < 0.004
                if landed or self.phase_time > 5.0:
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
            aim = self._body_goal(env, _CARRY_XY, carry_z) - _rot_z(yaw) @ self._held_offset(env)
            self._move_goal(aim, self.palm_speed, dt)
        rot = _rot_z(yaw)
        far = t.stage == WALK and np.linalg.norm(pel[:2] - tg["stand_xy"]) > self.unroll_distance
        if self.carry_roll and t.held >= 0 and (t.stage == TURN or far):
            # palm turned up under the carried object: its weight then presses it into the palm instead of
            # hanging on the fingertips, which let it creep ~5 cm down the grip over a carry (a box slipped
            # out); measured on 6 box carries: 5.0 cm → 1.0 cm at 0.7 rad
            c, s_ = math.cos(self.carry_roll), math.sin(self.carry_roll)
            rot = rot @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s_], [0.0, s_, c]])
        if self.stand_up:
            placing = t.stage == PREPLACE or (t.stage == PLACE and self.phase in ("", "lower"))
            if t.held >= 0 and not env.slot_sphere[t.held] and placing:
                self._update_tilt_fix(env, yaw)
            elif t.stage != PLACE:  # back to the nominal palm orientation
                self.tilt_fix = 0.7 * self.tilt_fix
            rot = (
                Rotation.from_rotvec(self.tilt_fix).as_matrix() @ rot
            )  # frozen while the hand opens and backs off
        self.q_arm = self._ik(env, self.goal, rot)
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
            low = 0.10 - (heading.T @ (self.palm - origin))[2]
            if low > 0.0:  # straight up first: backing off low, the palm dragged a tray by its rim
                local[2] += low
            else:
                local[0], local[2] = min(local[0], -0.06), max(local[2], 0.10)  # fingertips off the edge too
            edge = origin + heading @ local
            if (self._move_goal(edge, self.palm_speed, dt) and low <= 0.0) or self.phase_time > 1.5:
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


def _lowest_point(env, slot: int) -> float:
    """World height of an object's lowest point (its geoms' bounding boxes, oriented as they are now)."""
    m, d = env.model, env.data
    body = env.slot_bodies[slot]
    low = math.inf
    for g in np.flatnonzero(m.geom_bodyid == body):
        r = d.geom_xmat[g].reshape(3, 3)
        centre, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
        low = min(low, float(d.geom_xpos[g, 2] + r[2] @ centre - np.abs(r[2]) @ half))
    return low


def _tipping_angle(name: str) -> float:
    """Tilt at which an upright object's centre passes over its base edge (its main part, centred)."""
    part = max(object_spec(name).parts, key=lambda p: p.mass)
    if part.gtype == mujoco.mjtGeom.mjGEOM_BOX:
        return math.atan2(min(part.size[0], part.size[1]), part.size[2])
    return math.atan2(part.size[0], part.size[1])


def _grasp_radius(name: str) -> float:
    """Half-width of an object across the grasp (its main part's lateral extent)."""
    part = max(object_spec(name).parts, key=lambda p: p.mass)
    return float(part.size[0] if part.gtype != mujoco.mjtGeom.mjGEOM_BOX else max(part.size[0], part.size[1]))
