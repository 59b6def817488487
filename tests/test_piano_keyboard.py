"""The 88-key piano: key count, MIDI numbering, RoboPianist geometry and dynamics, note events."""

import mujoco
import numpy as np
import pytest

from dexray.assets.piano import keyboard as kb
from dexray.assets.piano.scene import SceneParams, build_scene, scene_xml


@pytest.fixture(scope="module")
def scene():
    return build_scene()


def test_key_count_and_midi_numbers():
    assert kb.NUM_KEYS == 88 and len(kb.WHITE_KEYS) == 52 and len(kb.BLACK_KEYS) == 36
    assert [kb.key_to_midi(k) for k in (0, 39, 87)] == [21, 60, 108]
    assert [kb.note_name(k) for k in (0, 1, 2, 3, 39, 87)] == ["A0", "A#0", "B0", "C1", "C4", "C8"]
    for k in range(88):
        assert kb.midi_to_key(kb.key_to_midi(k)) == k
        assert kb.parse_note(kb.note_name(k)) == k
    assert kb.parse_note("Bb3") == kb.parse_note("A#3")
    with pytest.raises(ValueError):
        kb.parse_note("C9")
    # the octave pattern: C# D# are black, E–F and B–C have no black key between them
    assert [kb.is_black(kb.parse_note(n)) for n in ("C4", "C#4", "D4", "D#4", "E4", "F4", "F#4")] == [
        False, True, False, True, False, False, True,
    ]  # fmt: skip


def test_spacing_and_sizes_follow_robopianist(scene):
    lay, m = scene.layout, scene.model
    white = np.array(kb.WHITE_KEYS)
    y = lay.key_y[white]
    assert np.allclose(-np.diff(y), 0.0225 + 0.001)  # 1 mm gaps; A0 on the player's left (+y)
    assert y[0] - y[-1] + 0.0225 == pytest.approx(52 * 0.0225 + 51 * 0.001)
    for k in kb.BLACK_KEYS:  # each black key lies between its neighbours, deeper and higher
        assert lay.key_y[k + 1] < lay.key_y[k] < lay.key_y[k - 1]
        assert lay.centres[k, 0] > lay.centres[k - 1, 0]
    for k in range(88):
        g = m.geom(f"key_geom_{k}")
        j = m.joint(f"key_joint_{k}")
        size = (0.09, 0.01, 0.018) if kb.is_black(k) else (0.15, 0.0225, 0.0225)
        assert np.allclose(2 * g.size, size)
        assert (int(g.contype[0]), int(g.conaffinity[0])) == (0, 1)  # keys never touch each other
        travel, length = (0.008, 0.09) if kb.is_black(k) else (0.01, 0.15)
        assert j.range[1] == pytest.approx(np.arctan(travel / length))
        assert (j.stiffness[0], j.damping[0], j.armature[0]) == pytest.approx((2.0, 0.05, 0.001))
        assert m.body(f"key_{k}").mass[0] == pytest.approx(0.02 if kb.is_black(k) else 0.04)
    # the hinge is at the back of the key, the tops of the black keys 12.5 mm above the white ones
    assert lay.black_top_z - lay.white_top_z == pytest.approx(0.0125)
    white_top = lay.centres[white, 2] + lay.half_sizes[white, 2]
    assert np.allclose(white_top, lay.white_top_z)
    assert np.allclose(scene.activation_angles, lay.max_angle - np.deg2rad(0.5), atol=1e-7)


@pytest.mark.parametrize("rest", ["balanced", "limit"])
def test_resting_key_stays_up(rest):
    sc = build_scene(SceneParams(keys=kb.KeyParams(rest=rest)))
    d = mujoco.MjData(sc.model)
    sc.reset_data(d, sc.home[:, :2])
    mujoco.mj_step(sc.model, d, nstep=400)
    q = d.qpos[sc.key_qpos]
    assert np.abs(q).max() < 2e-3 and not (q >= sc.activation_angles).any()


def test_key_pressed_past_threshold_gives_note_on_then_off(scene):
    m = scene.model
    d = mujoco.MjData(m)
    scene.reset_data(d, scene.home[:, :2])
    key = kb.parse_note("E4")
    dof = scene.key_dof[key]
    prev = np.zeros(88, dtype=bool)
    seen_on, seen_off = [], []
    for torque in (0.05, 0.4, 0.0):  # too light to sound, pressed to the key bed, released
        d.qfrc_applied[dof] = torque
        mujoco.mj_step(m, d, nstep=40)
        q = d.qpos[scene.key_qpos]
        act = q >= scene.activation_angles
        on, off = kb.note_events(prev, act)
        seen_on.append(on)
        seen_off.append(off)
        prev = act
        if torque == 0.05:
            assert 0 < q[key] < scene.activation_angles[key]
        if torque == 0.4:
            assert q[key] >= scene.activation_angles[key]
    assert seen_on == [[], [64], []] and seen_off == [[], [], [64]]  # E4 is MIDI 64


def test_note_events_report_midi_numbers():
    a, b = np.zeros(88, bool), np.zeros(88, bool)
    a[[0, 39]] = True
    b[[39, 87]] = True
    assert kb.note_events(a, b) == ([108], [21])


def test_the_scene_exports_as_mjcf(scene):
    xml = scene_xml()
    assert xml.count('<joint name="key_joint_') == 88
    m = mujoco.MjModel.from_xml_string(xml)
    ref = scene.model
    assert (m.nq, m.nbody, m.ngeom, m.nu) == (ref.nq, ref.nbody, ref.ngeom, ref.nu)
    assert np.allclose(m.jnt_range, scene.model.jnt_range)
