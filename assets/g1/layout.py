"""The published Unitree G1 joint layout: 29 body joints plus two 7-DoF three-finger (Dex3-1) hands.

One table, used by the procedural model, the joint mapping of user MJCFs and the whole-body controller, so
the three can never disagree on a name, an order, a limit or a torque. Names and limits follow Unitree's
published G1 29-DoF (rev 1.0) description and its Dex3-1 hands (as in MuJoCo Menagerie's
``g1_with_hands.xml``); the canonical order is Unitree's SDK order (legs, waist, arms) then the hands.

Angles are radians, torques N·m. Axes are in the joint's own body frame (x forward, y left, z up at the
zero pose): pitch about y, roll about x, yaw about z. At the zero pose the legs are straight, the upper
arms hang down and the forearms point forward (the elbow's zero is a right angle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class JointSpec:
    """One actuated joint: its canonical name, axis, range and torque limit."""

    name: str
    axis: tuple[float, float, float]
    lower: float
    upper: float
    torque: float


_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


def _leg(side: str) -> list[JointSpec]:
    roll = (-0.5236, 2.9671) if side == "left" else (-2.9671, 0.5236)
    return [
        JointSpec(f"{side}_hip_pitch_joint", _Y, -2.5307, 2.8798, 88.0),
        JointSpec(f"{side}_hip_roll_joint", _X, *roll, 139.0),
        JointSpec(f"{side}_hip_yaw_joint", _Z, -2.7576, 2.7576, 88.0),
        JointSpec(f"{side}_knee_joint", _Y, -0.087267, 2.8798, 139.0),
        JointSpec(f"{side}_ankle_pitch_joint", _Y, -0.87267, 0.5236, 50.0),
        JointSpec(f"{side}_ankle_roll_joint", _X, -0.2618, 0.2618, 50.0),
    ]


def _arm(side: str) -> list[JointSpec]:
    roll = (-1.5882, 2.2515) if side == "left" else (-2.2515, 1.5882)
    return [
        JointSpec(f"{side}_shoulder_pitch_joint", _Y, -3.0892, 2.6704, 25.0),
        JointSpec(f"{side}_shoulder_roll_joint", _X, *roll, 25.0),
        JointSpec(f"{side}_shoulder_yaw_joint", _Z, -2.618, 2.618, 25.0),
        JointSpec(f"{side}_elbow_joint", _Y, -1.0472, 2.0944, 25.0),
        JointSpec(f"{side}_wrist_roll_joint", _X, -1.972222, 1.972222, 25.0),
        JointSpec(f"{side}_wrist_pitch_joint", _Y, -1.614430, 1.614430, 5.0),
        JointSpec(f"{side}_wrist_yaw_joint", _Z, -1.614430, 1.614430, 5.0),
    ]


def _hand(side: str) -> list[JointSpec]:
    """Dex3-1: a thumb (3 joints) and index and middle fingers (2 each); the ranges mirror left/right."""
    s = 1.0 if side == "left" else -1.0

    def rng(lo: float, hi: float) -> tuple[float, float]:
        return (lo, hi) if s > 0 else (-hi, -lo)

    p = f"{side}_hand"
    return [
        JointSpec(f"{p}_thumb_0_joint", _Y, -1.0472, 1.0472, 2.45),
        JointSpec(f"{p}_thumb_1_joint", _Z, *rng(-0.724312, 1.0472), 1.4),
        JointSpec(f"{p}_thumb_2_joint", _Z, *rng(0.0, 1.74533), 1.4),
        JointSpec(f"{p}_middle_0_joint", _Z, *rng(-1.5708, 0.0), 1.4),
        JointSpec(f"{p}_middle_1_joint", _Z, *rng(-1.74533, 0.0), 1.4),
        JointSpec(f"{p}_index_0_joint", _Z, *rng(-1.5708, 0.0), 1.4),
        JointSpec(f"{p}_index_1_joint", _Z, *rng(-1.74533, 0.0), 1.4),
    ]


LEG_JOINTS: tuple[JointSpec, ...] = tuple(_leg("left") + _leg("right"))
WAIST_JOINTS: tuple[JointSpec, ...] = (
    JointSpec("waist_yaw_joint", _Z, -2.618, 2.618, 88.0),
    JointSpec("waist_roll_joint", _X, -0.52, 0.52, 50.0),
    JointSpec("waist_pitch_joint", _Y, -0.52, 0.52, 50.0),
)
ARM_JOINTS: tuple[JointSpec, ...] = tuple(_arm("left") + _arm("right"))
HAND_JOINTS: tuple[JointSpec, ...] = tuple(_hand("left") + _hand("right"))

BODY_JOINTS: tuple[JointSpec, ...] = LEG_JOINTS + WAIST_JOINTS + ARM_JOINTS  # the 29, in SDK order
ALL_JOINTS: tuple[JointSpec, ...] = BODY_JOINTS + HAND_JOINTS  # 29 + 14 = 43
UPPER_BODY_JOINTS: tuple[JointSpec, ...] = WAIST_JOINTS + ARM_JOINTS  # what a WBC command sets directly

JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in ALL_JOINTS)
BODY_JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in BODY_JOINTS)
LEG_JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in LEG_JOINTS)
UPPER_BODY_JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in UPPER_BODY_JOINTS)
HAND_JOINT_NAMES: tuple[str, ...] = tuple(j.name for j in HAND_JOINTS)

N_BODY, N_HAND, N_LEG, N_UPPER = len(BODY_JOINTS), len(HAND_JOINTS), len(LEG_JOINTS), len(UPPER_BODY_JOINTS)
assert (N_BODY, N_HAND) == (29, 14)


def limits(joints: tuple[JointSpec, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) arrays of a joint group, in the group's order."""
    return np.array([j.lower for j in joints]), np.array([j.upper for j in joints])


def by_name() -> dict[str, JointSpec]:
    return {j.name: j for j in ALL_JOINTS}


# The standing pose at the default 0.74 m pelvis height (feet under the hips, flat) with the forearms
# held forward and a little down. Negative shoulder/hip pitch swings the limb forward; a positive elbow
# straightens the arm (its zero is a right angle).
_DEFAULT_LEG = {"hip_pitch": -0.365, "knee": 0.77, "ankle_pitch": -0.405}
_DEFAULT_ARM = {"shoulder_pitch": -0.20, "shoulder_roll": 0.15, "elbow": 0.50}


def default_pose() -> dict[str, float]:
    """Joint targets of the default standing pose (hands open); roll joints mirror left/right."""
    pose = dict.fromkeys(JOINT_NAMES, 0.0)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        for k, v in _DEFAULT_LEG.items():
            pose[f"{side}_{k}_joint"] = v
        for k, v in _DEFAULT_ARM.items():
            pose[f"{side}_{k}_joint"] = sign * v if "roll" in k else v
    return pose


def default_vector(names: tuple[str, ...]) -> np.ndarray:
    pose = default_pose()
    return np.array([pose[n] for n in names])


def hand_closure(side: str, closure: float) -> dict[str, float]:
    """Finger targets for a power grasp: 0 = open, 1 = closed (thumb opposed, index and middle curled).

    The fingers curl towards the palm side (-y for the left hand, +y for the right) and the thumb sweeps
    towards the fingertips; the signs follow the mirrored ranges above.
    """
    c = float(np.clip(closure, 0.0, 1.0))
    s = 1.0 if side == "left" else -1.0
    p = f"{side}_hand"
    return {
        f"{p}_thumb_0_joint": 0.0,
        f"{p}_thumb_1_joint": s * 0.45 * c,
        f"{p}_thumb_2_joint": s * 1.10 * c,
        f"{p}_middle_0_joint": -s * 1.05 * c,
        f"{p}_middle_1_joint": -s * 1.10 * c,
        f"{p}_index_0_joint": -s * 1.05 * c,
        f"{p}_index_1_joint": -s * 1.10 * c,
    }
