"""Simulation validation of synthesised grasps in MuJoCo: dexray's own protocol, modelled on BODex.

Protocol ``dexray-squeeze-6dir-v2`` (declared, not the paper's, which publishes none):
- the hand is fixed at the origin of its frame, gravity is off, the object is a free body of 0.1 kg with
  its convex parts as collision geoms; friction 0.6 (elliptic cones, impratio 10), timestep 4 ms,
  implicitfast, finger servos kp = 5 N·m/rad — BODex's evaluation settings;
- the fingers start on a pre-grasp (each contact pulled back 1 cm along the object normal, solved by
  DLS), are driven by their position actuators to the grasp, then to a squeeze, ``stage_steps`` steps
  per stage. The squeeze closes any gap to the contact points (DLS) and then offsets the servo targets
  by Jᵀf/kp, so that fingers blocked by the object press each contact with ``squeeze_force`` N along
  its inward normal (dexray's choice; the anchors do not say how BODex derives its squeeze pose);
- an external force of 10·m N is then applied at the object's centre of mass for ``force_s`` seconds,
  once for each of ±x, ±y, ±z (six runs from the same squeezed state);
- a run fails when the object moves more than 5 cm or turns more than 15° (checked every 25 steps, with
  early exit); a grasp succeeds when all six runs pass.

v1 squeezed kinematically, aiming every contact ``hand.squeeze`` (4 mm) into the object by one DLS step
(``squeeze_force=0`` still runs it). The grip that gives depends on the hand, not on the grasp: joint
servos of one gain make a fingertip stiffness ∝ kp/L², and the minimum-norm step spreads the motion over
joints that do not press. The D'Claw's long fingers got 0.4–0.8 N per contact, marginal against the 1 N
load with μ = 0.6, and 0.10 of its 240 dataset grasps passed; the same grasps pass 0.56 under v2
(Allegro 0.49 → 0.73, LEAP 0.70 → 0.75; Shadow 0.68 → 0.63, whose short fingers v1 pressed with 4–7 N;
at 5 N: D'Claw 0.53, Allegro 0.79, LEAP 0.81, Shadow 0.74).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh

from dexray.planners.grasp.hand import GraspHand

PROTOCOL = "dexray-squeeze-6dir-v2"
DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)


@dataclass(frozen=True)
class ValidationParams:
    mass: float = 0.1
    friction: float = 0.6
    timestep: float = 0.004
    stage_steps: int = 25
    force_s: float = 1.0
    force_per_kg: float = 10.0
    max_displacement: float = 0.05
    max_rotation_deg: float = 15.0
    pregrasp_offset: float = 0.01
    kp: float = 5.0  # N·m/rad of every finger's position servo (BODex's main branch uses 5)
    squeeze_force: float = 3.0  # N per contact pressed by the squeeze; 0: v1's 4 mm kinematic squeeze


def build_scene(hand_xml: str, parts: list[trimesh.Trimesh], params: ValidationParams) -> mujoco.MjModel:
    """The hand (fixed root) plus the object as a free body named ``object``."""
    spec = mujoco.MjSpec.from_string(hand_xml)
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.timestep = params.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    body = spec.worldbody.add_body(name="object")
    body.add_freejoint(name="object_root")
    volume = sum(max(p.volume, 1e-9) for p in parts)
    for i, part in enumerate(parts):
        mesh = spec.add_mesh(name=f"object_part{i}")
        mesh.uservert = np.asarray(part.vertices, np.float32).ravel()
        mesh.userface = np.asarray(part.faces, np.int32).ravel()
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=f"object_part{i}",
            mass=params.mass * max(part.volume, 1e-9) / volume,
            friction=[params.friction, 0.02, 0.0001],
            condim=4,
            rgba=[0.8, 0.5, 0.2, 1.0],
        )
    for act in spec.actuators:  # position servos: gain kp, bias −kp·q
        act.gainprm[0] = params.kp
        act.biasprm[1] = -params.kp
    for geom in spec.geoms:
        if geom.name.startswith("object") or geom.contype or geom.conaffinity:
            geom.friction = [params.friction, 0.02, 0.0001]
    return spec.compile()


class GraspValidator:
    def __init__(self, hand: GraspHand, hand_xml: str, parts, params: ValidationParams = ValidationParams()):
        self.hand, self.params = hand, params
        self.model = build_scene(hand_xml, parts, params)
        m = self.model
        self.data = mujoco.MjData(m)
        jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in hand.kin.joint_names]
        self.qadr = m.jnt_qposadr[jid]
        self.dadr = m.jnt_dofadr[jid]
        # the actuator driving each hand joint (position servos)
        act = {int(m.actuator_trnid[a, 0]): a for a in range(m.nu) if m.actuator_trntype[a] == 0}
        missing = [n for n, j in zip(hand.kin.joint_names, jid) if j not in act]
        if missing:
            raise ValueError(f"hand joints without a position actuator: {missing}")
        self.act = np.array([act[j] for j in jid])
        obj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
        self.obj_body = obj
        self.obj_qadr = m.jnt_qposadr[m.body_jntadr[obj]]
        base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, hand.kin.body_names[0])
        mujoco.mj_forward(m, self.data)
        # grasps live in the hand frame; the scene may put the hand anywhere
        self.base_pos, self.base_rot = self.data.xpos[base].copy(), self.data.xmat[base].reshape(3, 3).copy()

    def _offset_q(self, q, body, local_p, targets, normals, distance):
        """DLS step moving each contact by ``distance`` along its object normal (pregrasp / squeeze)."""
        kin = self.hand.kin
        fk = kin.forward(q[None])
        p = kin.points(fk, body[None], local_p[None])[0]
        J = kin.point_jacobian(fk, body[None], p[None])[0].reshape(-1, kin.nq)
        e = (targets + distance * normals - p).ravel()
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-5 * np.eye(len(e)), e)
        return kin.clamp(q + dq)

    def _force_q(self, q, body, local_p, normals, force):
        """Servo targets that, with the fingers blocked at q, press each contact with ``force`` N along
        its inward normal: the joint torques are Jᵀf, and a servo of gain kp makes τ = kp·(target − q)."""
        kin = self.hand.kin
        fk = kin.forward(q[None])
        p = kin.points(fk, body[None], local_p[None])[0]
        J = kin.point_jacobian(fk, body[None], p[None])[0]  # [k, 3, nq]
        tau = np.einsum("kin,ki->n", J, -force * normals)
        return kin.clamp(q + tau / self.params.kp)

    def validate(self, q, object_pos, object_quat, body, local_p, contact_points, contact_normals) -> dict:
        """One grasp: returns success, the per-direction results and the worst displacement/rotation."""
        p = self.params
        pre = self._offset_q(q, body, local_p, contact_points, contact_normals, p.pregrasp_offset)
        if p.squeeze_force > 0:
            touch = self._offset_q(q, body, local_p, contact_points, contact_normals, 0.0)  # close any gap
            squeeze = self._force_q(touch, body, local_p, contact_normals, p.squeeze_force)
        else:
            squeeze = self._offset_q(q, body, local_p, contact_points, contact_normals, -self.hand.squeeze)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.obj_qadr : self.obj_qadr + 3] = self.base_pos + self.base_rot @ object_pos
        world_quat = np.zeros(4)
        base_quat = np.zeros(4)
        mujoco.mju_mat2Quat(base_quat, self.base_rot.ravel())
        mujoco.mju_mulQuat(world_quat, base_quat, np.asarray(object_quat, float))
        d.qpos[self.obj_qadr + 3 : self.obj_qadr + 7] = world_quat
        d.qpos[self.qadr] = pre
        d.ctrl[self.act] = pre
        mujoco.mj_forward(m, d)
        for a, b in ((pre, q), (q, squeeze)):
            for s in range(p.stage_steps):
                d.ctrl[self.act] = a + (b - a) * (s + 1) / p.stage_steps
                mujoco.mj_step(m, d)
        start = mujoco.MjData(m)
        mujoco.mj_copyData(start, m, d)
        x0 = d.xpos[self.obj_body].copy()
        quat0 = d.xquat[self.obj_body].copy()
        force = p.force_per_kg * p.mass
        steps = int(round(p.force_s / p.timestep))
        worst_disp, worst_rot, passed = 0.0, 0.0, []
        for direction in DIRECTIONS:
            mujoco.mj_copyData(d, m, start)
            ok = True
            for s in range(steps):
                d.xfrc_applied[self.obj_body, :3] = force * direction
                mujoco.mj_step(m, d)
                if (s + 1) % 25 == 0 or s == steps - 1:
                    disp = float(np.linalg.norm(d.xpos[self.obj_body] - x0))
                    rot = _angle_between(quat0, d.xquat[self.obj_body])
                    worst_disp, worst_rot = max(worst_disp, disp), max(worst_rot, rot)
                    if disp > p.max_displacement or rot > np.radians(p.max_rotation_deg):
                        ok = False
                        break
            d.xfrc_applied[:] = 0.0
            passed.append(ok)
        return {
            "success": bool(all(passed)),
            "directions_passed": int(sum(passed)),
            "max_displacement_m": worst_disp,
            "max_rotation_rad": worst_rot,
        }


def _angle_between(q0: np.ndarray, q1: np.ndarray) -> float:
    return float(2 * np.arccos(np.clip(abs(np.dot(q0, q1)), -1.0, 1.0)))
