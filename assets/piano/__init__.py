"""The HandelBot piano: an 88-key keyboard, two DG-5F-layout hands and the songs they play.

``keyboard`` (RoboPianist geometry and key dynamics, MIDI numbering, note events), ``hands`` (the DG-5F
layout), ``scene`` (both compiled into one MuJoCo model) and ``songs`` (the paper's five songs with
fingering, the scripted wrist path, MIDI import).
"""

from dexray.assets.piano.keyboard import (
    NUM_KEYS,
    KeyboardLayout,
    KeyParams,
    key_to_midi,
    midi_to_key,
    note_events,
)
from dexray.assets.piano.scene import Scene, SceneParams, build_scene
from dexray.assets.piano.songs import HORIZONS, SONG_IDS, Note, Song, get_song, load_midi, wrist_path

__all__ = [
    "HORIZONS",
    "NUM_KEYS",
    "SONG_IDS",
    "KeyParams",
    "KeyboardLayout",
    "Note",
    "Scene",
    "SceneParams",
    "Song",
    "build_scene",
    "get_song",
    "key_to_midi",
    "load_midi",
    "midi_to_key",
    "note_events",
    "wrist_path",
]
