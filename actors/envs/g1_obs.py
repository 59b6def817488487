"""Observation and action layout of `dexray/G1PlacePick-v0` (layout id `OBS_LAYOUT`, kept stable for the
vision student that distils this teacher).

Frames: "heading frame" = at the pelvis, z up, x along the pelvis heading (yaw only). Every entry is
multiplied by its scale and the whole vector clipped to ±10, so the network sees O(1) numbers.

``proprio`` (deployable: what a real G1 measures itself), 154 entries:

==================  ====  ===========================================================  =========
entry               size  meaning                                                      scale
==================  ====  ===========================================================  =========
base_ang_vel        3     pelvis angular velocity, pelvis frame, rad/s                 0.25
projected_gravity   3     unit gravity in the pelvis frame                             1
joint_pos           43    q − default pose, `layout.JOINT_NAMES` order (29 body, 14 hand) 1
joint_vel           43    q̇, same order, rad/s                                         0.1
previous_action     31    the last action (normalised, see below)                      1
command             31    the accumulated WBC command entries the action drives         see below
==================  ====  ===========================================================  =========

``privileged`` (simulation only), 89 entries:

==================  ====  ===========================================================  =========
base_lin_vel        3     pelvis linear velocity, heading frame, m/s                    1
finger_forces       8     contact normal force on (palm, thumb, index, middle) of the  1/20
                          left then right hand, N
stage               5     one-hot: walk, preplace, place, grasp, turn                   1
stage_time          1     seconds in the current stage                                  0.1
holding             1     1 when an object is in the right hand                         1
place_target        3     where the held object's centre goes, heading frame, m         1
lift_target         3     where the object to pick up must be lifted to, heading frame  1
stand_target        4     pelvis stand pose of the current stage: x, y (heading frame),  1
                          cos, sin of the yaw error
palms               6     left, right palm sites, heading frame, m                      1
objects             36    3 × [position (3), rotation (first two columns, 6), linear    1
                          velocity (3)], heading frame, in role order: held object,
                          object to pick up, the third one (zeros where a role is empty)
tables              10    2 × [front-edge centre on the top (3), cos, sin of yaw (2)]    1
tray                9     position (3), rotation (first two columns, 6)                 1
==================  ====  ===========================================================  =========

The teacher's flat observation (``obs_mode="teacher"``) is ``proprio`` followed by ``privileged`` (243).

Action (31, each in [−1, 1]), `ACTION_NAMES`: Δvx, Δvy, Δyaw-rate, Δq of the 14 arm joints (left arm
then right arm, `layout.ARM_JOINTS` order), Δq of the 14 finger joints (`layout.HAND_JOINT_NAMES`).
Delta mode (default): command ← clip(command + `ACTION_SCALE` · a, `command.bounds()`), once per policy
step; absolute mode: command = low + (a + 1)/2 · (high − low) over the same bounds. Base height and the
waist stay at their defaults (the digest's action tuple has no Δheight). The command entries scaled for
``command``: velocities ÷ 0.5, joint targets in rad.
"""

from __future__ import annotations

import numpy as np

from dexray.actors.wbc.command import FINGER_SLICE, UPPER_SLICE
from dexray.assets.g1.layout import ARM_JOINTS, HAND_JOINT_NAMES, N_HAND, UPPER_BODY_JOINT_NAMES

OBS_LAYOUT = "dexray-g1-placepick-obs-v1"

ARM_NAMES = tuple(j.name for j in ARM_JOINTS)
ACTION_NAMES: tuple[str, ...] = (
    ("d_vx", "d_vy", "d_yaw_rate")
    + tuple(f"d_{n}" for n in ARM_NAMES)
    + tuple(f"d_{n}" for n in HAND_JOINT_NAMES)
)
ACTION_DIM = len(ACTION_NAMES)
# command-vector entries the action drives (see dexray.actors.wbc.command)
ACTION_COMMAND_INDEX = np.array(
    [0, 1, 2]
    + [UPPER_SLICE.start + UPPER_BODY_JOINT_NAMES.index(n) for n in ARM_NAMES]
    + list(range(FINGER_SLICE.start, FINGER_SLICE.start + N_HAND))
)
# per-step delta at |a| = 1 (policy at 10 Hz: 0.5 m/s², 1 rad/s², 1 rad/s on every joint target). Small
# enough that PPO's initial exploration noise (σ = 0.5) random-walks the command slowly (a held object
# is not dropped within the first second), large enough for the demonstrator's motions.
ACTION_SCALE = np.array([0.05, 0.05, 0.1] + [0.1] * len(ARM_NAMES) + [0.1] * N_HAND)
COMMAND_OBS_SCALE = np.array([2.0, 2.0, 2.0] + [1.0] * (len(ARM_NAMES) + N_HAND))

PROPRIO_LAYOUT: tuple[tuple[str, int, float], ...] = (
    ("base_ang_vel", 3, 0.25),
    ("projected_gravity", 3, 1.0),
    ("joint_pos", 43, 1.0),
    ("joint_vel", 43, 0.1),
    ("previous_action", ACTION_DIM, 1.0),
    ("command", ACTION_DIM, 1.0),  # scaled by COMMAND_OBS_SCALE before
)
PRIVILEGED_LAYOUT: tuple[tuple[str, int, float], ...] = (
    ("base_lin_vel", 3, 1.0),
    ("finger_forces", 8, 1.0 / 20.0),
    ("stage", 5, 1.0),
    ("stage_time", 1, 0.1),
    ("holding", 1, 1.0),
    ("place_target", 3, 1.0),
    ("lift_target", 3, 1.0),
    ("stand_target", 4, 1.0),
    ("palms", 6, 1.0),
    ("objects", 36, 1.0),
    ("tables", 10, 1.0),
    ("tray", 9, 1.0),
)
PROPRIO_DIM = sum(n for _, n, _ in PROPRIO_LAYOUT)
PRIVILEGED_DIM = sum(n for _, n, _ in PRIVILEGED_LAYOUT)
TEACHER_DIM = PROPRIO_DIM + PRIVILEGED_DIM
OBS_CLIP = 10.0


def _scales(layout) -> np.ndarray:
    return np.concatenate([np.full(n, s) for _, n, s in layout]).astype(np.float32)


PROPRIO_SCALE, PRIVILEGED_SCALE = _scales(PROPRIO_LAYOUT), _scales(PRIVILEGED_LAYOUT)


def slices(layout) -> dict[str, slice]:
    """Name → slice of each entry in a layout (for readers of the observation)."""
    out, start = {}, 0
    for name, n, _ in layout:
        out[name] = slice(start, start + n)
        start += n
    return out


def _pick_object_position() -> slice:
    objects = slices(PRIVILEGED_LAYOUT)["objects"]  # roles held, pick, third; 12 entries each
    return slice(objects.start + 12, objects.start + 15)


PICK_OBJECT_POSITION = _pick_object_position()  # in the privileged vector: the object to pick up, m


def teacher_slices() -> dict[str, slice]:
    """Name → slice in the teacher's flat vector (proprio entries, then privileged ones)."""
    out = slices(PROPRIO_LAYOUT)
    out.update(
        {k: slice(v.start + PROPRIO_DIM, v.stop + PROPRIO_DIM) for k, v in slices(PRIVILEGED_LAYOUT).items()}
    )
    return out


def pack(parts: dict[str, np.ndarray], layout, scale: np.ndarray) -> np.ndarray:
    """Concatenate `parts` in layout order, scale and clip (float32)."""
    vec = np.concatenate([np.asarray(parts[name], dtype=np.float64).reshape(n) for name, n, _ in layout])
    return np.clip(vec * scale, -OBS_CLIP, OBS_CLIP).astype(np.float32)


assert PROPRIO_DIM == 154 and PRIVILEGED_DIM == 89 and ACTION_DIM == 31
