"""From the hand and object assets to what the synthesis works on (GraspHand, surfaces, convex parts)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from dexray.cluster.errors import UserError
from dexray.planners.grasp.contact_field import Patch
from dexray.planners.grasp.hand import GraspHand
from dexray.planners.grasp.kinematics import HandKinematics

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


@lru_cache(maxsize=8)
def cached_grasp_hand(name: str):
    return grasp_hand(name)
