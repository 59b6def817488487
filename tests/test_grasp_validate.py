"""The v2 squeeze: servo targets offset by Jᵀf/kp, so a blocked finger presses with the declared force."""

import numpy as np
import trimesh

from dexray.planners.grasp.registry import grasp_hand
from dexray.planners.grasp.validate import GraspValidator, ValidationParams


def test_force_squeeze_offsets_targets_by_the_contact_torques():
    hand, asset = grasp_hand("dclaw")
    kin = hand.kin
    v = GraspValidator(hand, asset.mjcf, [trimesh.creation.icosphere(2, 0.03)], ValidationParams(kp=4.0))
    q = 0.5 * (kin.lower + kin.upper) + 0.1  # inside the limits, away from them
    tips = [p for p in hand.patches][:3]
    body = np.array([kin.body_index(p.body) for p in tips])
    local = np.array([p.points[0] for p in tips])
    normals = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    target = v._force_q(q, body, local, normals, 3.0)
    fk = kin.forward(q[None])
    J = kin.point_jacobian(fk, body[None], kin.points(fk, body[None], local[None]))[0]  # [k, 3, nq]
    tau = np.einsum("kin,ki->n", J, -3.0 * normals)
    assert np.allclose(4.0 * (target - q), tau, atol=1e-9)
    # each finger's torques come only from its own contact: the fingers are independent chains
    assert np.abs(tau).max() > 0.05  # N·m: a 3 N push on a ~0.1 m finger
