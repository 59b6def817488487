"""Robot hands for grasp synthesis: procedural MJCF models, hand configs and a registry.

    from dexray.assets.hands import load_hand
    hand = load_hand("allegro")          # HandAsset: .model (MjModel), .mjcf, .config (HandConfig)
    hand.config.joints                   # q order; hand.config.base_link is the hand frame's body

Built in: ``allegro`` (16 DoF), ``leap`` (16), ``shadow`` (22), ``dclaw`` (9), built from their published
kinematics (``models.py``). ``register_hand(name, "my_hand.urdf" or ".xml", "my_hand.json")`` adds a user's
hand; the config format is documented in ``README.md`` beside this file.
"""

from dexray.assets.hands.config import (
    ContactPatch,
    FingerGroup,
    HandConfig,
    NormalCone,
    derive_finger_groups,
    load_config,
    parse_config,
)
from dexray.assets.hands.registry import HandAsset, list_hands, load_hand, register_hand, unregister_hand
from dexray.assets.hands.surface import CollisionGeom, collision_geoms, sample_surface

__all__ = [
    "CollisionGeom",
    "ContactPatch",
    "FingerGroup",
    "HandAsset",
    "HandConfig",
    "NormalCone",
    "collision_geoms",
    "derive_finger_groups",
    "list_hands",
    "load_config",
    "load_hand",
    "parse_config",
    "register_hand",
    "sample_surface",
    "unregister_hand",
]
