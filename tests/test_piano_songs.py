"""Songs: the paper's five with fingering and horizons, the scripted wrist path, MIDI import and bad MIDI."""

import mido
import numpy as np
import pytest

from dexray.assets.piano import hands
from dexray.assets.piano.keyboard import KeyboardLayout, midi_to_key, note_name, parse_note
from dexray.assets.piano.songs import (
    HORIZONS,
    LEAD_IN,
    SONG_IDS,
    Note,
    check_playable,
    get_song,
    load_midi,
    make_song,
    wrist_path,
)
from dexray.cluster.errors import UserError


def _melody(song, side):
    return [note_name(n.key) for n in song.notes if n.side == side]


def test_the_five_songs_and_their_horizons():
    assert SONG_IDS == ("twinkle", "ode_to_joy", "hot_cross_buns", "prelude", "fur_elise")
    assert [get_song(s).horizon for s in SONG_IDS] == [160, 330, 160, 330, 320] == list(HORIZONS.values())
    for sid in SONG_IDS:
        s = get_song(sid)
        assert s.control_hz == 10 and s.duration_s == s.horizon / 10
        assert min(n.start for n in s.notes) == LEAD_IN  # 0.5 s lead-in
        assert max(n.end for n in s.notes) <= s.horizon
        assert s.goal().shape == (s.horizon, 88) and s.goal()[:LEAD_IN].sum() == 0
        # both hands play, with index, middle and ring (the fingers the robot uses)
        assert {n.side for n in s.notes} == {"right", "left"}
        assert {n.finger % 5 for n in s.notes} <= {1, 2, 3}
        fk = s.finger_keys()
        for n in s.notes:  # one key per finger at a time
            assert np.all(fk[n.start : n.end, n.finger] == n.key)
        check_playable(s)


def test_the_songs_are_the_right_tunes():
    tw = _melody(get_song("twinkle"), "right")
    assert [n[:-1] for n in tw] == list("CCGGAAGFFEEDDC")
    ode = [n[:-1] for n in _melody(get_song("ode_to_joy"), "right")]
    assert ode[:15] == list("EEFGGFEDCCDEEDD") and len(ode) == 30
    hcb = [n[:-1] for n in _melody(get_song("hot_cross_buns"), "right")]
    assert hcb == list("EDCEDCCCCCDDDDEDC")
    pre = get_song("prelude")
    arpeggio = _melody(pre, "right")
    assert arpeggio[:6] == ["G4", "C5", "E5", "G4", "C5", "E5"] and len(arpeggio) == 48
    assert pre.goal().sum(1).max() == 3  # two held bass notes under the arpeggio
    fe = _melody(get_song("fur_elise"), "right")
    assert fe[:9] == ["E5", "D#5", "E5", "D#5", "E5", "B4", "D5", "C5", "A4"]


def test_repeated_notes_are_released_for_a_frame():
    s = get_song("twinkle")
    c5 = parse_note("C5")
    first, second = sorted((n for n in s.notes if n.key == c5), key=lambda n: n.start)[:2]
    assert first.end == second.start - 1  # a one-frame release so the key can be struck again
    g = s.goal()[:, c5]
    assert g[first.start : first.end].all() and not g[first.end]


def test_song_ids_and_aliases():
    assert get_song("odetojoy") is get_song("ode_to_joy")
    assert get_song("Für Elise").name == "fur_elise" and get_song("hotcrossbuns").name == "hot_cross_buns"
    with pytest.raises(UserError, match="unknown song 'moonlight'; known: twinkle"):
        get_song("moonlight")


def test_wrist_path_is_mean_y_and_min_x_of_the_sounding_notes():
    lay = KeyboardLayout()
    c5, e5, fs5, d3 = (parse_note(n) for n in ("C5", "E5", "F#5", "D3"))
    notes = [
        Note(c5, 5, 10, hands.finger_id("right", "index")),  # a chord of a white and a black key
        Note(fs5, 5, 10, hands.finger_id("right", "ring")),
        Note(e5, 20, 25, hands.finger_id("right", "middle")),  # after a gap
        Note(d3, 5, 25, hands.finger_id("left", "middle")),
    ]
    song = make_song("chord", notes, horizon=30)
    path = wrist_path(song, lay)
    off = hands.nominal_tip_offsets("right")
    fi, fr, fm = (hands.FINGERS.index(f) for f in ("index", "ring", "middle"))
    y_chord = np.mean([lay.key_y[c5] - off[fi, 1], lay.key_y[fs5] - off[fr, 1]])
    x_chord = min(lay.press_points[c5, 0] - off[fi, 0], lay.press_points[fs5, 0] - off[fr, 0])
    assert lay.press_points[fs5, 0] > lay.press_points[c5, 0]  # the black key lies deeper
    assert np.allclose(path[5:10, 0], [x_chord, y_chord])
    y_e5 = lay.key_y[e5] - off[fm, 1]
    assert np.allclose(path[20:25, 0, 1], y_e5)
    assert np.allclose(path[14, 0, 1], y_chord + (y_e5 - y_chord) * 5 / 11)  # linear across the gap
    assert np.allclose(path[:5, 0], path[5, 0]) and np.allclose(path[25:, 0], path[24, 0])  # held at the ends


# ---------------------------------------------------------------------------------------------- MIDI import


def _write_midi(path, tracks, bpm=120, tpb=480, tempo_changes=()):
    mid = mido.MidiFile(ticks_per_beat=tpb)
    for i, notes in enumerate(tracks):
        tr = mido.MidiTrack()
        mid.tracks.append(tr)
        events = [(0, 0, mido.MetaMessage("set_tempo", tempo=mido.bpm2tempo(bpm), time=0))] if i == 0 else []
        events += [
            (tick, 0, mido.MetaMessage("set_tempo", tempo=mido.bpm2tempo(b), time=0))
            for tick, b in tempo_changes
        ]
        for pitch, start, dur in notes:  # beats
            on, off = int(start * tpb), int((start + dur) * tpb)
            events += [(on, 2, mido.Message("note_on", note=pitch, velocity=80, time=0))]
            events += [(off, 1, mido.Message("note_off", note=pitch, velocity=0, time=0))]
        t = 0
        for tick, _, msg in sorted(events, key=lambda e: (e[0], e[1])):
            tr.append(msg.copy(time=tick - t))
            t = tick
    mid.save(str(path))
    return path


def test_midi_round_trip_two_tracks(tmp_path):
    rh = [(72, 0, 1), (74, 1, 1), (76, 2, 1), (76, 3, 1), (79, 4, 2)]  # C5 D5 E5 E5 G5 in beats
    lh = [(48, 0, 2), (55, 2, 2), (48, 4, 2)]  # C3 G3 C3
    song = load_midi(_write_midi(tmp_path / "tune.mid", [rh, lh], bpm=120))
    assert song.name == "tune" and song.horizon == LEAD_IN + 30 + 5
    got = {(n.key, n.start, n.side) for n in song.notes}
    for notes, side in ((rh, "right"), (lh, "left")):
        for pitch, start, _ in notes:
            assert (midi_to_key(pitch), LEAD_IN + int(start * 5), side) in got  # a beat is 0.5 s = 5 frames
    e5 = sorted((n for n in song.notes if n.key == parse_note("E5")), key=lambda n: n.start)
    assert [(n.start, n.end) for n in e5] == [(15, 19), (20, 25)]  # the re-strike leaves a release frame
    assert {n.finger % 5 for n in song.notes} <= {1, 2, 3}
    check_playable(song)


def test_midi_single_track_split_at_middle_c_and_tempo_map(tmp_path):
    notes = [(48, 0, 1), (76, 0, 1), (50, 1, 1), (77, 1, 1), (52, 2, 1), (79, 2, 1)]
    path = _write_midi(tmp_path / "one.mid", [notes], bpm=120, tempo_changes=[(480, 60)])
    song = load_midi(path)
    sides = {note_name(n.key): n.side for n in song.notes}
    assert sides == {"C3": "left", "D3": "left", "E3": "left", "E5": "right", "F5": "right", "G5": "right"}
    starts = sorted({n.start for n in song.notes})
    assert starts == [LEAD_IN, LEAD_IN + 5, LEAD_IN + 15]  # beat 1 at 120 bpm, beat 2 after 60 bpm


def test_auto_fingering_keeps_keyboard_order_in_chords(tmp_path):
    song = load_midi(
        _write_midi(tmp_path / "chords.mid", [[(72, 0, 2), (76, 0, 2)], [(45, 0, 2), (48, 0, 2)]])
    )
    by_key = {note_name(n.key): hands.finger_of(n.finger) for n in song.notes}
    # right hand: the lower note on the thumb side; left hand: the lower note on the little-finger side
    assert hands.FINGERS.index(by_key["C5"][1]) < hands.FINGERS.index(by_key["E5"][1])
    assert hands.FINGERS.index(by_key["A2"][1]) > hands.FINGERS.index(by_key["C3"][1])


@pytest.mark.parametrize(
    ("name", "tracks", "message"),
    [
        ("empty", [[]], "the MIDI file has no notes"),
        ("low", [[(15, 0, 1)]], "outside the 88-key piano"),
        ("fourchord", [[(72, 0, 1), (74, 0, 1), (76, 0, 1), (77, 0, 1)]], "needs more than the hands reach"),
        ("wide", [[(72, 0, 1), (91, 0, 1)]], "needs more than the hands reach"),
        ("crowded", [[(72, 0, 2)], [(67, 0, 2)]], "needs more than the hands reach: .* hands would overlap"),
    ],
)
def test_bad_midi_is_one_clear_line(tmp_path, name, tracks, message):
    path = _write_midi(tmp_path / f"{name}.mid", tracks)
    with pytest.raises(UserError, match=message) as info:
        load_midi(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_not_a_midi_file(tmp_path):
    bad = tmp_path / "notes.mid"
    bad.write_text("C4 D4 E4, definitely not a MIDI file")
    with pytest.raises(UserError, match="not a MIDI file") as info:
        load_midi(bad)
    assert "\n" not in str(info.value)
    empty = tmp_path / "empty.mid"
    empty.write_bytes(b"")
    with pytest.raises(UserError, match="not a MIDI file"):
        load_midi(empty)
    with pytest.raises(UserError, match="no such MIDI file"):
        load_midi(tmp_path / "missing.mid")
    with pytest.raises(UserError, match="not a MIDI file"):
        get_song(str(bad))
