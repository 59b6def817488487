"""Songs as time-indexed (key, finger) targets at the control rate, the scripted wrist path, and MIDI import.

A ``Song`` is a list of notes, each a key (0–87 = MIDI 21–108), a start and end frame at 10 Hz (the note
sounds on frames ``start … end − 1``) and a finger id (0–4 right thumb … pinky, 5–9 left, as RoboPianist and
the public HandelBot code number them). Step t of an episode is scored against frame t.

The paper's five songs are written out below with fingering for the robot: index, middle and ring do the
playing (the public code drives those three on the real hands; the DG-5F's thumb and little finger are hard
to use), and the wrist follows the score. Each song starts with a 0.5 s lead-in (the public code's
``initial_buffer_time``) and pads to the public code's horizon: Twinkle 160, Ode to Joy 330, Hot Cross Buns
160, Prelude in C 330, Für Elise 320 steps. The arrangements are ours: the three nursery tunes put the
melody in the right hand around C5 over a simple left-hand bass (tonic / dominant); Bach's Prelude in C
(bars 1–4, each figure twice) gives its two held bass notes to the left hand an octave lower and the
arpeggio to the right; Für Elise (the opening 8 bars after the pick-up) keeps the right hand and puts the
left hand an octave lower, because the hands must stay 16 cm apart (``check_playable``).

Wrist path (digest §1.3): at every frame where a hand has notes, its wrist target is the mean over those notes
of (key y − the finger's nominal y offset) and the minimum over them of (press-point x − the finger's x
offset); frames without notes interpolate linearly between those frames (held at the ends).
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexray.assets.piano import hands
from dexray.assets.piano.keyboard import (
    MIDI_HIGH,
    MIDI_LOW,
    NUM_KEYS,
    KeyboardLayout,
    midi_to_key,
    note_name,
    parse_note,
)
from dexray.cluster.errors import UserError

CONTROL_HZ = 10
LEAD_IN = 5  # frames of silence before the first note (0.5 s)
USABLE_FINGERS = ("index", "middle", "ring")


@dataclass(frozen=True)
class Note:
    key: int
    start: int  # first frame it sounds
    end: int  # one past the last frame
    finger: int  # 0–9

    @property
    def side(self) -> str:
        return hands.SIDES[self.finger // 5]


@dataclass(frozen=True)
class Song:
    name: str
    notes: tuple[Note, ...]
    horizon: int
    control_hz: int = CONTROL_HZ

    def goal(self) -> np.ndarray:
        """(horizon, 88) booleans: which keys must sound at each frame."""
        g = np.zeros((self.horizon, NUM_KEYS), dtype=bool)
        for n in self.notes:
            g[n.start : n.end, n.key] = True
        return g

    def finger_keys(self) -> np.ndarray:
        """(horizon, 10) key each finger must hold at each frame, −1 where it has none."""
        f = np.full((self.horizon, 10), -1, dtype=np.int64)
        for n in self.notes:
            f[n.start : n.end, n.finger] = n.key
        return f

    @property
    def duration_s(self) -> float:
        return self.horizon / self.control_hz

    def keys_of(self, side: str) -> list[int]:
        return sorted({n.key for n in self.notes if n.side == side})


def make_song(name: str, notes, horizon: int | None = None, tail: int = 5, check: bool = True) -> Song:
    """A validated song; a key struck again the frame it ends is released one frame early (a re-strike)."""
    notes = sorted(notes, key=lambda n: (n.start, n.key))
    if not notes:
        raise UserError(f"song {name!r} has no notes")
    ends = {}
    out = []
    for n in sorted(notes, key=lambda n: (n.key, n.start)):
        prev = ends.get(n.key)
        if prev is not None and out[prev].end >= n.start and out[prev].start < n.start:
            p = out[prev]
            out[prev] = Note(p.key, p.start, max(p.start + 1, n.start - 1), p.finger)
        out.append(n)
        ends[n.key] = len(out) - 1
    notes = tuple(sorted(out, key=lambda n: (n.start, n.key)))
    last = max(n.end for n in notes)
    if horizon is None:
        horizon = last + tail
    song = Song(name, notes, int(horizon))
    if check:
        check_playable(song)
    return song


# ---------------------------------------------------------------------------------------------- writing songs

_TOKEN = re.compile(
    r"^(?P<notes>r|[A-Ga-g][#b]?\d(?:\+[A-Ga-g][#b]?\d)*)/(?P<dur>\d+)(?:/(?P<fingers>[0-4](?:\+[0-4])*))?$"
)


def parse_voice(text: str, side: str, frames_per_tick: int, offset: int = LEAD_IN) -> list[Note]:
    """Notes of one voice: tokens ``NOTE[+NOTE]/TICKS/FINGER[+FINGER]`` or ``r/TICKS`` (a rest).

    Fingers are 0 thumb, 1 index, 2 middle, 3 ring, 4 pinky of ``side``'s hand.
    """
    notes, t = [], offset
    base = hands.SIDES.index(side) * 5
    for tok in text.split():
        m = _TOKEN.match(tok)
        if m is None:
            raise ValueError(f"bad token {tok!r}")
        dur = int(m["dur"]) * frames_per_tick
        if m["notes"] != "r":
            keys = [parse_note(s) for s in m["notes"].split("+")]
            fingers = [int(f) for f in (m["fingers"] or "").split("+") if f]
            if len(fingers) != len(keys):
                raise ValueError(f"token {tok!r} needs one finger per note")
            notes += [Note(k, t, t + dur, base + f) for k, f in zip(keys, fingers, strict=True)]
        t += dur
    return notes


def _song(name: str, horizon: int, frames_per_tick: int, voices: list[tuple[str, str]]) -> Song:
    notes = [n for side, text in voices for n in parse_voice(text, side, frames_per_tick)]
    return make_song(name, notes, horizon)


def _twinkle() -> Song:
    rh = "C5/1/1 C5/1/1 G5/1/2 G5/1/2 A5/1/3 A5/1/3 G5/2/2 F5/1/3 F5/1/3 E5/1/2 E5/1/2 D5/1/1 D5/1/1 C5/2/1"
    lh = "C3/4/3 F3/2/1 C3/2/3 F3/2/1 C3/2/3 G3/2/1 C3/2/3"
    return _song("twinkle", 160, 9, [("right", rh), ("left", lh)])  # quarter = 0.9 s


def _ode_to_joy() -> Song:
    rh = (
        "E5/2/1 E5/2/1 F5/2/2 G5/2/3  G5/2/3 F5/2/2 E5/2/1 D5/2/2  C5/2/1 C5/2/1 D5/2/2 E5/2/3"
        "  E5/3/3 D5/1/2 D5/4/2  E5/2/1 E5/2/1 F5/2/2 G5/2/3  G5/2/3 F5/2/2 E5/2/1 D5/2/2"
        "  C5/2/1 C5/2/1 D5/2/2 E5/2/3  D5/3/2 C5/1/1 C5/4/1"
    )
    lh = "C3/8/3 G3/8/1 C3/8/3 G3/4/1 C3/4/3 C3/8/3 G3/8/1 C3/8/3 G3/4/1 C3/4/3"
    return _song("ode_to_joy", 330, 5, [("right", rh), ("left", lh)])  # eighth = 0.5 s


def _hot_cross_buns() -> Song:
    rh = (
        "E5/2/3 D5/2/2 C5/4/1  E5/2/3 D5/2/2 C5/4/1"
        "  C5/1/1 C5/1/1 C5/1/1 C5/1/1 D5/1/2 D5/1/2 D5/1/2 D5/1/2  E5/2/3 D5/2/2 C5/8/1"
    )
    lh = "C3/8/3 C3/8/3 C3/4/3 G3/4/1 C3/12/3"
    return _song("hot_cross_buns", 160, 4, [("right", rh), ("left", lh)])  # eighth = 0.4 s


def _prelude() -> Song:
    bars = [("C3", "E3", "G4", "C5", "E5"), ("C3", "D3", "A4", "D5", "F5"), ("B2", "D3", "G4", "D5", "F5")]
    bars.append(bars[0])
    bass, second, rh = [], [], []
    for b1, b2, n3, n4, n5 in bars:
        for _ in range(2):  # each bar's figure twice
            bass.append(f"{b1}/8/3")
            second.append(f"r/1 {b2}/7/1")
            rh.append(f"r/2 {n3}/1/1 {n4}/1/2 {n5}/1/3 {n3}/1/1 {n4}/1/2 {n5}/1/3")
    voices = [("left", " ".join(bass)), ("left", " ".join(second)), ("right", " ".join(rh))]
    return _song("prelude", 330, 5, voices)  # sixteenth = 0.5 s


def _fur_elise() -> Song:
    turn = "E5/1/3 D#5/1/2 E5/1/3 B4/1/1 D5/1/2 C5/1/1"
    rh = " ".join(
        [
            "E5/1/3 D#5/1/2",
            turn,
            "A4/2/1 r/1 C4/1/1 E4/1/2 A4/1/3",
            "B4/2/1 r/1 E4/1/1 G#4/1/2 B4/1/3",
            "C5/2/1 r/1 E4/1/1 E5/1/3 D#5/1/2",
            turn,
            "A4/2/1 r/1 C4/1/1 E4/1/2 A4/1/3",
            "B4/2/1 r/1 E4/1/1 C5/1/3 B4/1/2",
            "A4/6/1",
        ]
    )
    a, e = "A1/1/3 E2/1/2 A2/1/1 r/3", "E1/1/3 E2/1/2 G#2/1/1 r/3"
    lh = " ".join(["r/8", a, e, a, "r/6", a, e, "A1/1/3 E2/1/2 A2/4/1"])
    return _song("fur_elise", 320, 6, [("right", rh), ("left", lh)])  # sixteenth = 0.6 s


_BUILDERS = {
    "twinkle": _twinkle,
    "ode_to_joy": _ode_to_joy,
    "hot_cross_buns": _hot_cross_buns,
    "prelude": _prelude,
    "fur_elise": _fur_elise,
}
SONG_IDS = tuple(_BUILDERS)
HORIZONS = {"twinkle": 160, "ode_to_joy": 330, "hot_cross_buns": 160, "prelude": 330, "fur_elise": 320}
_ALIASES = {
    "twinkletwinkle": "twinkle",
    "twinkletwinklelittlestar": "twinkle",
    "odetojoy": "ode_to_joy",
    "hotcrossbuns": "hot_cross_buns",
    "preludeinc": "prelude",
    "bachprelude": "prelude",
    "furelise": "fur_elise",
    "fuerelise": "fur_elise",
    "fürelise": "fur_elise",
}
_CACHE: dict[str, Song] = {}


def get_song(song: str | Song) -> Song:
    """A song by id (``twinkle``, ``ode_to_joy``, ``hot_cross_buns``, ``prelude``, ``fur_elise``, or the
    public code's names such as ``odetojoy``), a path to a ``.mid`` file, or a ``Song`` as is."""
    if isinstance(song, Song):
        return song
    if not isinstance(song, str):
        raise UserError(f"song must be a song id or a MIDI path, not {type(song).__name__}")
    if song.lower().endswith((".mid", ".midi")):
        return load_midi(song)
    key = song.strip().lower()
    squashed = re.sub(r"[^a-zü]", "", key)
    sid = key if key in _BUILDERS else _ALIASES.get(squashed, squashed if squashed in _BUILDERS else None)
    if sid is None:
        sid = next((s for s in _BUILDERS if s.replace("_", "") == squashed), None)
    if sid is None:
        raise UserError(f"unknown song {song!r}; known: {', '.join(SONG_IDS)} (or a path to a .mid file)")
    if sid not in _CACHE:
        _CACHE[sid] = _BUILDERS[sid]()
    return _CACHE[sid]


# ------------------------------------------------------------------------------------------- the wrist path


def wrist_path(song: Song, layout: KeyboardLayout | None = None) -> np.ndarray:
    """(horizon, 2, 2) scripted wrist targets [frame, hand (right, left), (x, y)] in the world frame."""
    layout = layout or KeyboardLayout()
    offsets = np.concatenate([hands.nominal_tip_offsets(s) for s in hands.SIDES])  # (10, 3)
    T = song.horizon
    out = np.zeros((T, 2, 2))
    for h, side in enumerate(hands.SIDES):
        ys, xs = [[] for _ in range(T)], [[] for _ in range(T)]
        for n in song.notes:
            if n.side != side:
                continue
            for t in range(n.start, min(n.end, T)):
                ys[t].append(layout.key_y[n.key] - offsets[n.finger, 1])
                xs[t].append(layout.press_points[n.key, 0] - offsets[n.finger, 0])
        valid = [t for t in range(T) if ys[t]]
        if not valid:  # an idle hand waits in front of the keys at its home side
            home_y = 0.2 if side == "left" else -0.2
            out[:, h] = (layout.press_points[39, 0] - offsets[5 * h + 2, 0], home_y)
            continue
        vy = [float(np.mean(ys[t])) for t in valid]
        vx = [float(np.min(xs[t])) for t in valid]
        frames = np.arange(T)
        out[:, h, 0] = np.interp(frames, valid, vx)
        out[:, h, 1] = np.interp(frames, valid, vy)
    return out


# -------------------------------------------------------------------------------------------- reach checks


def _lateral_reach(finger: str) -> float:
    """Horizontal distance from a finger's lateral joint to its tip at the nominal pose [m]."""
    base, _ = hands._base(finger)
    tip = hands.planar_tip(finger, **hands.nominal_pose(finger))
    return float(np.hypot(*(tip - base)[:2]))


def _reachable(side: str, finger: str, dy: float) -> bool:
    """Can ``finger`` reach a key ``dy`` metres to the side of its nominal tip (+ = +y) from a still wrist?"""
    lo, hi = hands._LATERAL_RANGE[finger]
    if side == "left":
        lo, hi = -hi, -lo
    s = dy / _lateral_reach(finger)
    return bool(np.sin(lo) - 1e-9 <= s <= np.sin(hi) + 1e-9)


def _reach(song: Song) -> str:
    return f"song {song.name!r} needs more than the hands reach:"


def _t(frame: int, hz: int) -> str:
    return f"{max(frame - LEAD_IN, 0) / hz:.2f} s"


def check_playable(song: Song, layout: KeyboardLayout | None = None) -> None:
    """UserError (one line) if a finger holds two keys, a hand cannot reach its notes or the hands collide."""
    layout = layout or KeyboardLayout()
    for n in song.notes:
        if not 0 <= n.key < NUM_KEYS:
            raise UserError(f"song {song.name!r}: key {n.key} is outside the 88-key piano")
        if not 0 <= n.finger < 10:
            raise UserError(f"song {song.name!r}: finger {n.finger} is not 0–9")
        if not 0 <= n.start < n.end <= song.horizon:
            where = f"note {note_name(n.key)} at frames {n.start}–{n.end}"
            raise UserError(f"song {song.name!r}: {where} is outside the horizon of {song.horizon}")
    fk = np.full((song.horizon, 10), -1)
    for n in song.notes:
        clash = fk[n.start : n.end, n.finger]
        conflict = (clash >= 0) & (clash != n.key)
        if conflict.any():
            i = int(np.argmax(conflict))
            side, finger = hands.finger_of(n.finger)
            both = f"{note_name(int(clash[i]))} and {note_name(n.key)}"
            when = _t(n.start + i, song.control_hz)
            raise UserError(
                f"song {song.name!r}: the {side} {finger} finger must hold {both} at once at {when}"
            )
        fk[n.start : n.end, n.finger] = n.key
    path = wrist_path(song, layout)
    offsets = np.concatenate([hands.nominal_tip_offsets(s) for s in hands.SIDES])
    for t in range(song.horizon):
        for fid in np.flatnonzero(fk[t] >= 0):
            side, finger = hands.finger_of(int(fid))
            h = hands.SIDES.index(side)
            dy = layout.key_y[fk[t, fid]] - (path[t, h, 1] + offsets[fid, 1])
            if not _reachable(side, finger, dy):
                what = f"the {side} {finger} finger cannot reach {note_name(int(fk[t, fid]))}"
                why = f"{abs(dy) * 100:.1f} cm from where the wrist puts it"
                raise UserError(f"{_reach(song)} at {_t(t, song.control_hz)} {what} ({why})")
    gap = path[:, 1, 1] - path[:, 0, 1]  # left wrist y − right wrist y
    sep = hands.inner_extent() * 2
    bad = np.flatnonzero(gap < sep - 1e-9)
    if len(bad):
        t = int(bad[0])
        why = f"{gap[t] * 100:.1f} cm apart, they need {sep * 100:.1f} cm"
        raise UserError(f"{_reach(song)} at {_t(t, song.control_hz)} the hands would overlap ({why})")


# ---------------------------------------------------------------------------------------------- MIDI import


@dataclass(frozen=True)
class MidiNote:
    pitch: int
    start_s: float
    end_s: float
    track: int


def read_midi_notes(path: str | Path) -> list[MidiNote]:
    """Every note of a MIDI file with times in seconds (tempo map applied), or a UserError."""
    import mido

    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such MIDI file")
    try:
        mid = mido.MidiFile(str(path))
    except Exception as exc:  # mido raises OSError, EOFError, ValueError, KeyError … on bad data
        raise UserError(f"{path}: not a MIDI file ({type(exc).__name__}: {exc})") from None
    if mid.type == 2:
        raise UserError(f"{path}: MIDI type 2 (independent sequences) is not supported")
    tempo_changes = [(0, 500000)]
    for track in mid.tracks:
        tick = 0
        for msg in track:
            tick += msg.time
            if msg.type == "set_tempo":
                tempo_changes.append((tick, msg.tempo))
    tempo_changes.sort(key=lambda x: x[0])
    tpb = mid.ticks_per_beat

    def seconds(tick: int) -> float:
        s, last_tick, tempo = 0.0, 0, 500000
        for ct, ctempo in tempo_changes:
            if ct >= tick:
                break
            s += (ct - last_tick) * tempo / (tpb * 1e6)
            last_tick, tempo = ct, ctempo
        return s + (tick - last_tick) * tempo / (tpb * 1e6)

    notes = []
    for ti, track in enumerate(mid.tracks):
        tick, open_notes = 0, {}
        for msg in track:
            tick += msg.time
            if msg.type == "note_on" and msg.velocity > 0:
                open_notes.setdefault((msg.channel, msg.note), []).append(tick)
            elif msg.type == "note_off" or (msg.type == "note_on" and msg.velocity == 0):
                starts = open_notes.get((msg.channel, msg.note))
                if starts:
                    s = starts.pop(0)
                    notes.append(MidiNote(msg.note, seconds(s), seconds(tick), ti))
        for (_, pitch), starts in open_notes.items():  # notes never released end with their track
            notes += [MidiNote(pitch, seconds(s), seconds(tick), ti) for s in starts]
    if not notes:
        raise UserError(f"{path}: the MIDI file has no notes")
    outside = [n for n in notes if not MIDI_LOW <= n.pitch <= MIDI_HIGH]
    if outside:
        n = outside[0]
        where = f"note {n.pitch} (MIDI) at {n.start_s:.2f} s"
        raise UserError(f"{path}: {where} is outside the 88-key piano (MIDI 21–108)")
    return sorted(notes, key=lambda n: (n.start_s, n.pitch))


def assign_hands(notes: list[MidiNote], split_midi: int = 60) -> list[str]:
    """Right/left per note: of two note tracks the higher is the right hand, else split at ``split_midi``."""
    tracks = sorted({n.track for n in notes})
    if len(tracks) == 2:
        mean = {t: np.mean([n.pitch for n in notes if n.track == t]) for t in tracks}
        right = max(tracks, key=lambda t: mean[t])
        return ["right" if n.track == right else "left" for n in notes]
    return ["right" if n.pitch >= split_midi else "left" for n in notes]


def auto_fingering(
    events: list[tuple[int, int, int, str]],
    usable: tuple[str, ...] = USABLE_FINGERS,
    layout: KeyboardLayout | None = None,
    name: str = "midi",
    hz: int = CONTROL_HZ,
) -> list[Note]:
    """Fingers for (key, start, end, side) events, greedily, onset by onset within each hand.

    New notes go to free fingers in keyboard order (fingers never cross: for both hands the finger order
    along the keyboard must match the key order of the notes sounding together); among the allowed
    choices the one that moves the wrist (the mean of key y − finger offset, as the scripted path) least
    wins, a re-struck key keeps its finger, and ties go to the middle finger.
    """
    layout = layout or KeyboardLayout()
    out: list[Note] = []
    for h, side in enumerate(hands.SIDES):
        offsets = hands.nominal_tip_offsets(side)
        fidx = [hands.FINGERS.index(f) for f in usable]
        # keyboard order (low key = +y first): right hand thumb→pinky, left hand pinky→thumb
        order = sorted(fidx, key=lambda i: -offsets[i, 1])
        ev = sorted((e for e in events if e[3] == side), key=lambda e: (e[1], e[0]))
        held: list[tuple[int, int, int]] = []  # (key, end, finger index)
        last_finger: dict[int, int] = {}
        wrist_y = None
        for onset, group in itertools.groupby(ev, key=lambda e: e[1]):
            group = sorted(group, key=lambda e: e[0])
            held = [x for x in held if x[1] > onset]
            busy = {x[2] for x in held}
            free = [i for i in order if i not in busy]
            if len(group) > len(free):
                names = " ".join(note_name(e[0]) for e in group)
                what = f"the {side} hand must play {names} with {len(free)} free of its {len(usable)} fingers"
                raise UserError(f"{name} needs more than the hands reach: at {_t(onset, hz)} {what}")
            best, best_cost = None, np.inf
            for combo in itertools.combinations(free, len(group)):
                assign = list(zip([e[0] for e in group], combo, strict=True)) + [(k, f) for k, _, f in held]
                keys_sorted = sorted(assign, key=lambda a: a[0])
                ranks = [order.index(f) for _, f in keys_sorted]
                if ranks != sorted(ranks):
                    continue  # fingers would cross
                ys = [layout.key_y[k] - offsets[f, 1] for k, f in assign]
                wy = float(np.mean(ys))
                if not all(
                    _reachable(side, hands.FINGERS[f], layout.key_y[k] - (wy + offsets[f, 1]))
                    for k, f in assign
                ):
                    continue
                cost = 0.0 if wrist_y is None else abs(wy - wrist_y)
                cost += sum(0.05 for (k, f) in assign[: len(group)] if last_finger.get(k, f) != f)
                cost += 1e-4 * sum(
                    abs(order.index(f) - (len(order) - 1) / 2) for _, f in assign[: len(group)]
                )
                if cost < best_cost:
                    best, best_cost = (combo, wy), cost
            if best is None:
                names = " ".join(note_name(e[0]) for e in group)
                what = f"the {side} hand cannot span {names} together with the keys it holds"
                raise UserError(f"{name} needs more than the hands reach: at {_t(onset, hz)} {what}")
            combo, wrist_y = best
            for (key, start, end, _), fi in zip(group, combo, strict=True):
                out.append(Note(key, start, end, 5 * h + fi))
                held.append((key, end, fi))
                last_finger[key] = fi
    return out


def load_midi(
    path: str | Path,
    name: str | None = None,
    control_hz: int = CONTROL_HZ,
    lead_in: int = LEAD_IN,
    tail: int = 5,
    split_midi: int = 60,
    usable: tuple[str, ...] = USABLE_FINGERS,
    max_horizon: int = 3000,
) -> Song:
    """A user's MIDI file as a Song: leading silence trimmed, quantised to ``control_hz``, hands assigned
    (two note tracks, else a split at middle C), fingered by ``auto_fingering`` and checked for reach.
    Any problem is a UserError with one line."""
    path = Path(path)
    name = name or path.stem
    notes = read_midi_notes(path)
    t0 = notes[0].start_s
    sides = assign_hands(notes, split_midi)
    events = []
    for n, side in zip(notes, sides, strict=True):
        start = lead_in + int(round((n.start_s - t0) * control_hz))
        end = max(start + 1, lead_in + int(round((n.end_s - t0) * control_hz)))
        events.append((midi_to_key(n.pitch), start, end, side))
    # the same key struck twice in one frame is one press; a repeat that starts before the key's previous
    # note ends cuts that note short (make_song then leaves a one-frame release before the re-strike)
    longest: dict[tuple[int, int], tuple[int, int, int, str]] = {}
    for e in events:
        if (e[0], e[1]) not in longest or e[2] > longest[(e[0], e[1])][2]:
            longest[(e[0], e[1])] = e
    events = []
    for key in sorted({k for k, _ in longest}):
        run = sorted((e for (k, _), e in longest.items() if k == key), key=lambda e: e[1])
        for a, b in zip(run, [*run[1:], None]):
            end = a[2] if b is None else min(a[2], b[1])
            events.append((a[0], a[1], end, a[3]))
    events.sort(key=lambda e: (e[1], e[0]))
    horizon = max(e[2] for e in events) + tail
    if horizon > max_horizon:
        limit = f"the {max_horizon / control_hz:.0f} s an episode may last"
        raise UserError(f"{path}: {horizon / control_hz:.0f} s of music is longer than {limit}")
    fingered = auto_fingering(events, usable=usable, name=str(path), hz=control_hz)
    song = make_song(name, fingered, horizon, check=False)
    try:
        check_playable(song)
    except UserError as exc:
        raise UserError(f"{path}: {exc}") from None
    return song
