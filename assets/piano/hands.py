"""Two five-finger hands of the Tesollo DG-5F layout, built procedurally from primitives.

Each finger has four joints as on the DG-5F: a lateral (abduction) joint at its base, then three flexion
joints. The last one is held at 1 rad (the paper's choice, and the public code's 15 + 5 fixed columns): by
default it is a rigid 1 rad bend (``distal="fixed"``), or a hinge servoed to 1 rad (``distal="joint"``).
So 15 joints per hand are commanded: lateral, flex-1, flex-2 of thumb, index, middle, ring, pinky.

Sizes come from the DG-5F URDF (``Dzhange/handelbot`` ``dg5f_right_nothumb.urdf``): finger bases 24.5 mm
apart (index/middle/ring/pinky tip offsets from the wrist line as the public code's ``DY_FINGERS``), phalanx
lengths 26.5 / 38.8 / 38.8 / 25.5 mm, 140 mm from the mount to the finger bases; fingers are 18 mm thick.
That is larger than a human hand, and a finger is nearly as wide as a white key (22.5 mm on a 23.5 mm
pitch), which is why a 1 cm lateral error presses the neighbouring key.

Hand frame (right hand): x towards the keys, y to the player's left, z up; the palm faces down. The left hand
is the mirror image in y. The thumb sits on the inner side, near the palm, angled 10° outwards and parked
above the keys (the public code zeroes it on the robot; it is present and commandable here).

Contacts: only the distal phalanx (capsule, which carries the fingertip) collides, and only with the keys;
fingers, palms and the two hands never collide with each other (RoboPianist's primitive fingertips, cheaper).
The wrist is carried by two slide joints (x, y) on stiff position servos that the env drives along the
scripted path; z and orientation are fixed. Gravity is compensated on every hand body.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

FINGERS = ("thumb", "index", "middle", "ring", "pinky")
SIDES = ("right", "left")  # finger ids 0–4 are the right hand, 5–9 the left (RoboPianist / HandelBot)
JOINTS_PER_FINGER = 4
ACTUATED_PER_FINGER = 3
FINGER_RADIUS = 0.009
DISTAL_ANGLE = 1.0  # rad, the held last joint

# DG-5F (right hand): lateral-joint position in the hand frame, finger yaw, phalanx lengths, joint ranges.
MCP_X = 0.14
_FINGER_BASE_Y = {"index": 0.0274, "middle": 0.0029, "ring": -0.0216, "pinky": -0.0471}
_FINGER_BASE_DX = {"index": -0.004, "middle": 0.0, "ring": -0.008, "pinky": -0.037}
_FINGER_SEGMENTS = (0.0265, 0.0388, 0.0388, 0.0255)
_THUMB_SEGMENTS = (0.042, 0.031, 0.0388, 0.0363)
_THUMB_BASE = (0.06, 0.05, 0.0)
_THUMB_YAW = np.deg2rad(10.0)
# lateral ranges (right hand, + = towards the thumb side); flex ranges from the URDF's joints 2 and 3
_LATERAL_RANGE = {
    "thumb": (-0.3840, 0.8901),
    "index": (-0.4189, 0.6109),
    "middle": (-0.6109, 0.6109),
    "ring": (-0.6109, 0.4189),
    "pinky": (-0.6109, 0.4189),
}
_FLEX1_RANGE = (0.0, 1.95)
_FLEX2_RANGE = (-np.pi / 2, np.pi / 2)

# the pose the fingers rest in (and reset to): fingertips hover above the white keys
NOMINAL = {"lateral": 0.0, "flex1": 0.3, "flex2": 0.2}
THUMB_NOMINAL = {"lateral": 0.0, "flex1": 0.15, "flex2": 0.0}  # off the flex-1 limit


@dataclass(frozen=True)
class HandParams:
    """Servo and body parameters of both hands (the rig perturbs kp / latency on its own side)."""

    finger_kp: float = 20.0  # N·m/rad
    finger_dampratio: float = 1.0
    finger_armature: float = 0.002  # kg m², geared-motor reflected inertia; keeps the servo stable at 5 ms
    finger_force: float = 7.5  # N·m, the DG-5F joint effort limit
    wrist_kp: float = 1e4  # N/m
    wrist_dampratio: float = 1.0
    finger_mass: float = 0.045
    palm_mass: float = 0.8
    hover: float = 0.015  # fingertip height above the white keys in the nominal pose [m]
    distal: str = "fixed"  # "fixed" (rigid 1 rad bend) or "joint" (hinge servoed to 1 rad)


def finger_id(side: str, finger: str) -> int:
    return SIDES.index(side) * 5 + FINGERS.index(finger)


def finger_of(fid: int) -> tuple[str, str]:
    return SIDES[fid // 5], FINGERS[fid % 5]


def layout_joint_names(side: str) -> list[str]:
    """The 20 DG-5F joints of one hand, in the URDF's order (finger-major, joint 1 = lateral)."""
    p = side[0]
    return [f"{p}h_{f}_j{j}" for f in FINGERS for j in range(1, JOINTS_PER_FINGER + 1)]


def actuated_joint_names(side: str) -> list[str]:
    """The 15 commanded joints of one hand: lateral, flex-1, flex-2 of each finger."""
    p = side[0]
    return [f"{p}h_{f}_j{j}" for f in FINGERS for j in range(1, ACTUATED_PER_FINGER + 1)]


def to_layout20(q15: np.ndarray) -> np.ndarray:
    """15 commanded columns per hand → the DG-5F's 20 by appending the held last joint (1 rad)."""
    q15 = np.asarray(q15, dtype=float)
    q = q15.reshape(*q15.shape[:-1], 5, 3)
    fixed = np.full((*q.shape[:-1], 1), DISTAL_ANGLE)
    return np.concatenate([q, fixed], -1).reshape(*q15.shape[:-1], 20)


def _segments(finger: str) -> tuple[float, ...]:
    return _THUMB_SEGMENTS if finger == "thumb" else _FINGER_SEGMENTS


def _base(finger: str) -> tuple[np.ndarray, float]:
    """Lateral-joint position and yaw of a right-hand finger in the hand frame."""
    if finger == "thumb":
        return np.array(_THUMB_BASE), float(_THUMB_YAW)
    return np.array([MCP_X + _FINGER_BASE_DX[finger], _FINGER_BASE_Y[finger], 0.0]), 0.0


def nominal_pose(finger: str) -> dict[str, float]:
    return THUMB_NOMINAL if finger == "thumb" else NOMINAL


def planar_tip(finger: str, lateral: float, flex1: float, flex2: float) -> np.ndarray:
    """Right-hand fingertip (the bottom of the distal capsule along its axis) in the hand frame."""
    l1, l2, l3, l4 = _segments(finger)
    base, yaw = _base(finger)
    a1, a2 = flex1, flex1 + flex2
    a3 = a2 + DISTAL_ANGLE
    reach = l1 + l2 * np.cos(a1) + l3 * np.cos(a2) + (l4 + FINGER_RADIUS) * np.cos(a3)
    drop = l2 * np.sin(a1) + l3 * np.sin(a2) + (l4 + FINGER_RADIUS) * np.sin(a3)
    heading = yaw + lateral
    return base + np.array([reach * np.cos(heading), reach * np.sin(heading), -drop])


def nominal_tip_offsets(side: str) -> np.ndarray:
    """(5, 3) fingertip offsets from the wrist at the nominal pose, for one hand (mirrored for the left)."""
    out = np.array([planar_tip(f, **nominal_pose(f)) for f in FINGERS])
    if side == "left":
        out[:, 1] *= -1
    return out


def wrist_height(params: HandParams, white_top_z: float) -> float:
    """Wrist z that puts the nominal fingertips of index–pinky ``hover`` above the white keys."""
    drop = -min(planar_tip(f, **NOMINAL)[2] for f in FINGERS[1:])
    return white_top_z + params.hover + drop


def inner_extent() -> float:
    """How far a hand reaches towards the other hand from its wrist line (the parked thumb), [m]."""
    tip = planar_tip("thumb", **THUMB_NOMINAL)
    return float(tip[1] + FINGER_RADIUS)


def _mirror_range(r: tuple[float, float], side: str) -> list[float]:
    return [r[0], r[1]] if side == "right" else [-r[1], -r[0]]


def add_hand(
    spec: mujoco.MjSpec,
    side: str,
    root: tuple[float, float, float],
    params: HandParams = HandParams(),
    wrist_range: tuple[tuple[float, float], tuple[float, float]] = ((-0.3, 0.3), (-1.0, 1.0)),
) -> None:
    """Add one hand: body ``<p>h_root`` at ``root``, wrist slides ``<p>h_wrist_{x,y}`` and 5 fingers.

    Actuators (in this order): ``<p>h_wrist_x``, ``<p>h_wrist_y``, then the 15 finger joints of
    ``actuated_joint_names(side)``, then (``distal="joint"`` only) the 5 held last joints.
    """
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, not {side!r}")
    if params.distal not in ("fixed", "joint"):
        raise ValueError(f"distal must be 'fixed' or 'joint', not {params.distal!r}")
    p = side[0]
    sgn = 1.0 if side == "right" else -1.0
    spec.add_material(name=f"{p}h_skin", rgba=[0.55, 0.58, 0.62, 1])
    spec.add_material(name=f"{p}h_tip", rgba=[0.85, 0.45, 0.2, 1])
    visual = {"contype": 0, "conaffinity": 0, "group": 1}
    root_body = spec.worldbody.add_body(name=f"{p}h_root", pos=list(root))
    wrist = root_body.add_body(name=f"{p}h_wrist", gravcomp=1.0)
    for axis, name, rng in ((0, "x", wrist_range[0]), (1, "y", wrist_range[1])):
        ax = [0.0, 0.0, 0.0]
        ax[axis] = 1.0
        wrist.add_joint(
            name=f"{p}h_wrist_{name}",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=ax,
            range=list(rng),
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        )
    # palm and a forearm stub (visual)
    wrist.add_geom(
        name=f"{p}h_palm",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[MCP_X / 2, 0.05, 0.016],
        pos=[MCP_X / 2, sgn * -0.008, 0.01],
        mass=params.palm_mass,
        material=f"{p}h_skin",
        **visual,
    )
    wrist.add_geom(
        name=f"{p}h_forearm",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.028, 0.05],
        pos=[-0.05, sgn * -0.008, 0.01],
        quat=[np.sqrt(0.5), 0, np.sqrt(0.5), 0],
        mass=0.01,
        material=f"{p}h_skin",
        **visual,
    )
    for finger in FINGERS:
        base, yaw = _base(finger)
        base = base * np.array([1.0, sgn, 1.0])
        yaw = sgn * yaw
        lengths = _segments(finger)
        lat = _LATERAL_RANGE[finger]
        body = wrist.add_body(
            name=f"{p}h_{finger}_1",
            pos=base.tolist(),
            quat=[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)],
            gravcomp=1.0,
        )
        chain = [
            (f"{p}h_{finger}_j1", [0, 0, 1], _mirror_range(lat, side)),
            (f"{p}h_{finger}_j2", [0, 1, 0], list(_FLEX1_RANGE)),
            (f"{p}h_{finger}_j3", [0, 1, 0], list(_FLEX2_RANGE)),
        ]
        for level, (jname, axis, rng) in enumerate(chain):
            if level > 0:
                body = body.add_body(
                    name=f"{p}h_{finger}_{level + 1}", pos=[lengths[level - 1], 0, 0], gravcomp=1.0
                )
            body.add_joint(
                name=jname,
                type=mujoco.mjtJoint.mjJNT_HINGE,
                axis=axis,
                range=rng,
                limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                armature=params.finger_armature,
            )
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[0, 0, 0, lengths[level], 0, 0],
                size=[FINGER_RADIUS, 0, 0],
                mass=params.finger_mass,
                material=f"{p}h_skin",
                **visual,
            )
        # distal phalanx: the held 1 rad joint, then the colliding fingertip capsule
        bend = [np.cos(DISTAL_ANGLE / 2), 0, np.sin(DISTAL_ANGLE / 2), 0]
        if params.distal == "fixed":
            distal = body.add_body(name=f"{p}h_{finger}_4", pos=[lengths[2], 0, 0], quat=bend, gravcomp=1.0)
        else:
            distal = body.add_body(name=f"{p}h_{finger}_4", pos=[lengths[2], 0, 0], gravcomp=1.0)
            distal.add_joint(
                name=f"{p}h_{finger}_j4",
                type=mujoco.mjtJoint.mjJNT_HINGE,
                axis=[0, 1, 0],
                range=list(_FLEX2_RANGE),
                limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                armature=params.finger_armature,
                ref=0.0,
            )
        distal.add_geom(
            name=f"{p}h_{finger}_tip_geom",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0, 0, 0, lengths[3], 0, 0],
            size=[FINGER_RADIUS, 0, 0],
            mass=0.025,
            material=f"{p}h_tip",
            contype=1,
            conaffinity=0,
            condim=3,
            solref=[0.01, 1.0],
            group=1,
        )
        distal.add_site(name=f"{p}h_{finger}_tip", pos=[lengths[3] + FINGER_RADIUS, 0, 0], size=[0.003, 0, 0])
    # actuators: wrist first, then the commanded finger joints, then the held distal joints
    for name in ("x", "y"):
        act = spec.add_actuator(name=f"{p}h_wrist_{name}", target=f"{p}h_wrist_{name}")
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=params.wrist_kp, dampratio=params.wrist_dampratio)
    for jname in actuated_joint_names(side):
        act = spec.add_actuator(name=jname, target=jname)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=params.finger_kp, dampratio=params.finger_dampratio, inheritrange=True)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-params.finger_force, params.finger_force]
    if params.distal == "joint":
        for finger in FINGERS:
            jname = f"{p}h_{finger}_j4"
            act = spec.add_actuator(name=jname, target=jname)
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.set_to_position(kp=params.finger_kp, dampratio=params.finger_dampratio)
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-params.finger_force, params.finger_force]
