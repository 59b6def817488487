"""Stage 1, the structured lateral refinement: direction rule, disambiguation, chunking, convergence."""

import numpy as np
import pytest

from dexray.assets.piano.keyboard import WHITE_KEYS, WHITE_PITCH, KeyboardLayout, parse_note
from dexray.assets.piano.songs import Note, get_song, make_song
from dexray.learners.piano_refinement import (
    RefinementConfig,
    chunk_updates,
    couple_neighbours,
    directional_errors,
    lateral_columns,
    refine,
)

LAYOUT = KeyboardLayout()
KEY_Y = LAYOUT.key_y
CFG = RefinementConfig()


def _pressed(T, *keys_per_step):
    p = np.zeros((T, 88), bool)
    for t, keys in keys_per_step:
        p[t, list(keys)] = True
    return p


def test_direction_points_from_the_pressed_key_to_the_target():
    c5, d5, b4 = parse_note("C5"), parse_note("D5"), parse_note("B4")
    fk = np.full((3, 10), -1)
    fk[:, 2] = c5  # right middle finger plays C5
    pressed = _pressed(3, (0, [d5]), (1, [b4]), (2, [c5]))
    d = directional_errors(pressed, fk, KEY_Y, CFG)
    # D5 is a higher key, further to −y: the finger must turn to +y (positive lateral); B4 the other way
    assert d[0, 2] == 1.0 and d[1, 2] == -1.0 and d[2, 2] == 0.0
    assert KEY_Y[c5] > KEY_Y[d5]
    assert np.count_nonzero(d) == 2  # no other finger is blamed


def test_right_key_with_a_neighbour_and_far_keys():
    c5, d5, c7 = parse_note("C5"), parse_note("D5"), parse_note("C7")
    fk = np.full((2, 10), -1)
    fk[:, 2] = c5
    pressed = _pressed(2, (0, [c5, d5]), (1, [c7]))
    d = directional_errors(pressed, fk, KEY_Y, CFG)
    assert d[0, 2] == pytest.approx(CFG.near_scale)  # move away from D5, by the smaller step
    assert d[1, 2] == 0.0  # C7 is 14 keys away: not this finger's doing


def test_several_fingers_are_matched_in_keyboard_order():
    c5, e5, g5 = parse_note("C5"), parse_note("E5"), parse_note("G5")
    d5, f5, a5 = parse_note("D5"), parse_note("F5"), parse_note("A5")
    fk = np.full((1, 10), -1)
    fk[0, [1, 2, 3]] = (c5, e5, g5)  # right index, middle, ring
    # every finger one white key too high: the left finger pressed the lowest key, the right one the highest
    d = directional_errors(_pressed(1, (0, [d5, f5, a5])), fk, KEY_Y, CFG)
    assert d[0, [1, 2, 3]].tolist() == [1.0, 1.0, 1.0]
    # the left hand's presses are not attributed to the right hand
    fk[0, 7] = parse_note("C3")
    d = directional_errors(_pressed(1, (0, [d5, f5, a5, parse_note("B2")])), fk, KEY_Y, CFG)
    assert d[0, 7] == -1.0 and d[0, [1, 2, 3]].tolist() == [1.0, 1.0, 1.0]


def test_chunks_average_the_window_ahead_and_neighbours_follow():
    delta = np.zeros((8, 10))
    delta[3:6, 2] = 1.0
    up = chunk_updates(delta, chunk=2, lookahead=4)
    assert up.shape == (4, 10)
    # chunk 0 sees steps 0–5 (three errors of 1), chunk 1 steps 2–7 (three), chunk 2 steps 4–9 (two)
    assert up[:, 2].tolist() == pytest.approx([0.5, 0.5, 2 / 6, 0.0])
    movable = np.zeros(10, bool)
    movable[[1, 2, 3]] = True
    c = couple_neighbours(delta, 0.3, movable)
    assert c[4, 1] == pytest.approx(0.3) and c[4, 3] == pytest.approx(0.3) and c[4, 2] == 1.0
    assert not c[:, 5:].any()  # the other hand is not a neighbour


def _toy_plant(song, offsets_keys, reach=0.1):
    """Fingertip y = key y + offset + reach·(lateral correction); the nearest white key sounds."""
    fk = song.finger_keys()
    white = np.array(WHITE_KEYS)
    lat = lateral_columns()

    def execute(tau):
        pressed = np.zeros((song.horizon, 88), bool)
        corr = tau[:, lat] - tau0[:, lat]
        for t in range(song.horizon):
            for f in np.flatnonzero(fk[t] >= 0):
                y = KEY_Y[fk[t, f]] + offsets_keys[f] * WHITE_PITCH + reach * corr[t, f]
                pressed[t, white[np.argmin(np.abs(KEY_Y[white] - y))]] = True
        return pressed

    tau0 = np.zeros((song.horizon, 30))
    return tau0, execute


def test_refinement_removes_constant_lateral_offsets_and_keeps_the_best():
    song = get_song("twinkle")
    offsets = np.zeros(10)
    offsets[[1, 2, 3, 6, 7, 8]] = [0.7, -0.8, 0.6, -0.7, 0.9, -0.6]  # key widths: presses the neighbour
    tau0, execute = _toy_plant(song, offsets)
    res = refine(tau0, song, KEY_Y, execute, RefinementConfig(max_iterations=8))
    f1 = [h["f1"] for h in res.history]
    assert f1[0] < 0.2  # every note lands on the neighbour key
    assert max(f1) > 0.9 and res.best_metrics["f1"] == max(f1)
    assert res.best_iteration == int(np.argmax(f1)) + 1
    assert np.array_equal(res.trajectory, res.trajectories[res.best_iteration - 1])
    # only the lateral joints of the fingers that play moved
    moved = np.abs(res.trajectory - tau0).max(0) > 0
    assert set(np.flatnonzero(moved)) <= set(3 * np.array([1, 2, 3, 6, 7, 8]))
    # δ is annealed
    deltas = [h["delta"] for h in res.history]
    assert deltas[0] == pytest.approx(0.1) and all(np.diff(deltas) < 0)


def test_refinement_never_moves_a_song_that_plays_right():
    song = make_song("one", [Note(parse_note("C5"), 2, 6, 2)], horizon=10)
    tau0, execute = _toy_plant(song, np.zeros(10))
    res = refine(tau0, song, KEY_Y, execute, RefinementConfig(max_iterations=3))
    assert [h["f1"] for h in res.history] == [1.0, 1.0, 1.0]
    assert np.array_equal(res.trajectory, tau0) and res.best_iteration == 1
