"""Grasp synthesis end to end on a real hand: valid grasps, checked independently in MuJoCo."""

import mujoco
import numpy as np
import pytest
import trimesh

from dexray.planners.grasp.contact_field import ContactField, FieldParams
from dexray.planners.grasp.object_surface import prepare_surface
from dexray.planners.grasp.pipeline import GraspBatch, GraspSynthesizer, SynthesisParams
from dexray.planners.grasp.registry import grasp_hand
from dexray.planners.grasp.search import SearchParams
from dexray.planners.grasp.validate import GraspValidator, ValidationParams, build_scene
from dexray.planners.grasp.wrench import solve_wrench


@pytest.fixture(scope="module")
def allegro_sphere():
    hand, asset = grasp_hand("allegro")
    field = ContactField.build(hand.kin, hand.patches, FieldParams(n_configs=1024))
    mesh = trimesh.creation.icosphere(3, 0.035)
    surface = prepare_surface(mesh)
    synth = GraspSynthesizer(
        hand, field, surface, [mesh], SynthesisParams(batch=256, search=SearchParams(n_contact=2))
    )
    grasps = GraspBatch.concatenate([synth.run(seed)[0] for seed in range(6)])
    return hand, asset, mesh, grasps


def test_grasps_are_valid_when_checked_in_mujoco(allegro_sphere):
    hand, asset, mesh, g = allegro_sphere
    assert len(g) >= 5
    model = build_scene(asset.mjcf, [mesh], ValidationParams())
    data = mujoco.MjData(model)
    obj = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    adr = model.jnt_qposadr[model.body_jntadr[obj]]
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in hand.kin.joint_names]
    for i in range(len(g)):
        data.qpos[model.jnt_qposadr[jid]] = g.q[i]
        data.qpos[adr : adr + 3], data.qpos[adr + 3 : adr + 7] = g.object_pos[i], g.object_quat[i]
        mujoco.mj_forward(model, data)
        # MuJoCo's own contacts: hand–object penetration within the 2 mm tolerance (+ mesh tessellation)
        on_object = [obj in model.geom_bodyid[c.geom] for c in data.contact[: data.ncon]]
        depth = [-c.dist for c, o in zip(data.contact[: data.ncon], on_object) if o]
        assert max(depth, default=0.0) <= 0.0025
        # the contacts lie on the object's surface, and within the joint limits
        local = (g.contact_points[i] - g.object_pos[i]) @ _rot(g.object_quat[i])
        assert np.allclose(np.linalg.norm(local, axis=1), 0.035, atol=1.5e-3)
        assert np.all(g.q[i] >= hand.kin.lower - 1e-9) and np.all(g.q[i] <= hand.kin.upper + 1e-9)
    # every grasp balances itself with friction μ = 0.5, recomputed from its stored contacts
    center = g.object_pos
    res = solve_wrench(g.contact_points, -g.contact_normals, center, 1 / 0.035**2, mu=0.5, iters=200)
    assert np.all(res.residual <= 1e-3)


def test_validation_protocol_separates_grasps_from_open_hands(allegro_sphere):
    hand, asset, mesh, g = allegro_sphere
    v = GraspValidator(hand, asset.mjcf, [mesh])
    n = min(len(g), 8)
    results = [v.validate(g.q[i], g.object_pos[i], g.object_quat[i], g.contact_body[i], g.contact_local[i],
                          g.contact_points[i], g.contact_normals[i]) for i in range(n)]  # fmt: skip
    assert np.mean([r["success"] for r in results]) >= 0.4  # measured 0.77 on 69 grasps
    # the same object pose held by the open hand: pushed away in most directions
    rest = hand.kin.clamp(np.zeros(hand.kin.nq))
    far = g.contact_points[0] + 0.05 * g.contact_normals[0]  # targets well outside: no squeeze
    open_hand = v.validate(rest, g.object_pos[0], g.object_quat[0], g.contact_body[0], g.contact_local[0],
                           far, g.contact_normals[0])  # fmt: skip
    assert not open_hand["success"] and open_hand["max_displacement_m"] > 0.05


def _rot(quat):
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(quat, float))
    return m.reshape(3, 3)
