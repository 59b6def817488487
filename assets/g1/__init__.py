"""The Unitree G1 world of the VIRAL pipeline: the robot, its joint mapping, the place-and-pick scene.

- `layout`: the published joint layout (29 body joints + two 7-DoF Dex3-1 hands), limits, default pose;
- `robot`: dexray's procedural G1 (MJCF via MjSpec) with servos and the D435i head camera;
- `mapping`: `G1JointMap` for any G1 model, `load_user_g1` for user MJCFs (e.g. Menagerie's);
- `objects`, `scene`: the ten objects, two tables and a tray; `build_scene(SceneConfig(seed=...))`;
- `assist`: the base-assist rig the default WBC needs; `render`: offscreen frames and PNGs.
"""

from dexray.assets.g1.layout import BODY_JOINT_NAMES, HAND_JOINT_NAMES, JOINT_NAMES
from dexray.assets.g1.mapping import G1JointMap, load_user_g1
from dexray.assets.g1.scene import SCENE_VERSION, G1Scene, SceneConfig, SceneLayout, build_scene

__all__ = [
    "BODY_JOINT_NAMES",
    "HAND_JOINT_NAMES",
    "JOINT_NAMES",
    "SCENE_VERSION",
    "G1JointMap",
    "G1Scene",
    "SceneConfig",
    "SceneLayout",
    "build_scene",
    "load_user_g1",
]
