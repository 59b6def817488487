"""Batched hand kinematics against MuJoCo's own mj_kinematics and mj_jac."""

import mujoco
import numpy as np
import pytest
from grasp_models import TREE

from dexray.cluster.errors import UserError
from dexray.planners.grasp.kinematics import HandKinematics


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(TREE)


def _mujoco_in_palm_frame(model, q, kin, body, local):
    data = mujoco.MjData(model)
    data.qpos[kin.qpos_adr] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    palm = kin.body_ids[0]
    R0, p0 = data.xmat[palm].reshape(3, 3), data.xpos[palm]
    bid = kin.body_ids[body]
    world = data.xpos[bid] + data.xmat[bid].reshape(3, 3) @ local
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jac(model, data, jacp, None, world, bid)
    dof = model.jnt_dofadr[kin.joint_ids]
    return R0.T @ (world - p0), R0.T @ jacp[:, dof], R0.T @ data.xmat[bid].reshape(3, 3)


def test_forward_and_jacobian_match_mujoco(model):
    kin = HandKinematics(model, "palm")
    assert kin.nq == 6 and kin.joint_names[:2] == ["f1_abd", "f1_mcp"]
    rng = np.random.default_rng(0)
    q = rng.uniform(kin.lower, kin.upper, (16, kin.nq))
    fk = kin.forward(q)
    body = rng.integers(1, len(kin.body_ids), (16, 3))
    local = rng.normal(scale=0.02, size=(16, 3, 3))
    pts = kin.points(fk, body, local)
    jac = kin.point_jacobian(fk, body, pts)
    for b in range(16):
        for m in range(3):
            ref_p, ref_j, ref_r = _mujoco_in_palm_frame(model, q[b], kin, body[b, m], local[b, m])
            np.testing.assert_allclose(pts[b, m], ref_p, atol=1e-9)
            np.testing.assert_allclose(jac[b, m], ref_j, atol=1e-9)
            np.testing.assert_allclose(fk.body_rot[b, body[b, m]], ref_r, atol=1e-9)


def test_limits_order_and_errors(model):
    order = ["th_rot", "th_flex", "f1_abd", "f1_mcp", "f1_pip", "f1_dip"]
    kin = HandKinematics(model, "palm", order)
    assert kin.joint_names == order
    np.testing.assert_allclose(kin.lower, [-1, 0, -0.5, -0.2, 0, 0])
    np.testing.assert_allclose(kin.clamp(np.full(6, 9.0)), kin.upper)
    with pytest.raises(UserError, match="missing"):
        HandKinematics(model, "palm", order[:-1] + ["nope"])
    with pytest.raises(UserError, match="no body"):
        HandKinematics(model, "wrist")
