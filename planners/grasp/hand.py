"""What the synthesis needs of a hand: its kinematics, contact patches, fingers and placement regions.

Fingers are the paper's independence groups: the connected components of the kinematic tree once the
static links (the palm) are removed. Each patch belongs to the finger whose subtree holds its link, and
each finger owns the joints of its subtree, so a contact's joint seed can be copied finger by finger.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dexray.cluster.errors import UserError
from dexray.planners.grasp.contact_field import Patch
from dexray.planners.grasp.kinematics import HandKinematics


@dataclass
class PatchRule:
    """Contact patch rule of a hand config: sample a link's surface where its normal is near ``axis``."""

    name: str
    body: str
    axis: tuple[float, float, float] | None = None  # body frame; None: the whole surface
    max_angle_deg: float = 180.0
    points: int = 24


@dataclass
class GraspHand:
    name: str
    model: mujoco.MjModel
    kin: HandKinematics
    patches: list[Patch]
    finger_names: list[str]
    finger_joints: list[np.ndarray]  # per finger: indices into q
    static_bodies: list[str]  # e.g. the palm: contacts allowed, never moved by q
    canonical_box: np.ndarray  # [2, 3] lower/upper corner of the canonical object space, hand frame
    model_hash: str
    approach: np.ndarray = None  # unit vector, hand frame: the palm's normal, towards grasped objects
    squeeze: float = 0.004  # m: how far validation v1 (squeeze_force=0) pushes each contact target in
    surface_bodies: np.ndarray = None  # [m] kinematics body index of each finger-surface sample ...
    surface_points: np.ndarray = None  # [m, 3] ... in its body frame (the IK's repulsion term)

    def __post_init__(self):
        if self.surface_points is None:
            self.surface_bodies, self.surface_points = finger_surface_samples(self)

    @property
    def n_fingers(self) -> int:
        return len(self.finger_names)


def finger_surface_samples(hand: GraspHand, per_body: int = 12, seed: int = 0):
    """Points spread over every finger link's collision surface (body frames), for the repulsion term."""
    from dexray.planners.grasp.surface import body_mesh, sample_surface

    rng = np.random.default_rng(seed)
    bodies, points = [], []
    for b in sorted({int(hand.kin.joint_body[j]) for j in range(hand.kin.nq)}):
        mesh = body_mesh(hand.model, hand.kin.body_ids[b])
        if mesh is None:
            continue
        pts, _ = sample_surface(mesh, per_body, rng)
        bodies.append(np.full(len(pts), b))
        points.append(pts)
    return np.concatenate(bodies), np.concatenate(points)


def finger_groups(kin: HandKinematics, static_bodies: list[str]) -> tuple[list[list[int]], list[str]]:
    """Body indices per finger (the subtrees hanging off the static set) and each finger's root name."""
    static = {kin.body_index(b) for b in static_bodies} | {0}
    roots = [i for i in range(1, len(kin.body_ids)) if i not in static and kin.parent[i] in static]
    groups = []
    for r in roots:
        members = [r]
        for i in range(r + 1, len(kin.body_ids)):
            if kin.parent[i] in members:
                members.append(i)
        groups.append(members)
    return groups, [kin.body_names[r] for r in roots]


def build_patches(model, kin: HandKinematics, rules: list[PatchRule], groups, seed: int = 0) -> list[Patch]:
    from dexray.planners.grasp.surface import body_mesh, sample_surface

    rng = np.random.default_rng(seed)
    finger_of_body = {b: f for f, members in enumerate(groups) for b in members}
    patches = []
    for rule in rules:
        b = kin.body_index(rule.body)
        if b not in finger_of_body:
            raise UserError(f"patch {rule.name!r}: link {rule.body!r} is static or not below the palm")
        mesh = body_mesh(model, kin.body_ids[b])
        if mesh is None:
            raise UserError(f"patch {rule.name!r}: link {rule.body!r} has no collision geometry")
        min_cos = np.cos(np.radians(rule.max_angle_deg))
        pts, nrm = sample_surface(mesh, rule.points, rng, rule.axis, min_cos)
        if len(pts) == 0:
            raise UserError(f"patch {rule.name!r}: no surface of {rule.body!r} has a normal within the rule")
        patches.append(Patch(rule.name, rule.body, finger_of_body[b], pts, nrm))
    return patches


def make_grasp_hand(
    name: str,
    model: mujoco.MjModel,
    base_body: str,
    rules: list[PatchRule],
    canonical_box,
    static_bodies: list[str] | None = None,
    joint_names: list[str] | None = None,
    model_hash: str = "",
    approach=(1.0, 0.0, 0.0),
    seed: int = 0,
) -> GraspHand:
    kin = HandKinematics(model, base_body, joint_names)
    static_bodies = list(static_bodies or [])
    groups, roots = finger_groups(kin, static_bodies)
    patches = build_patches(model, kin, rules, groups, seed)
    used = sorted({p.finger for p in patches})
    remap = {f: i for i, f in enumerate(used)}  # fingers without patches take no contacts
    patches = [Patch(p.name, p.body, remap[p.finger], p.points, p.normals) for p in patches]
    finger_joints = []
    for f in used:
        members = set(groups[f])
        finger_joints.append(np.array([k for k in range(kin.nq) if kin.joint_body[k] in members]))
    return GraspHand(
        name=name,
        model=model,
        kin=kin,
        patches=patches,
        finger_names=[roots[f] for f in used],
        finger_joints=finger_joints,
        static_bodies=static_bodies,
        canonical_box=np.asarray(canonical_box, float).reshape(2, 3),
        model_hash=model_hash,
        approach=np.asarray(approach, float) / np.linalg.norm(approach),
    )
