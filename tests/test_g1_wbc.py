"""The default WBC in MuJoCo physics: walks, turns, holds height and posture while the arms work, and lets
the hands grasp and carry an object by contact alone."""

import math

import mujoco
import numpy as np
import pytest

from dexray.actors.wbc.arm_ik import arm_targets, solve_arm_ik
from dexray.actors.wbc.assisted import AssistedWBC, _yaw_of
from dexray.actors.wbc.command import COMMAND_DIM, WBCCommand, bounds
from dexray.actors.wbc.protocol import WholeBodyController, run_controlled
from dexray.assets.g1.assist import ASSIST_LIMITS
from dexray.assets.g1.layout import UPPER_BODY_JOINT_NAMES, hand_closure
from dexray.assets.g1.scene import SceneConfig, build_scene


@pytest.fixture(scope="module")
def free_space():
    return build_scene(SceneConfig(seed=0, objects=(), tables=False))


def _start(scene):
    data = scene.make_data()
    wbc = AssistedWBC()
    wbc.reset(scene.model, data)
    run_controlled(wbc, WBCCommand(), scene.model, data, 25)
    return wbc, data


def _tilt_deg(data, body) -> float:
    return math.degrees(math.acos(np.clip(data.xmat[body].reshape(3, 3)[2, 2], -1, 1)))


def test_command_vector_round_trips_and_clips():
    cmd = WBCCommand(vx=2.0, vy=-1.0, yaw_rate=0.3, height=0.2)
    vec = cmd.to_vector()
    assert vec.shape == (COMMAND_DIM,) == (35,)
    assert WBCCommand.from_vector(vec).to_vector() == pytest.approx(vec)
    clipped = cmd.clipped()
    assert (clipped.vx, clipped.vy, clipped.yaw_rate, clipped.height) == (0.7, -0.3, 0.3, 0.6)
    lo, hi = bounds()
    assert np.all(lo < hi) and lo.shape == (35,)
    with pytest.raises(ValueError):
        WBCCommand.from_vector(np.zeros(3))


def test_walks_forward_one_metre_in_the_commanded_time(free_space):
    wbc, data = _start(free_space)
    assert isinstance(wbc, WholeBodyController)
    pelvis = free_space.jmap.pelvis_body
    x0 = data.xpos[pelvis].copy()
    heights = []
    for k in range(175):  # 0.5 m/s for 2.0 s, then 1.5 s to stop
        run_controlled(wbc, WBCCommand(vx=0.5 if k < 100 else 0.0), free_space.model, data)
        heights.append(data.xpos[pelvis, 2])
    moved = data.xpos[pelvis] - x0
    assert moved[0] == pytest.approx(1.0, abs=0.1)  # 1 m commanded (0.5 m/s × 2 s)
    assert abs(moved[1]) < 0.08 and abs(_yaw_of(data.xquat[pelvis])) < 0.1
    assert min(heights) > 0.70 and max(heights) < 0.77  # commanded 0.74 m
    assert wbc.gait.swing == -1  # standing again, both feet down


def test_turns_by_the_commanded_yaw(free_space):
    wbc, data = _start(free_space)
    pelvis = free_space.jmap.pelvis_body
    for k in range(225):  # 0.8 rad/s for 3.5 s = 2.8 rad (160°), then stop
        run_controlled(wbc, WBCCommand(yaw_rate=0.8 if k < 175 else 0.0), free_space.model, data)
    assert _yaw_of(data.xquat[pelvis]) == pytest.approx(2.8, abs=0.1)
    assert np.linalg.norm(data.xpos[pelvis, :2]) < 0.08  # turned on the spot
    assert _tilt_deg(data, pelvis) < 5.0


def test_stays_upright_and_tracks_the_arms_while_walking_and_moving_them(free_space):
    wbc, data = _start(free_space)
    model, jmap = free_space.model, free_space.jmap
    pelvis = jmap.pelvis_body
    moving = [
        "waist_yaw_joint",
        "left_shoulder_pitch_joint",
        "right_shoulder_pitch_joint",
        "left_elbow_joint",
        "right_elbow_joint",
        "left_shoulder_roll_joint",
        "right_wrist_roll_joint",
    ]
    idx = jmap.indices(tuple(moving))
    errors, heights, tilts = [], [], []
    base = WBCCommand()
    for k in range(200):  # 4 s walking and turning while the arms swing
        t = k * 0.02
        wave = {
            "waist_yaw_joint": 0.4 * math.sin(1.5 * t),
            "left_shoulder_pitch_joint": -0.2 - 0.6 * math.sin(2.0 * t),
            "right_shoulder_pitch_joint": -0.2 + 0.6 * math.sin(2.0 * t),
            "left_elbow_joint": 0.5 + 0.4 * math.sin(2.5 * t),
            "right_elbow_joint": 0.5 - 0.4 * math.sin(2.5 * t),
            "left_shoulder_roll_joint": 0.4 + 0.3 * math.sin(1.7 * t),
            "right_wrist_roll_joint": 0.8 * math.sin(3.0 * t),
        }
        cmd = base.with_upper(wave)
        cmd.vx, cmd.yaw_rate = 0.3, 0.3 * math.sin(0.8 * t)
        run_controlled(wbc, cmd, model, data)
        if k > 25:
            want = np.array([wave[n] for n in moving])
            errors.append(data.qpos[jmap.qpos_adr[idx]] - want)
            heights.append(data.xpos[pelvis, 2])
            tilts.append(_tilt_deg(data, pelvis))
    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    assert rms.max() < 0.1, dict(zip(moving, rms.round(3)))
    assert min(heights) > 0.70 and max(heights) < 0.77
    assert max(tilts) < 8.0
    assert data.xpos[pelvis, 0] > 0.8  # it kept walking
    # the assist is an external wrench: it stays bounded, and is reported, never silent
    diag = wbc.diagnostics
    assert set(diag) >= {"assist_force", "assist_torque", "assist_force_mean", "assist_weight_fraction"}
    assert diag["assist_force_max"] <= math.hypot(*ASSIST_LIMITS[:3]) + 1e-6
    assert diag["assist_weight_fraction"] < 0.1  # the legs carry > 90 % of the weight
    assert diag["assist_force_mean"] < 80.0 and diag["assist_torque_mean"] < 50.0


def test_pelvis_height_follows_the_height_command(free_space):
    wbc, data = _start(free_space)
    run_controlled(wbc, WBCCommand(height=0.64), free_space.model, data, 100)
    assert data.xpos[free_space.jmap.pelvis_body, 2] == pytest.approx(0.64, abs=0.02)
    run_controlled(wbc, WBCCommand(height=0.74), free_space.model, data, 100)
    assert data.xpos[free_space.jmap.pelvis_body, 2] == pytest.approx(0.74, abs=0.02)


def test_grasps_lifts_and_carries_the_cylinder_by_contact():
    """Stand at table a, reach beside the cylinder, close the right hand, lift, walk back and turn."""
    scene = build_scene(SceneConfig(seed=1, robot_pose=(0.80, 0.0, 0.0)))
    model, data = scene.model, scene.make_data()
    tuck = {
        "left_elbow_joint": -0.9,
        "right_elbow_joint": -0.9,
        "left_shoulder_pitch_joint": 0.0,
        "right_shoulder_pitch_joint": 0.0,
    }
    for name, q in tuck.items():
        data.qpos[model.joint(name).qposadr[0]] = q
    cyl_adr = scene.object_qpos_adr("cylinder")
    height = scene.layout.table_heights[0]
    grasp = np.array([1.12, -0.17, height + 0.07])
    data.qpos[cyl_adr : cyl_adr + 7] = [*grasp, 1, 0, 0, 0]
    mujoco.mj_forward(model, data)
    wbc = AssistedWBC()
    wbc.reset(model, data)
    cmd = WBCCommand().with_upper(tuck)
    run_controlled(wbc, cmd, model, data, 25)
    palm = model.site("right_hand_palm").id

    def reach(target, settle, close=None, waypoints=1):
        nonlocal cmd
        start = data.site_xpos[palm].copy()
        for k in range(1, waypoints + 1):
            q, err = solve_arm_ik(model, data, "right", start + (target - start) * k / waypoints, np.eye(3))
            assert err < 1e-3
            cmd = cmd.with_upper(arm_targets("right", q))
            if close is not None:
                cmd = cmd.with_fingers(hand_closure("right", close))
            run_controlled(wbc, cmd, model, data, settle if k == waypoints else 3)

    reach(grasp + [0.0, -0.08, 0.03], 40)
    reach(grasp, 20, waypoints=10)
    reach(grasp, 30, close=1.0)
    reach(grasp + [0.0, 0.0, 0.12], 40, waypoints=10)
    cyl = scene.object_bodies["cylinder"]
    assert data.xpos[cyl, 2] > grasp[2] + 0.09  # lifted off the table
    fingers = {g for g in range(model.ngeom) if model.geom(g).name.startswith("right_hand")}
    touching = {
        model.geom(c.geom1 if c.geom2 in fingers else c.geom2).name
        for c in data.contact[: data.ncon]
        if (c.geom1 in fingers) != (c.geom2 in fingers)
        and cyl in (model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2])
    }
    assert len(touching) >= 1  # held by contacts (the model has no welds: scene test)
    carry = WBCCommand(upper_body=cmd.upper_body, fingers=cmd.fingers)
    carry.vx = -0.3
    run_controlled(wbc, carry, model, data, 100)
    carry.vx, carry.yaw_rate = 0.0, 0.8
    run_controlled(wbc, carry, model, data, 100)
    run_controlled(wbc, WBCCommand(upper_body=cmd.upper_body, fingers=cmd.fingers), model, data, 50)
    assert data.qpos[0] < 0.35  # walked back ≈ 0.5 m
    assert _yaw_of(data.xquat[scene.jmap.pelvis_body]) > 1.2  # and turned
    assert np.linalg.norm(data.xpos[cyl] - data.site_xpos[palm]) < 0.05  # still in the hand
    assert data.xpos[cyl, 2] > height + 0.1


def test_upper_body_targets_are_in_the_documented_order():
    cmd = WBCCommand().with_upper({"right_elbow_joint": 1.0})
    assert cmd.upper_body[UPPER_BODY_JOINT_NAMES.index("right_elbow_joint")] == 1.0
    assert cmd.to_vector()[4 + UPPER_BODY_JOINT_NAMES.index("right_elbow_joint")] == 1.0


def test_controller_state_snapshots_resume_mid_step(free_space):
    """RSI restores a stored state: with the controller's state too, the walk continues identically."""
    model = free_space.model
    wbc, data = _start(free_space)
    cmd = WBCCommand(vx=0.4, yaw_rate=0.3)
    run_controlled(wbc, cmd, model, data, 33)  # stop mid-step
    assert wbc.gait.swing >= 0
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    snap = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, snap, spec)
    saved = wbc.state()
    run_controlled(wbc, cmd, model, data, 40)
    expected = data.qpos.copy()

    resumed, fresh = AssistedWBC(), mujoco.MjData(model)
    mujoco.mj_setState(model, fresh, snap, spec)
    mujoco.mj_forward(model, fresh)
    resumed.reset(model, fresh)
    resumed.restore(saved)
    run_controlled(resumed, cmd, model, fresh, 40)
    np.testing.assert_allclose(fresh.qpos, expected, atol=1e-6)
