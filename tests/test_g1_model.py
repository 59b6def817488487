"""dexray's procedural G1: the published joint layout, limits, masses, servos, head camera, leg IK."""

import math

import mujoco
import numpy as np
import pytest

from dexray.actors.wbc.gait import HIPS, feet_to_joints, leg_ik
from dexray.assets.g1.layout import (
    ALL_JOINTS,
    BODY_JOINT_NAMES,
    HAND_JOINT_NAMES,
    JOINT_NAMES,
    default_pose,
    hand_closure,
)
from dexray.assets.g1.mapping import G1JointMap
from dexray.assets.g1.robot import D435I_FOV_DEG, HEAD_CAMERA, STANDING_HEIGHT, build_robot_spec


@pytest.fixture(scope="module")
def model():
    return build_robot_spec().compile()


def test_has_the_29_body_and_14_hand_joints_of_the_published_layout(model):
    hinges = [
        model.joint(i).name for i in range(model.njnt) if model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE
    ]
    assert len(BODY_JOINT_NAMES) == 29 and len(HAND_JOINT_NAMES) == 14
    assert sorted(hinges) == sorted(JOINT_NAMES) and len(hinges) == 43
    assert BODY_JOINT_NAMES[:6] == tuple(
        f"left_{n}_joint" for n in ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
    )
    assert BODY_JOINT_NAMES[12:15] == ("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint")
    assert BODY_JOINT_NAMES[-1] == "right_wrist_yaw_joint"
    for side in ("left", "right"):
        fingers = {n.split("_hand_")[1] for n in HAND_JOINT_NAMES if n.startswith(side)}
        assert fingers == {
            f"{f}_joint"
            for f in ("thumb_0", "thumb_1", "thumb_2", "index_0", "index_1", "middle_0", "middle_1")
        }
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE


def test_joint_ranges_and_torques_match_the_published_values(model):
    ranges = {model.joint(i).name: model.jnt_range[i] for i in range(model.njnt)}
    for j in ALL_JOINTS:
        np.testing.assert_allclose(ranges[j.name], [j.lower, j.upper], atol=1e-9)
    spot = {
        "left_knee_joint": (-0.087267, 2.8798),
        "left_hip_roll_joint": (-0.5236, 2.9671),
        "right_hip_roll_joint": (-2.9671, 0.5236),
        "left_ankle_roll_joint": (-0.2618, 0.2618),
        "right_shoulder_roll_joint": (-2.2515, 1.5882),
        "right_hand_index_0_joint": (0.0, 1.5708),
        "left_hand_index_0_joint": (-1.5708, 0.0),
        "right_hand_thumb_1_joint": (-1.0472, 0.724312),
    }
    for name, rng in spot.items():
        np.testing.assert_allclose(ranges[name], rng, atol=1e-6)
    jmap = G1JointMap.from_model(model)
    torque = {j.name: j.torque for j in ALL_JOINTS}
    for name, act in zip(jmap.names, jmap.actuator_ids):
        assert model.actuator(act).name == name
        np.testing.assert_allclose(model.actuator_forcerange[act], [-torque[name], torque[name]])
        np.testing.assert_allclose(model.actuator_ctrlrange[act], ranges[name], atol=1e-9)
        assert model.actuator_gainprm[act, 0] > 0 and model.actuator_biasprm[act, 2] < 0  # stiffness, damping
    assert torque["left_knee_joint"] == 139.0 and torque["left_wrist_pitch_joint"] == 5.0
    assert torque["left_hand_thumb_0_joint"] == 2.45 and torque["left_hand_index_1_joint"] == 1.4


def test_mass_and_size_are_those_of_a_g1(model):
    assert 33.0 < model.body_subtreemass[1] < 36.0  # published ≈ 35 kg
    data = mujoco.MjData(model)
    data.qpos[2] = 1.0
    mujoco.mj_kinematics(model, data)
    sole = data.site("left_foot").xpos[2]
    head_top = max(
        data.geom_xpos[g][2] + model.geom_size[g][2]
        for g in range(model.ngeom)
        if model.geom(g).name == "head_geom"
    )
    assert 1.0 - sole == pytest.approx(STANDING_HEIGHT, abs=1e-6)
    assert pytest.approx(0.79, abs=0.01) == STANDING_HEIGHT  # Menagerie's pelvis sits at 0.793 m
    assert head_top - sole == pytest.approx(1.32, abs=0.03)  # published height 1.32 m
    shoulder_width = abs(
        data.body("left_shoulder_pitch_link").xpos[1] - data.body("right_shoulder_pitch_link").xpos[1]
    )
    assert shoulder_width == pytest.approx(0.20, abs=0.005)


def test_default_pose_and_grasp_closure_respect_the_ranges(model):
    ranges = {model.joint(i).name: model.jnt_range[i] for i in range(model.njnt)}
    for name, q in {**default_pose(), **hand_closure("left", 1.0), **hand_closure("right", 1.0)}.items():
        lo, hi = ranges[name]
        assert lo - 1e-9 <= q <= hi + 1e-9, name
    closed = hand_closure("right", 1.0)
    assert (
        closed["right_hand_index_0_joint"] > 0.5
        and hand_closure("left", 1.0)["left_hand_index_0_joint"] < -0.5
    )


def test_head_camera_has_the_d435i_field_of_view_and_sits_on_the_head(model):
    cam = model.camera(HEAD_CAMERA)
    assert model.body(cam.bodyid[0]).name == "torso_link"
    h_fov = 2 * math.degrees(math.atan(model.cam_sensorsize[cam.id][0] / 2 / model.cam_intrinsic[cam.id][0]))
    v_fov = 2 * math.degrees(math.atan(model.cam_sensorsize[cam.id][1] / 2 / model.cam_intrinsic[cam.id][1]))
    assert (h_fov, v_fov) == pytest.approx(D435I_FOV_DEG, abs=0.1)
    data = mujoco.MjData(model)
    data.qpos[2] = 0.79
    mujoco.mj_forward(model, data)
    forward = -data.cam_xmat[cam.id].reshape(3, 3)[:, 2]
    assert math.degrees(math.asin(-forward[2])) == pytest.approx(47.6, abs=0.5)  # looks forward and down
    assert data.cam_xpos[cam.id][2] == pytest.approx(0.79 + 0.044 + 0.42, abs=0.01)


def test_rendering_settings_are_cheap_on_cpus(model):
    assert model.vis.quality.shadowsize == 0 and model.vis.quality.offsamples == 0


def test_leg_ik_inverts_the_model_kinematics(model):
    jmap = G1JointMap.from_model(model)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    for _ in range(20):
        pelvis = np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(0.62, 0.74)])
        quat = np.zeros(4)
        mujoco.mju_euler2Quat(quat, [*rng.uniform(-0.1, 0.1, 2), rng.uniform(-np.pi, np.pi)], "xyz")
        data.qpos[:3], data.qpos[3:7] = pelvis, quat
        mujoco.mj_kinematics(model, data)
        rot = data.xmat[jmap.pelvis_body].reshape(3, 3)
        yaw = math.atan2(rot[1, 0], rot[0, 0])
        home = pelvis[:2] + np.array([[-math.sin(yaw), math.cos(yaw)]]) * np.array([[0.12], [-0.12]])
        feet = np.column_stack([home + rng.uniform(-0.12, 0.12, (2, 2)), rng.uniform(0, 0.05, 2)])
        feet_yaw = yaw + rng.uniform(-0.3, 0.3, 2)
        data.qpos[jmap.qpos_adr[jmap.leg]] = feet_to_joints(pelvis, rot, feet, feet_yaw).reshape(-1)
        mujoco.mj_kinematics(model, data)
        for k, side in enumerate(("left", "right")):
            site = model.site(f"{side}_foot").id
            np.testing.assert_allclose(data.site_xpos[site], feet[k], atol=1e-6)
            frame = data.site_xmat[site].reshape(3, 3)
            assert frame[2, 2] == pytest.approx(1.0, abs=1e-9)  # sole flat
            assert math.atan2(frame[1, 0], frame[0, 0]) == pytest.approx(
                math.remainder(feet_yaw[k], 2 * math.pi), abs=1e-6
            )


def test_leg_ik_clamps_unreachable_targets_to_a_straight_leg():
    angles = leg_ik(np.array([[0.0, 0.0, -2.0], [0.0, 0.0, -2.0]]) - 0 * HIPS, np.tile(np.eye(3), (2, 1, 1)))
    assert np.all(np.isfinite(angles))
    assert np.abs(angles[:, 3]).max() < 0.1  # knee nearly straight
