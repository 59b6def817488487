"""The DG-5F-layout hands: joints, the held last joint, size, the 1 cm lateral-error claim, the wrist path."""

import mujoco
import numpy as np
import pytest

from dexray.assets.piano import hands
from dexray.assets.piano.keyboard import note_name, parse_note
from dexray.assets.piano.scene import SceneParams, build_scene


@pytest.fixture(scope="module")
def scene():
    return build_scene()


def test_dg5f_joint_layout(scene):
    m = scene.model
    for side in hands.SIDES:
        layout = hands.layout_joint_names(side)
        actuated = hands.actuated_joint_names(side)
        assert len(layout) == 20 and len(actuated) == 15 and set(actuated) <= set(layout)
        for f in hands.FINGERS:
            p = f"{side[0]}h_{f}"
            assert np.allclose(m.joint(f"{p}_j1").axis, [0, 0, 1])  # lateral joint at the finger's base
            assert np.allclose(m.joint(f"{p}_j2").axis, [0, 1, 0])
            assert np.allclose(m.joint(f"{p}_j3").axis, [0, 1, 0])
            base = m.body(f"{p}_1")
            assert m.body_parentid[base.id] == m.body(f"{side[0]}h_wrist").id
            # the last joint is held at 1 rad: a rigid bend about the flexion axis
            quat = m.body(f"{p}_4").quat
            assert np.allclose(quat, [np.cos(0.5), 0, np.sin(0.5), 0])
    assert len(scene.finger_ctrl) == 30 and scene.model.nu == 34  # + 2 wrist slides per hand
    q15 = np.arange(15.0)
    q20 = hands.to_layout20(q15)
    assert q20.shape == (20,) and np.all(q20[3::4] == 1.0) and np.all(np.delete(q20, np.s_[3::4]) == q15)


def test_held_last_joint_as_a_servoed_hinge():
    sc = build_scene(SceneParams(hands=hands.HandParams(distal="joint")))
    m = sc.model
    d = mujoco.MjData(m)
    sc.reset_data(d, sc.home[:, :2])
    mujoco.mj_step(m, d, nstep=200)
    q4 = [d.qpos[m.jnt_qposadr[m.joint(f"{s[0]}h_{f}_j4").id]] for s in hands.SIDES for f in hands.FINGERS]
    assert np.allclose(q4, 1.0, atol=1e-3)


def test_hands_are_larger_than_a_human_hand(scene):
    # wrist line to the middle fingertip with the finger straight: an adult hand is about 19 cm
    straight = hands.planar_tip("middle", 0.0, 0.0, -hands.DISTAL_ANGLE)
    assert straight[0] > 1.25 * 0.19
    spacing = np.diff([hands._FINGER_BASE_Y[f] for f in ("index", "middle", "ring", "pinky")])
    assert np.allclose(-spacing, 0.0245, atol=1.5e-3)  # 24.5–25.5 mm apart: about one white key
    assert 2 * hands.FINGER_RADIUS > 0.75 * 0.0225  # a fingertip nearly as wide as a white key


def _press(scene, data, side, finger, key, offset):
    """Put ``finger``'s tip ``offset`` m to +y of ``key``'s press point, press down, return active keys."""
    sc, lay = scene, scene.layout
    fid = hands.finger_id(side, finger)
    h = hands.SIDES.index(side)
    wrist = sc.home[:, :2].copy()
    wrist[h] = (
        lay.press_points[key, 0] - sc.tip_offsets[fid, 0],
        lay.key_y[key] - sc.tip_offsets[fid, 1] + offset,
    )
    sc.reset_data(data, wrist)
    mujoco.mj_step(sc.model, data, nstep=100)
    flex = 3 * fid + 1
    data.ctrl[sc.finger_ctrl[flex]] = sc.finger_nominal[flex] + 0.45  # well past the key bed
    mujoco.mj_step(sc.model, data, nstep=80)
    tip_y = data.site_xpos[sc.tip_sites[fid], 1]
    assert tip_y - lay.key_y[key] == pytest.approx(offset, abs=1.5e-3)
    return {note_name(k) for k in np.flatnonzero(data.qpos[sc.key_qpos] >= sc.activation_angles)}


@pytest.mark.parametrize(
    ("side", "finger", "target", "lower", "upper"),
    [
        ("right", "index", "C5", "B4", "D5"),
        ("right", "middle", "E4", "D4", "F4"),
        ("right", "ring", "A4", "G4", "B4"),
        ("left", "middle", "F2", "E2", "G2"),
    ],
)
def test_one_centimetre_lateral_error_presses_the_neighbouring_key(scene, side, finger, target, lower, upper):
    """As on the real keyboard (digest §1.1): 23.5 mm key pitch, an 18 mm DG-5F fingertip."""
    d = mujoco.MjData(scene.model)
    key = parse_note(target)
    assert _press(scene, d, side, finger, key, 0.0) == {target}  # on target: only that key sounds
    # +y is towards the bass: 1 cm to +y also sounds the key below, 1 cm to −y the key above
    assert lower in _press(scene, d, side, finger, key, +0.01)
    assert upper in _press(scene, d, side, finger, key, -0.01)
    assert _press(scene, d, side, finger, key, +0.004) == {target}  # 4 mm is still inside the key


def test_wrists_follow_the_scripted_path():
    from dexray.actors.envs.piano import PianoEnv

    env = PianoEnv(song="ode_to_joy")
    env.reset(seed=0)
    path = env._batch.path
    wrist_qpos = env.scene.wrist_qpos
    errs = []
    for t in range(120):
        env.step(np.zeros(30))
        xy = env.data.qpos[wrist_qpos] + env.scene.home[:, :2]
        if t >= 2 and np.allclose(path[t], path[t - 1]) and np.allclose(path[t - 1], path[t - 2]):
            errs.append(np.abs(xy - path[t]).max())
    assert len(errs) > 40 and max(errs) < 1e-3
