"""Forward kinematics and point Jacobians of a hinge-jointed hand, batched over configurations.

MuJoCo computes kinematics for one ``MjData`` at a time; grasp synthesis needs them for thousands of
candidate configurations per pass. This module reads the kinematic tree below the hand's base body from
an ``MjModel`` once and evaluates it with numpy over a batch axis, looping over bodies (tens), never over
candidates. It follows ``mj_kinematics`` exactly (body offset, then each joint rotating about its anchor),
and the tests check it against MuJoCo to 1e-9.

Everything is expressed in the base body's frame: the hand frame in which grasps (object pose P, q) live.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dexray.cluster.errors import UserError


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrices from (w, x, y, z) unit quaternions, any leading shape."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def axis_angle_to_mat(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: ``axis`` [3] (unit) and ``angle`` [B] → [B, 3, 3]."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


@dataclass
class KinematicsResult:
    """Body poses and joint frames in the base frame, for a batch of configurations."""

    body_pos: np.ndarray  # [B, nbody, 3]
    body_rot: np.ndarray  # [B, nbody, 3, 3]
    joint_anchor: np.ndarray  # [B, njoint, 3]
    joint_axis: np.ndarray  # [B, njoint, 3] unit, in the base frame


class HandKinematics:
    """The hinge-joint tree below ``base_body``; ``joint_names`` orders q (default: the model's order)."""

    def __init__(self, model: mujoco.MjModel, base_body: str, joint_names: list[str] | None = None):
        base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, base_body)
        if base < 0:
            raise UserError(f"the hand model has no body {base_body!r}")
        bodies = [base]
        for b in range(base + 1, model.nbody):  # MuJoCo orders bodies so parents come first
            if model.body_parentid[b] in bodies:
                bodies.append(b)
        self.body_ids = np.array(bodies)
        self.body_names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies]
        index = {b: i for i, b in enumerate(bodies)}
        self.parent = np.array([-1] + [index[model.body_parentid[b]] for b in bodies[1:]])
        self.local_pos = model.body_pos[bodies].copy()
        self.local_rot = quat_to_mat(model.body_quat[bodies])

        tree_joints = [
            j for j in range(model.njnt) if model.jnt_bodyid[j] in index and model.jnt_bodyid[j] != base
        ]
        for j in tree_joints:
            if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
                raise UserError(f"hand joint {name!r} is not a hinge; only hinge joints are supported")
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in tree_joints]
        if joint_names is None:
            joint_names = names
        missing = sorted(set(joint_names) - set(names))
        if missing or len(joint_names) != len(names):
            extra = sorted(set(names) - set(joint_names))
            raise UserError(f"joint order does not match the hand model: missing {missing}, unlisted {extra}")
        by_name = dict(zip(names, tree_joints))
        self.joint_names = list(joint_names)
        self.joint_ids = np.array([by_name[n] for n in joint_names])
        self.joint_body = np.array([index[model.jnt_bodyid[j]] for j in self.joint_ids])
        self.joint_pos = model.jnt_pos[self.joint_ids].copy()
        self.joint_axis = model.jnt_axis[self.joint_ids].copy()
        self.qpos0 = model.qpos0[model.jnt_qposadr[self.joint_ids]].copy()
        self.qpos_adr = model.jnt_qposadr[self.joint_ids].copy()
        limited = model.jnt_limited[self.joint_ids].astype(bool)
        rng = model.jnt_range[self.joint_ids]
        self.lower = np.where(limited, rng[:, 0], -np.pi)
        self.upper = np.where(limited, rng[:, 1], np.pi)
        # the joints of each body in MuJoCo's order (their order in the model), for the FK sweep
        self._body_joints = [
            sorted((int(k) for k in np.flatnonzero(self.joint_body == i)), key=lambda k: self.joint_ids[k])
            for i in range(len(bodies))
        ]
        # ancestor[i, k]: joint k moves body i
        self.moves = np.zeros((len(bodies), len(self.joint_ids)), dtype=bool)
        for i in range(len(bodies)):
            b = i
            while b >= 0:
                self.moves[i, self._body_joints[b]] = True
                b = self.parent[b]

    @property
    def nq(self) -> int:
        return len(self.joint_ids)

    def body_index(self, name: str) -> int:
        if name not in self.body_names:
            raise UserError(f"the hand model has no body {name!r} below its base")
        return self.body_names.index(name)

    def clamp(self, q: np.ndarray) -> np.ndarray:
        return np.clip(q, self.lower, self.upper)

    def forward(self, q: np.ndarray) -> KinematicsResult:
        """Batched ``mj_kinematics`` for q [B, nq] (or [nq]) in the base frame."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n, nb = q.shape[0], len(self.body_ids)
        pos, rot = np.zeros((n, nb, 3)), np.zeros((n, nb, 3, 3))
        anchor, axis = np.zeros((n, self.nq, 3)), np.zeros((n, self.nq, 3))
        pos[:, 0], rot[:, 0] = 0.0, np.eye(3)
        for i in range(1, nb):
            p = self.parent[i]
            x = pos[:, p] + rot[:, p] @ self.local_pos[i]
            r = rot[:, p] @ self.local_rot[i]
            for k in self._body_joints[i]:
                a = x + r @ self.joint_pos[k]
                axis[:, k] = r @ self.joint_axis[k]
                anchor[:, k] = a
                r = r @ axis_angle_to_mat(self.joint_axis[k], q[:, k] - self.qpos0[k])
                x = a - r @ self.joint_pos[k]
            pos[:, i], rot[:, i] = x, r
        return KinematicsResult(pos, rot, anchor, axis)

    def points(self, fk: KinematicsResult, body: np.ndarray, local: np.ndarray) -> np.ndarray:
        """Points fixed in bodies: ``body`` [B, m] indices, ``local`` [B, m, 3] → [B, m, 3], base frame."""
        rows = np.arange(body.shape[0])[:, None]
        return fk.body_pos[rows, body] + np.einsum("bmij,bmj->bmi", fk.body_rot[rows, body], local)

    def vectors(self, fk: KinematicsResult, body: np.ndarray, local: np.ndarray) -> np.ndarray:
        rows = np.arange(body.shape[0])[:, None]
        return np.einsum("bmij,bmj->bmi", fk.body_rot[rows, body], local)

    def point_jacobian(self, fk: KinematicsResult, body: np.ndarray, point: np.ndarray) -> np.ndarray:
        """∂point/∂q of points on bodies: ``body`` [B, m], ``point`` [B, m, 3] → [B, m, 3, nq]"""
        cols = np.cross(fk.joint_axis[:, None], point[:, :, None] - fk.joint_anchor[:, None])  # [B, m, nq, 3]
        cols = cols * self.moves[body][..., None]
        return np.swapaxes(cols, -1, -2)
