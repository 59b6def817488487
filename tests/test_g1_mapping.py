"""User-supplied G1 MJCFs load through the joint mapping; what the mapping lacks is named in one line.

There is no Menagerie file here, so the user models are renamed and trimmed copies of dexray's own G1
written to XML, loaded back exactly as a user's file would be.
"""

import mujoco
import numpy as np
import pytest

from dexray.actors.wbc.assisted import AssistedWBC
from dexray.actors.wbc.command import WBCCommand
from dexray.actors.wbc.protocol import run_controlled
from dexray.assets.g1.layout import JOINT_NAMES
from dexray.assets.g1.mapping import G1JointMap, load_user_g1
from dexray.assets.g1.robot import build_robot_spec
from dexray.assets.g1.scene import SceneConfig, build_scene
from dexray.cluster.errors import UserError


def _robot_xml() -> str:
    spec = build_robot_spec()
    for g in list(spec.worldbody.geoms):  # a robot file has no floor; the scene adds it
        spec.delete(g)
    return spec.to_xml()


def test_a_renamed_copy_maps_to_the_same_joints(tmp_path):
    # Menagerie-style files name joints "<name>_joint"; other exports drop the suffix
    path = tmp_path / "g1_renamed.xml"
    path.write_text(_robot_xml().replace('_joint"', '"'))
    spec = load_user_g1(path)
    model = spec.compile()
    jmap = G1JointMap.from_model(model)
    assert [model.joint(j).name for j in jmap.joint_ids] == [n.removesuffix("_joint") for n in JOINT_NAMES]
    assert len(set(jmap.actuator_ids)) == 43


def test_a_prefixed_robot_maps_through_the_separator():
    parent = mujoco.MjSpec()
    parent.option.timestep, parent.option.integrator = 0.004, mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    frame = parent.worldbody.add_frame()
    parent.attach(build_robot_spec(), prefix="g1/", frame=frame)
    model = parent.compile()
    jmap = G1JointMap.from_model(model)
    assert model.joint(jmap.joint_ids[0]).name == "g1/left_hip_pitch_joint"
    assert model.body(jmap.torso_body).name == "g1/torso_link"


def test_aliases_map_names_the_rules_do_not_cover(tmp_path):
    path = tmp_path / "g1_alias.xml"
    path.write_text(_robot_xml().replace('"waist_yaw_joint"', '"torso_twist"'))
    with pytest.raises(UserError, match="waist_yaw_joint"):
        load_user_g1(path)
    spec = load_user_g1(path, aliases={"waist_yaw_joint": "torso_twist"})
    model = spec.compile()
    jmap = G1JointMap.from_model(model, aliases={"waist_yaw_joint": "torso_twist"})
    assert model.joint(jmap.joint_ids[JOINT_NAMES.index("waist_yaw_joint")]).name == "torso_twist"


def test_missing_joints_are_named_in_one_line(tmp_path):
    spec = build_robot_spec()
    for name in ("right_knee_joint", "left_hand_index_1_joint"):
        spec.delete(spec.actuator(name))
        spec.delete(spec.joint(name))
    path = tmp_path / "g1_trimmed.xml"
    path.write_text(spec.to_xml())
    with pytest.raises(UserError) as err:
        load_user_g1(path)
    msg = str(err.value)
    assert "right_knee_joint" in msg and "left_hand_index_1_joint" in msg and "2 G1 joint" in msg
    assert "\n" not in msg and str(path) in msg
    assert "left_knee_joint" not in msg


def test_a_joint_without_a_servo_is_named(tmp_path):
    spec = build_robot_spec()
    spec.delete(spec.actuator("waist_yaw_joint"))
    path = tmp_path / "g1_no_servo.xml"
    path.write_text(spec.to_xml())
    with pytest.raises(UserError, match=r"lacks actuators for G1 joint\(s\): waist_yaw_joint$"):
        load_user_g1(path)


def test_bad_paths_and_bad_xml_are_user_errors(tmp_path):
    with pytest.raises(UserError, match="not found"):
        load_user_g1(tmp_path / "nope.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(UserError, match="cannot load G1 MJCF"):
        load_user_g1(bad)


def test_a_user_model_runs_in_the_scene_with_the_default_wbc(tmp_path):
    path = tmp_path / "g1_user.xml"
    path.write_text(_robot_xml().replace('_joint"', '"'))
    scene = build_scene(
        SceneConfig(seed=4, objects=(), tables=False, robot_pose=(0.3, -0.2, 0.5)), robot=load_user_g1(path)
    )
    data = scene.make_data()
    assert scene.model.camera("head_camera") is not None
    np.testing.assert_allclose(data.qpos[:2], [0.3, -0.2])
    wbc = AssistedWBC()
    wbc.reset(scene.model, data)
    run_controlled(wbc, WBCCommand(vx=0.3), scene.model, data, 50)
    assert 0.68 < data.qpos[2] < 0.78 and data.qpos[0] > 0.3 + 0.15
