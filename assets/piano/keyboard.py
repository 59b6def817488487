"""An 88-key piano built procedurally with RoboPianist's published geometry and key dynamics.

Geometry and dynamics follow google-research/robopianist ``models/piano/piano_constants.py`` and
``piano_mjcf.py``: white keys 0.15 × 0.0225 × 0.0225 m with 1 mm gaps, black keys 0.09 × 0.01 × 0.018 m
raised so their top is 12.5 mm above the white keys, each key a hinge at its back end with range
[0, atan(travel / length)] (10 mm white, 8 mm black travel), stiffness 2 N·m/rad about a −1° spring
reference, damping 0.05, armature 0.001, mass 0.04 / 0.02 kg; keys do not collide with each other
(contype 0, conaffinity 1). A key is *active* (sounding) when its angle is within 0.5° of full travel.
One deliberate change (``KeyParams.rest``): by default a key rests on its spring balanced against gravity
at q = 0 instead of on RoboPianist's preloaded stop, which keeps 88 limit constraints out of the solver at
rest (the same travel, activation angle and, within 4 %, the same press force).

World frame (HandelBot's, not RoboPianist's): the player sits at −x and faces +x, z is up. The keys run
along y, and the piano's local RoboPianist frame is turned 180° about z, so the front edge of the white keys
lies at x = 0, the hinges and the black keys lie deeper (+x) and A0 (key 0, MIDI 21) is at +y, on the
player's left. So "minimum X of the notes" picks the press point nearest the player, as in the digest.

Key index k ∈ [0, 87] is MIDI note 21 + k. ``note_events`` turns successive activation vectors into
MIDI-like note-on / note-off events.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import atan, radians

import mujoco
import numpy as np

NUM_KEYS = 88
NUM_WHITE_KEYS = 52
MIDI_LOW = 21  # A0
MIDI_HIGH = 108  # C8

WHITE_KEY_WIDTH = 0.0225
WHITE_KEY_LENGTH = 0.15
WHITE_KEY_HEIGHT = 0.0225
SPACING_BETWEEN_WHITE_KEYS = 0.001
BLACK_KEY_WIDTH = 0.01
BLACK_KEY_LENGTH = 0.09
BLACK_KEY_HEIGHT = 0.018
BLACK_OFFSET_FROM_WHITE = 0.0125  # black key top above white key top
PIANO_LENGTH = NUM_WHITE_KEYS * WHITE_KEY_WIDTH + (NUM_WHITE_KEYS - 1) * SPACING_BETWEEN_WHITE_KEYS
WHITE_PITCH = WHITE_KEY_WIDTH + SPACING_BETWEEN_WHITE_KEYS  # centre-to-centre white key spacing

WHITE_KEY_TRAVEL = 0.01
BLACK_KEY_TRAVEL = 0.008
WHITE_KEY_MAX_ANGLE = atan(WHITE_KEY_TRAVEL / WHITE_KEY_LENGTH)  # 0.0666 rad
BLACK_KEY_MAX_ANGLE = atan(BLACK_KEY_TRAVEL / BLACK_KEY_LENGTH)  # 0.0885 rad
WHITE_KEY_MASS = 0.04
BLACK_KEY_MASS = 0.02
KEY_SPRINGREF = radians(-1.0)
KEY_STIFFNESS = 2.0
KEY_DAMPING = 0.05
KEY_ARMATURE = 0.001
ACTIVATION_MARGIN = 0.00872665  # 0.5°: active when |q − q_max| ≤ this

BASE_HEIGHT = 0.04
BASE_LENGTH = 0.1

# the key bed (the joint's travel limit): MuJoCo's default limit lets a 7.5 N·m DG-5F finger push a key
# 70 % past its travel; with the key contacts' time constant and a harder impedance it yields ~0.01 rad at
# 4 N·m of finger torque (activation is unaffected: it only needs the last 0.5° of travel)
KEY_BED_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)

# fingering target on a key, as RoboPianist: 0.35 of the half-length in front of the key's centre, on top
PRESS_POINT_FRACTION = 0.35

_WHITE_IN_OCTAVE = (0, 2, 4, 5, 7, 9, 11)  # pitch classes of the white keys, C = 0
NOTE_NAMES = ("C", "C#", "D", "D#", "E", "F", "F#", "G", "G#", "A", "A#", "B")


def is_black(key: int) -> bool:
    return (key + MIDI_LOW) % 12 not in _WHITE_IN_OCTAVE


BLACK_KEYS = tuple(k for k in range(NUM_KEYS) if is_black(k))
WHITE_KEYS = tuple(k for k in range(NUM_KEYS) if not is_black(k))
assert len(WHITE_KEYS) == NUM_WHITE_KEYS and len(BLACK_KEYS) == 36


def key_to_midi(key: int) -> int:
    return MIDI_LOW + int(key)


def midi_to_key(midi: int) -> int:
    return int(midi) - MIDI_LOW


def note_name(key: int) -> str:
    """'A0' … 'C8' (sharps only)."""
    midi = key_to_midi(key)
    return f"{NOTE_NAMES[midi % 12]}{midi // 12 - 1}"


def parse_note(name: str) -> int:
    """Key index of a note name like 'C4', 'F#5', 'Bb3', 'D#5' (middle C = C4 = MIDI 60 = key 39)."""
    s = name.strip()
    letter, rest = s[0].upper(), s[1:]
    if letter not in "CDEFGAB":
        raise ValueError(f"bad note name {name!r}")
    pc = {"C": 0, "D": 2, "E": 4, "F": 5, "G": 7, "A": 9, "B": 11}[letter]
    while rest and rest[0] in "#b":
        pc += 1 if rest[0] == "#" else -1
        rest = rest[1:]
    octave = int(rest)
    key = midi_to_key(12 * (octave + 1) + pc)
    if not 0 <= key < NUM_KEYS:
        raise ValueError(f"note {name!r} is outside the 88-key piano (A0–C8)")
    return key


def _local_layout() -> tuple[np.ndarray, np.ndarray]:
    """Key centres (x, y, z) in RoboPianist's piano frame (front at +x, A0 at −y) and the black-key mask."""
    centres = np.zeros((NUM_KEYS, 3))
    black = np.array([is_black(k) for k in range(NUM_KEYS)])
    white_ids = np.flatnonzero(~black)
    for i, k in enumerate(white_ids):
        y = -PIANO_LENGTH / 2 + WHITE_KEY_WIDTH / 2 + i * WHITE_PITCH
        centres[k] = (0.0, y, WHITE_KEY_HEIGHT / 2)
    # RoboPianist's placement: the lone A#0 on the gap centre, every other black key on the left edge of
    # the white key above it (0.5 mm off the gap centre, kept as published)
    z_black = WHITE_KEY_HEIGHT + BLACK_OFFSET_FROM_WHITE - BLACK_KEY_HEIGHT / 2
    for k in np.flatnonzero(black):
        lower_white = int(np.searchsorted(white_ids, k)) - 1
        if k == 1:
            y = WHITE_KEY_WIDTH + 0.5 * (-PIANO_LENGTH + SPACING_BETWEEN_WHITE_KEYS)
        else:
            y = -PIANO_LENGTH / 2 + (lower_white + 1) * WHITE_PITCH
        centres[k] = (-WHITE_KEY_LENGTH / 2 + BLACK_KEY_LENGTH / 2, y, z_black)
    return centres, black


@dataclass(frozen=True)
class KeyParams:
    """Key dynamics and the activation rule; defaults are RoboPianist's (the rig perturbs them)."""

    stiffness: float = KEY_STIFFNESS
    damping: float = KEY_DAMPING
    armature: float = KEY_ARMATURE
    springref: float = KEY_SPRINGREF
    activation_margin: float = ACTIVATION_MARGIN  # rad below full travel at which a key counts as pressed
    # "balanced": the spring reference is set so spring and gravity balance at q = 0 and the lower stop sits
    # 0.3° lower, so a resting key has no active limit (88 fewer constraint rows each physics step, 1.7×
    # faster); "limit": RoboPianist's −1° preload against a stop at 0 (``springref`` applies)
    rest: str = "balanced"
    rest_stop: float = -0.005  # rad, the lower stop in "balanced" mode


class KeyboardLayout:
    """Where every key is in the world for a piano whose front edge is at ``front_x`` (see module doc)."""

    def __init__(self, front_x: float = 0.0, base_z: float = 0.0):
        self.front_x, self.base_z = float(front_x), float(base_z)
        local, self.black = _local_layout()
        # world = piano origin + Rz(180°)·local; the piano origin sits half a white key behind the front
        self.origin = np.array([front_x + WHITE_KEY_LENGTH / 2, 0.0, base_z])
        self.centres = self.origin + local * np.array([-1.0, -1.0, 1.0])
        self.half_sizes = np.where(
            self.black[:, None],
            np.array([BLACK_KEY_LENGTH, BLACK_KEY_WIDTH, BLACK_KEY_HEIGHT]) / 2,
            np.array([WHITE_KEY_LENGTH, WHITE_KEY_WIDTH, WHITE_KEY_HEIGHT]) / 2,
        )
        self.max_angle = np.where(self.black, BLACK_KEY_MAX_ANGLE, WHITE_KEY_MAX_ANGLE)
        # press point: 0.35 half-lengths towards the player (−x in the world) from the centre, on the top face
        self.press_points = self.centres + np.stack(
            [-PRESS_POINT_FRACTION * self.half_sizes[:, 0], np.zeros(NUM_KEYS), self.half_sizes[:, 2]], 1
        )
        self.key_y = self.centres[:, 1]
        self.white_top_z = base_z + WHITE_KEY_HEIGHT
        self.black_top_z = base_z + WHITE_KEY_HEIGHT + BLACK_OFFSET_FROM_WHITE

    def activation_angles(self, params: KeyParams = KeyParams()) -> np.ndarray:
        """Joint angle [rad] at and above which each key is active."""
        return self.max_angle - params.activation_margin


def add_piano(
    spec: mujoco.MjSpec,
    layout: KeyboardLayout,
    params: KeyParams = KeyParams(),
    key_solref: tuple[float, float] = (0.01, 1.0),
) -> None:
    """Add the base and 88 hinged keys (bodies ``key_<k>``, joints ``key_joint_<k>``) to ``spec``.

    ``key_solref`` is RoboPianist's (2·physics dt, 1) for dt = 5 ms, used for the key contacts and key beds.
    """
    spec.add_material(name="piano_white", rgba=[0.9, 0.9, 0.9, 1])
    spec.add_material(name="piano_black", rgba=[0.1, 0.1, 0.1, 1])
    spec.add_material(name="piano_base", rgba=[0.15, 0.15, 0.15, 1])
    piano = spec.worldbody.add_body(name="piano", pos=layout.origin, quat=[0, 0, 0, 1])
    base_x = -WHITE_KEY_LENGTH / 2 - 0.5 * BASE_LENGTH - 0.002
    piano.add_geom(
        name="piano_base",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[BASE_LENGTH / 2, PIANO_LENGTH / 2, BASE_HEIGHT / 2],
        pos=[base_x, 0, BASE_HEIGHT / 2],
        material="piano_base",
        contype=0,
        conaffinity=1,
        solref=key_solref,
    )
    if params.rest not in ("balanced", "limit"):
        raise ValueError(f"key rest must be 'balanced' or 'limit', not {params.rest!r}")
    local, black = _local_layout()
    for k in range(NUM_KEYS):
        length, width, height = (
            (BLACK_KEY_LENGTH, BLACK_KEY_WIDTH, BLACK_KEY_HEIGHT)
            if black[k]
            else (WHITE_KEY_LENGTH, WHITE_KEY_WIDTH, WHITE_KEY_HEIGHT)
        )
        mass = BLACK_KEY_MASS if black[k] else WHITE_KEY_MASS
        if params.rest == "balanced":  # gravity torque about the back hinge = spring torque at q = 0
            springref, low = -mass * 9.81 * (length / 2) / params.stiffness, params.rest_stop
        else:
            springref, low = params.springref, 0.0
        body = piano.add_body(name=f"key_{k}", pos=local[k])
        body.add_geom(
            name=f"key_geom_{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[length / 2, width / 2, height / 2],
            mass=mass,
            material="piano_black" if black[k] else "piano_white",
            contype=0,
            conaffinity=1,
            solref=key_solref,
        )
        body.add_joint(
            name=f"key_joint_{k}",
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0, 1, 0],
            pos=[-length / 2, 0, 0],
            range=[low, float(layout.max_angle[k])],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            stiffness=params.stiffness,
            springref=springref,
            damping=params.damping,
            armature=params.armature,
            solref_limit=list(key_solref),
            solimp_limit=list(KEY_BED_SOLIMP),
        )


def note_events(prev: np.ndarray, curr: np.ndarray) -> tuple[list[int], list[int]]:
    """MIDI numbers of the keys that turned on and off between two activation vectors (88 booleans)."""
    prev, curr = np.asarray(prev, bool), np.asarray(curr, bool)
    on = (np.flatnonzero(curr & ~prev) + MIDI_LOW).tolist()
    off = (np.flatnonzero(prev & ~curr) + MIDI_LOW).tolist()
    return on, off
