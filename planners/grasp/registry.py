"""From the hand and object assets to what the synthesis works on (GraspHand, surfaces, convex parts)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import trimesh

from dexray.cluster.errors import UserError
from dexray.planners.grasp.contact_field import Patch
from dexray.planners.grasp.hand import GraspHand
from dexray.planners.grasp.kinematics import HandKinematics
from dexray.planners.grasp.object_surface import ObjectSurface, prepare_surface

PATCH_POINTS = 48  # surface samples drawn per patch (those the patch's rules accept are kept)


def grasp_hand(name: str, seed: int = 0):
    """``(GraspHand, HandAsset)`` of a registered hand, root fixed: grasps live in the hand frame."""
    from dexray.assets.hands.registry import load_hand

    asset = load_hand(name, root="fixed")
    cfg = asset.config
    kin = HandKinematics(asset.model, cfg.base_link, list(cfg.joints))
    kin.lower = np.maximum(kin.lower, cfg.lower())  # the config may narrow the model's limits
    kin.upper = np.minimum(kin.upper, cfg.upper())
    rng = np.random.default_rng(seed)
    finger_names = [f.name for f in cfg.fingers]
    patches, static = [], []
    for p in cfg.contact_patches:
        if p.finger is None:  # a static link's patch (the palm): its normal is the approach direction
            static.append(p)
            continue
        pts, nrm = asset.sample_patch(p.name, PATCH_POINTS, rng)
        if len(pts) == 0:
            raise UserError(f"hand {name!r}: contact patch {p.name!r} accepts no point of {p.link!r}")
        patches.append(Patch(p.name, p.link, finger_names.index(p.finger), pts, nrm))
    used = sorted({p.finger for p in patches})
    remap = {f: i for i, f in enumerate(used)}
    patches = [Patch(p.name, p.body, remap[p.finger], p.points, p.normals) for p in patches]
    finger_joints = [np.array([cfg.joints.index(j) for j in cfg.fingers[f].joints]) for f in used]
    approach = np.asarray(static[0].allowed[0].direction, float) if static and static[0].allowed else None
    if approach is None:
        raise UserError(
            f"hand {name!r}: the config needs a static-link patch with an allowed normal (the palm)"
        )
    lo, hi = np.asarray(cfg.canonical_object_space[0]), np.asarray(cfg.canonical_object_space[1])
    hand = GraspHand(
        name=name,
        model=asset.model,
        kin=kin,
        patches=patches,
        finger_names=[finger_names[f] for f in used],
        finger_joints=finger_joints,
        static_bodies=list(cfg.static_links),
        canonical_box=np.stack([lo, hi]),
        model_hash=asset.model_hash,
        approach=approach / np.linalg.norm(approach),
    )
    return hand, asset


@dataclass
class GraspObject:
    id: str
    content_hash: str
    mesh: trimesh.Trimesh  # watertight, object frame (metres)
    parts: list[trimesh.Trimesh]  # convex collision parts, object frame
    surface: ObjectSurface


def geom_mesh(g) -> trimesh.Trimesh:
    """A collision geom (dexray.assets.hands.surface.CollisionGeom) as a triangle mesh in its body frame."""
    s = np.asarray(g.size, float)
    if g.type == "sphere":
        m = trimesh.creation.icosphere(subdivisions=2, radius=s[0])
    elif g.type == "capsule":
        m = trimesh.creation.capsule(height=2 * s[1], radius=s[0], count=[12, 12])
    elif g.type == "cylinder":
        m = trimesh.creation.cylinder(radius=s[0], height=2 * s[1], sections=16)
    elif g.type == "box":
        m = trimesh.creation.box(extents=2 * s[:3])
    elif g.type == "ellipsoid":
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.apply_scale(s[:3])
    elif g.type == "mesh":
        m = trimesh.Trimesh(np.asarray(g.vertices, float), np.asarray(g.faces), process=False).convex_hull
    else:
        raise UserError(f"collision geom {g.name!r} has unsupported type {g.type!r}")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.asarray(g.rot, float), np.asarray(g.pos, float)
    m.apply_transform(T)
    return m


@lru_cache(maxsize=32)
def grasp_object(object_id: str) -> GraspObject:
    """A library object id or a mesh path, with its contact surface prepared for synthesis."""
    from dexray.assets.objects import load_object

    asset = load_object(object_id)
    parts = [geom_mesh(g) for g in asset.collision]
    return GraspObject(asset.id, asset.content_hash, asset.mesh, parts, prepare_surface(asset.mesh))
