"""The ten graspable objects of the G1 place-and-pick task: the cylinder and nine others.

Shapes, sizes and masses vary on purpose (the object-generalisation study trains on the cylinder alone or
on all ten): upright cylinders of three radii, a bottle and a spray can built from two primitives, boxes,
a ball, a flat ellipsoid "soap", a hexagonal prism (a convex mesh) and a spool. All fit a Dex3-1 hand
(the widest grasp is ≈ 7 cm), weigh 60–500 g and stand on their own on a table. Sizes are half-extents in
metres, masses kilograms.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import mujoco
import numpy as np

from dexray.assets.g1.robot import WORLD_CONAFFINITY, WORLD_CONTYPE

_CYL, _BOX, _SPHERE, _ELLIPSOID, _MESH = (
    mujoco.mjtGeom.mjGEOM_CYLINDER,
    mujoco.mjtGeom.mjGEOM_BOX,
    mujoco.mjtGeom.mjGEOM_SPHERE,
    mujoco.mjtGeom.mjGEOM_ELLIPSOID,
    mujoco.mjtGeom.mjGEOM_MESH,
)


@dataclass(frozen=True)
class Part:
    """One primitive of an object: type, size (MuJoCo convention), offset from the body origin, mass."""

    gtype: int
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    mass: float


@dataclass(frozen=True)
class ObjectSpec:
    """An object: its parts, its colour and the height of its origin above the surface it stands on."""

    name: str
    parts: tuple[Part, ...]
    rgba: tuple[float, float, float, float]
    base_height: float  # z of the body origin when resting upright on a surface at z = 0
    friction: float = 0.9

    @property
    def mass(self) -> float:
        return sum(p.mass for p in self.parts)

    @property
    def height(self) -> float:
        """Total height when upright."""
        return max(p.pos[2] + _half_height(p) for p in self.parts) + self.base_height


def _half_height(p: Part) -> float:
    if p.gtype in (_CYL, _MESH):
        return p.size[1]
    if p.gtype in (_BOX, _ELLIPSOID):
        return p.size[2]
    return p.size[0]


HEX_RADIUS, HEX_HALF_HEIGHT = 0.032, 0.06

OBJECTS: tuple[ObjectSpec, ...] = (
    ObjectSpec("cylinder", (Part(_CYL, (0.030, 0.070), (0, 0, 0), 0.20),), (0.85, 0.25, 0.2, 1), 0.070),
    ObjectSpec("can", (Part(_CYL, (0.033, 0.060), (0, 0, 0), 0.35),), (0.85, 0.8, 0.8, 1), 0.060),
    ObjectSpec(
        "bottle",
        (Part(_CYL, (0.035, 0.080), (0, 0, 0), 0.42), Part(_CYL, (0.014, 0.025), (0, 0, 0.105), 0.03)),
        (0.3, 0.6, 0.9, 1),
        0.080,
    ),
    ObjectSpec("box", (Part(_BOX, (0.030, 0.040, 0.050), (0, 0, 0), 0.15),), (0.9, 0.7, 0.2, 1), 0.050),
    ObjectSpec(
        "tall_prism", (Part(_BOX, (0.025, 0.025, 0.080), (0, 0, 0), 0.25),), (0.3, 0.75, 0.35, 1), 0.080
    ),
    ObjectSpec("ball", (Part(_SPHERE, (0.035,), (0, 0, 0), 0.06),), (0.8, 0.9, 0.2, 1), 0.035),
    ObjectSpec(
        "spray_can",
        (Part(_CYL, (0.026, 0.075), (0, 0, 0), 0.28), Part(_SPHERE, (0.020,), (0, 0, 0.085), 0.02)),
        (0.6, 0.3, 0.75, 1),
        0.075,
    ),
    ObjectSpec(
        "soap", (Part(_ELLIPSOID, (0.045, 0.032, 0.025), (0, 0, 0), 0.12),), (0.95, 0.6, 0.7, 1), 0.025
    ),
    ObjectSpec(
        "hex_prism", (Part(_MESH, (HEX_RADIUS, HEX_HALF_HEIGHT), (0, 0, 0), 0.22),), (0.2, 0.7, 0.7, 1), 0.06
    ),
    ObjectSpec(
        "spool",
        (
            Part(_CYL, (0.016, 0.050), (0, 0, 0), 0.16),
            Part(_CYL, (0.036, 0.010), (0, 0, -0.050), 0.17),
            Part(_CYL, (0.036, 0.010), (0, 0, 0.050), 0.17),
        ),
        (0.55, 0.4, 0.3, 1),
        0.060,
    ),
)
OBJECT_NAMES: tuple[str, ...] = tuple(o.name for o in OBJECTS)
PRIMARY_OBJECT = "cylinder"
# two more cylinders, so that the loop can circulate the cylinder alone (the generalisation study's
# "trained on the cylinder only"); a scene holds them only when an env's object list names them
PRIMARY_COPIES: tuple[str, ...] = (f"{PRIMARY_OBJECT}#2", f"{PRIMARY_OBJECT}#3")
OBJECT_INSTANCES: tuple[str, ...] = OBJECT_NAMES + PRIMARY_COPIES  # fixed order: RSI files index it


def object_spec(name: str) -> ObjectSpec:
    """The object called `name`; ``"<object>#k"`` is another instance of ``<object>`` under that name."""
    base = name.split("#", 1)[0]
    for o in OBJECTS:
        if o.name == base:
            return o if base == name else replace(o, name=name)
    raise KeyError(name)


def _hex_vertices(radius: float, half_height: float) -> list[float]:
    ang = np.arange(6) * np.pi / 3
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    top = np.column_stack([ring, np.full(6, half_height)])
    bottom = np.column_stack([ring, np.full(6, -half_height)])
    return np.concatenate([top, bottom]).reshape(-1).tolist()


def add_object(spec: mujoco.MjSpec, obj: ObjectSpec, pos, yaw: float = 0.0):
    """Add `obj` as a free body named ``obj_<name>`` resting upright with its origin at `pos`."""
    body = spec.worldbody.add_body(
        name=f"obj_{obj.name}", pos=list(pos), quat=[np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    )
    body.add_freejoint(name=f"obj_{obj.name}_free")
    for i, part in enumerate(obj.parts):
        g = body.add_geom(name=f"obj_{obj.name}_{i}", type=part.gtype, pos=list(part.pos), mass=part.mass)
        if part.gtype == _MESH:
            mesh_name = f"mesh_{obj.name}"
            if spec.mesh(mesh_name) is None:
                spec.add_mesh(name=mesh_name, uservert=_hex_vertices(*part.size))
            g.meshname = mesh_name
        else:
            g.size = list(part.size) + [0.0] * (3 - len(part.size))
        g.rgba = list(obj.rgba)
        g.friction = [obj.friction, 0.01, 0.001]
        g.condim = 4
        g.contype, g.conaffinity = WORLD_CONTYPE, WORLD_CONAFFINITY
    return body
