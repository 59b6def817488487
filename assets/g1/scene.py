"""The G1 place-and-pick scene: two tables facing each other, a tray, the cylinder and nine more objects.

`build_scene(SceneConfig(seed=...))` returns the compiled model, the sampled `SceneLayout` and the joint
map. Everything random (table heights U(0.68, 0.81) m as in VIRAL's randomisation, tray and object
placement) comes from the seed; the layout records it, and `SCENE_VERSION` names the scene's structure so
stored snapshots (RSI demos) can refuse a scene they were not recorded in.

Geometry: the robot starts at the origin facing +x. Table "a" stands with its front edge at x = +gap/2,
table "b" faces it with its front edge at x = -gap/2; both are `table_depth` deep and `table_width`
wide. The cylinder stands on table a in front of the robot, the tray on table b, the other objects in
the tables' back rows. Tables are static bodies whose legs are built for the tallest table: lowering one
moves the body down (its legs pass through the opaque floor), so `set_table_height` can re-randomise the
height at reset without recompiling. Objects and the tray are free bodies (contacts only, no welds).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np

from dexray.assets.g1.assist import add_base_assist
from dexray.assets.g1.mapping import G1JointMap
from dexray.assets.g1.objects import OBJECT_INSTANCES, OBJECT_NAMES, PRIMARY_OBJECT, add_object, object_spec
from dexray.assets.g1.robot import (
    HEAD_CAMERA,
    WORLD_CONAFFINITY,
    WORLD_CONTYPE,
    add_head_camera,
    add_robot,
    standing_qpos,
)
from dexray.cluster.errors import UserError

SCENE_VERSION = "g1-placepick-v1"
TABLE_NAMES = ("table_a", "table_b")
TRAY_BODY = "tray"
TABLE_HEIGHT_RANGE = (0.68, 0.81)
TABLE_THICKNESS = 0.03
TRAY_HALF = (0.14, 0.19, 0.006)  # base half-extents; rims add 2.5 cm
TRAY_RIM = 0.025


@dataclass(frozen=True)
class SceneConfig:
    """What to build; `seed` fixes every random choice. Lengths in metres."""

    seed: int = 0
    objects: tuple[str, ...] = OBJECT_NAMES
    table_height_range: tuple[float, float] = TABLE_HEIGHT_RANGE
    table_gap: float = 2.0  # between the two front edges
    table_depth: float = 0.6
    table_width: float = 1.2
    timestep: float = 0.004
    assist: bool = True  # the default WBC's base-assist rig (see assets.g1.assist)
    tables: bool = True  # False: no tables or tray (controller tests in free space; objects would drop)
    robot_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x, y (m), yaw (rad) at reset
    sleep: bool = True  # MuJoCo island sleeping: resting objects cost nothing (≈2× mj_step/s here)


@dataclass(frozen=True)
class SceneLayout:
    """The sampled scene: what an RSI snapshot must match and an env needs to know."""

    version: str
    seed: int
    table_heights: tuple[float, float]
    table_front_x: tuple[float, float]
    tray_pos: tuple[float, float, float]
    object_poses: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)  # x, y, z, yaw

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class G1Scene:
    """A compiled scene: model, layout, joint map and the body ids an env needs."""

    model: mujoco.MjModel
    spec: mujoco.MjSpec
    layout: SceneLayout
    jmap: G1JointMap
    table_bodies: tuple[int, int]
    tray_body: int
    object_bodies: dict[str, int]
    table_max_height: float

    def make_data(self) -> mujoco.MjData:
        """MjData at the initial state: robot standing (soles on the floor), objects where sampled."""
        data = mujoco.MjData(self.model)
        reset_scene(self, data)
        return data

    def object_qpos_adr(self, name: str) -> int:
        body = self.object_bodies[name]
        return int(self.model.jnt_qposadr[self.model.body_jntadr[body]])


def sample_layout(cfg: SceneConfig) -> SceneLayout:
    """The random part of a scene (table heights, tray and object placement), from `cfg.seed` alone."""
    rng = np.random.default_rng(cfg.seed)
    lo, hi = cfg.table_height_range
    heights = tuple(float(h) for h in rng.uniform(lo, hi, size=2))
    front = (cfg.table_gap / 2, -cfg.table_gap / 2)
    inward = (1.0, -1.0)  # +x goes into table a, -x into table b
    tray_x = front[1] + inward[1] * (TRAY_HALF[0] + rng.uniform(0.06, 0.14))
    tray_pos = (float(tray_x), float(rng.uniform(-0.15, 0.15)), heights[1] + TRAY_HALF[2])
    poses: dict[str, tuple[float, float, float, float]] = {}
    others = [n for n in cfg.objects if n != PRIMARY_OBJECT]
    order = rng.permutation(len(others))
    back = cfg.table_depth - 0.12
    per_table = max(5, -(-len(others) // 2))  # five a side for the ten objects; more with extra instances
    row = np.linspace(-0.45, 0.45, per_table) * cfg.table_width / 1.2
    slots = [(0, y) for y in row] + [(1, y) for y in row]
    for k, idx in enumerate(order):
        t, y = slots[k % len(slots)]
        x = front[t] + inward[t] * (back + rng.uniform(-0.03, 0.03))
        o = object_spec(others[idx])
        poses[o.name] = (
            float(x),
            float(y + rng.uniform(-0.03, 0.03)),
            heights[t] + o.base_height,
            float(rng.uniform(-np.pi, np.pi)),
        )
    if PRIMARY_OBJECT in cfg.objects:
        o = object_spec(PRIMARY_OBJECT)
        x = front[0] + rng.uniform(0.12, 0.2)
        poses[o.name] = (float(x), float(rng.uniform(-0.12, 0.12)), heights[0] + o.base_height, 0.0)
    return SceneLayout(SCENE_VERSION, cfg.seed, heights, front, tray_pos, poses)


def _add_table(
    spec: mujoco.MjSpec,
    name: str,
    cfg: SceneConfig,
    front_x: float,
    inward: float,
    height: float,
    h_max: float,
    rgba,
):
    cx = front_x + inward * cfg.table_depth / 2
    body = spec.worldbody.add_body(name=name, pos=[cx, 0.0, height - h_max])
    hx, hy, t = cfg.table_depth / 2, cfg.table_width / 2, TABLE_THICKNESS
    top = body.add_geom(
        name=f"{name}_top",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[hx, hy, t / 2],
        pos=[0, 0, h_max - t / 2],
        rgba=rgba,
    )
    top.contype, top.conaffinity, top.friction = WORLD_CONTYPE, WORLD_CONAFFINITY, [0.8, 0.01, 0.001]
    leg_h = (h_max - t) / 2
    for sx in (-1, 1):
        for sy in (-1, 1):
            g = body.add_geom(
                name=f"{name}_leg_{'pn'[sx > 0]}{'pn'[sy > 0]}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[0.025, 0.025, leg_h],
                pos=[sx * (hx - 0.05), sy * (hy - 0.05), leg_h],
                rgba=[0.35, 0.25, 0.15, 1.0],
            )
            g.contype, g.conaffinity = WORLD_CONTYPE, WORLD_CONAFFINITY
    return body


def _add_tray(spec: mujoco.MjSpec, pos) -> None:
    body = spec.worldbody.add_body(name=TRAY_BODY, pos=list(pos))
    body.add_freejoint(name=f"{TRAY_BODY}_free")
    hx, hy, hz = TRAY_HALF
    rgba = [0.2, 0.35, 0.55, 1.0]
    parts = [((hx, hy, hz), (0, 0, 0), 0.25)]
    w = 0.006
    parts += [((w, hy, TRAY_RIM / 2), (s * (hx - w), 0, hz + TRAY_RIM / 2), 0.04) for s in (-1, 1)]
    parts += [((hx, w, TRAY_RIM / 2), (0, s * (hy - w), hz + TRAY_RIM / 2), 0.04) for s in (-1, 1)]
    for i, (size, p, mass) in enumerate(parts):
        g = body.add_geom(
            name=f"{TRAY_BODY}_{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(size),
            pos=list(p),
            mass=mass,
            rgba=rgba,
        )
        g.contype, g.conaffinity = WORLD_CONTYPE, WORLD_CONAFFINITY


def _add_world(spec: mujoco.MjSpec) -> None:
    has_floor = any(g.type == mujoco.mjtGeom.mjGEOM_PLANE for g in spec.worldbody.geoms)
    spec.add_texture(
        name="floor_tex",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.42, 0.44, 0.46],
        rgb2=[0.34, 0.36, 0.38],
        width=256,
        height=256,
    )
    mat = spec.add_material(name="floor_mat", texrepeat=[6, 6])
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_tex"
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.82, 0.85, 0.9],
        rgb2=[0.5, 0.55, 0.62],
        width=64,
        height=64,
    )
    if not has_floor:
        floor = spec.worldbody.add_geom(
            name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05], material="floor_mat"
        )
        floor.contype, floor.conaffinity, floor.friction = (
            WORLD_CONTYPE,
            WORLD_CONAFFINITY,
            [1.0, 0.02, 0.002],
        )
    spec.worldbody.add_light(
        name="key_light", pos=[0.0, -1.0, 3.5], dir=[0.0, 0.3, -1.0], diffuse=[0.7, 0.7, 0.7]
    )
    spec.worldbody.add_light(
        name="fill_light", pos=[0.0, 2.0, 3.0], dir=[0.0, -0.5, -1.0], diffuse=[0.3, 0.3, 0.3]
    )
    spec.worldbody.add_camera(
        name="overview", pos=[0.35, -2.3, 1.55], xyaxes=[1.0, 0.0, 0.0, 0.0, 0.5, 0.866]
    )


def _find_body(spec: mujoco.MjSpec, suffix: str):
    for b in spec.bodies:
        if b.name == suffix or b.name.endswith(("/" + suffix, ":" + suffix, "-" + suffix)):
            return b
    return None


def _robot_root(spec: mujoco.MjSpec):
    """The robot's floating body: the first child of the world with a free joint and a torso below."""
    for b in spec.worldbody.bodies:
        j = b.first_joint()
        if (
            j is not None
            and j.type == mujoco.mjtJoint.mjJNT_FREE
            and not b.name.startswith(("obj_", TRAY_BODY))
        ):
            return b
    raise UserError("G1 robot spec has no floating base (a world child body with a free joint)")


def build_scene(cfg: SceneConfig = SceneConfig(), robot: mujoco.MjSpec | None = None) -> G1Scene:
    """Build and compile the scene with dexray's G1, or with `robot` (a spec from `load_user_g1`)."""
    unknown = sorted(set(cfg.objects) - set(OBJECT_INSTANCES))
    if unknown:
        raise UserError(f"unknown G1 scene object(s) {unknown}; known: {', '.join(OBJECT_INSTANCES)}")
    layout = sample_layout(cfg)
    if robot is None:
        spec = mujoco.MjSpec()
        spec.modelname = "dexray_g1_placepick"
        spec.compiler.degree = False  # every angle here is in radians
        add_robot(spec, pos=(cfg.robot_pose[0], cfg.robot_pose[1], 0.76), yaw=cfg.robot_pose[2])
    else:
        spec = robot.copy()
    spec.option.timestep = cfg.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    if cfg.sleep:  # a sleeping body wakes when touched or when its qpos is written (checked in tests)
        spec.option.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
    spec.visual.map.znear = 0.005
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1280, 960
    spec.stat.center = [0.0, 0.0, 0.7]
    spec.stat.extent = 2.5
    torso = _find_body(spec, "torso_link")
    if torso is None:
        raise UserError("G1 robot spec has no torso_link body for the head camera")
    if not any(c.name.endswith(HEAD_CAMERA) for c in spec.cameras):
        add_head_camera(torso)
    _add_world(spec)
    h_max = cfg.table_height_range[1]
    colours = ([0.75, 0.72, 0.65, 1.0], [0.62, 0.68, 0.72, 1.0])
    if cfg.tables:
        for i, (name, inward) in enumerate(zip(TABLE_NAMES, (1.0, -1.0))):
            _add_table(
                spec, name, cfg, layout.table_front_x[i], inward, layout.table_heights[i], h_max, colours[i]
            )
        _add_tray(spec, layout.tray_pos)
    for name, (x, y, z, yaw) in layout.object_poses.items():
        add_object(spec, object_spec(name), (x, y, z), yaw)
    pelvis = _robot_root(spec)
    if robot is not None:
        x, y, yaw = cfg.robot_pose
        pelvis.pos = [x, y, pelvis.pos[2]]
        pelvis.quat = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    if cfg.assist:
        add_base_assist(spec, pelvis.name)
    try:
        model = spec.compile()
    except ValueError as err:
        raise UserError(f"cannot compile the G1 scene: {str(err).strip().splitlines()[0]}") from None
    jmap = G1JointMap.from_model(model, what="G1 scene model")
    bid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    return G1Scene(
        model=model,
        spec=spec,
        layout=layout,
        jmap=jmap,
        table_bodies=(bid(TABLE_NAMES[0]), bid(TABLE_NAMES[1])),
        tray_body=bid(TRAY_BODY),
        object_bodies={n: bid(f"obj_{n}") for n in layout.object_poses},
        table_max_height=h_max,
    )


def reset_scene(scene: G1Scene, data: mujoco.MjData) -> None:
    """Put `data` in the scene's initial state (qpos0 with the standing robot) and run forward."""
    mujoco.mj_resetData(scene.model, data)
    data.qpos[:] = standing_qpos(scene.model)
    mocap = scene.model.body_mocapid
    for b in range(scene.model.nbody):
        if mocap[b] >= 0 and b != scene.jmap.pelvis_body:
            adr = scene.jmap.base_qpos_adr
            data.mocap_pos[mocap[b]] = data.qpos[adr : adr + 3]
            data.mocap_quat[mocap[b]] = data.qpos[adr + 3 : adr + 7]
    mujoco.mj_forward(scene.model, data)


def set_table_height(scene: G1Scene, index: int, height: float) -> None:
    """Move table `index` so its top is at `height` (≤ the built maximum); objects are not moved."""
    if not 0.0 < height <= scene.table_max_height + 1e-9:
        raise ValueError(f"table height {height} outside (0, {scene.table_max_height}]")
    scene.model.body_pos[scene.table_bodies[index], 2] = height - scene.table_max_height
