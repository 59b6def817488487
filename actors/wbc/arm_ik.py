"""Damped least-squares IK for one G1 arm: the 7 arm joints that put a palm site at a pose.

Used to script reaches (tests, the demonstrator): it works on a scratch copy of the state, so it never
disturbs the simulation, and returns joint targets for `WBCCommand.upper_body`. The base and waist are
held where they are. Orientation is optional (position-only reaches are better conditioned).
"""

from __future__ import annotations

import mujoco
import numpy as np

from dexray.assets.g1.layout import UPPER_BODY_JOINT_NAMES
from dexray.assets.g1.mapping import G1JointMap


def _arm_names(side: str) -> tuple[str, ...]:
    return tuple(n for n in UPPER_BODY_JOINT_NAMES if n.startswith(f"{side}_"))


def solve_arm_ik(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    side: str,
    target_pos: np.ndarray,
    target_rot: np.ndarray | None = None,
    site: str | None = None,
    q_init: np.ndarray | None = None,
    iters: int = 60,
    damping: float = 0.03,
    rot_weight: float = 0.3,
) -> tuple[np.ndarray, float]:
    """Arm joint angles (7, shoulder to wrist) reaching `target_pos` [and `target_rot`] with `site`.

    Returns the angles (clipped to the joint ranges) and the remaining position error in metres.
    `q_init` seeds the search (defaults to the current arm angles).
    """
    jmap = G1JointMap.from_model(model)
    names = _arm_names(side)
    idx = jmap.indices(names)
    qadr, dadr = jmap.qpos_adr[idx], jmap.dof_adr[idx]
    lo, hi = model.jnt_range[jmap.joint_ids[idx]].T
    site_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site or f"{side}_hand_palm")
    if site_id < 0:
        raise ValueError(f"no site {site or f'{side}_hand_palm'}")
    scratch = mujoco.MjData(model)
    scratch.qpos[:] = data.qpos
    q = np.array(data.qpos[qadr] if q_init is None else q_init, dtype=float)
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    err_pos = np.inf
    for _ in range(iters):
        scratch.qpos[qadr] = q
        mujoco.mj_kinematics(model, scratch)
        mujoco.mj_comPos(model, scratch)
        e = np.asarray(target_pos) - scratch.site_xpos[site_id]
        err_pos = float(np.linalg.norm(e))
        mujoco.mj_jacSite(model, scratch, jacp, jacr, site_id)
        J, err = jacp[:, dadr], e
        if target_rot is not None:
            cur = scratch.site_xmat[site_id].reshape(3, 3)
            r = np.asarray(target_rot) @ cur.T
            rotvec = 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
            J = np.vstack([J, rot_weight * jacr[:, dadr]])
            err = np.concatenate([e, rot_weight * rotvec])
        if err_pos < 1e-4 and (target_rot is None or np.linalg.norm(err[3:]) < 1e-3):
            break
        dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(J.shape[0]), err)
        q = np.clip(q + np.clip(dq, -0.3, 0.3), lo, hi)
    return q, err_pos


def arm_targets(side: str, q: np.ndarray) -> dict[str, float]:
    """`{joint name: angle}` for `WBCCommand.with_upper`."""
    return dict(zip(_arm_names(side), map(float, q)))
