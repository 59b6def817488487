"""The procedural object library, in metres, covering the Lightning Grasp categories.

| id | category | built from | collision model |
| --- | --- | --- | --- |
| capsule_tiny | tiny | capsule r 12 mm, 50 mm between cap centres | the capsule |
| sphere | regular | sphere r 35 mm | the sphere |
| apple | regular | surface of revolution, dimpled poles, Ø ≈ 86 mm | CoACD |
| box | regular | 50 × 65 × 90 mm box | the box |
| can | regular | cylinder r 33 mm × 122 mm (a soda can) | the cylinder |
| banana | regular | tapered tube along a 120 mm-radius arc, ≈ 170 mm long | CoACD |
| mug | non_convex | 20-box wall ring, Ø 80 × 95 mm, 5 mm wall, base disc, 6-capsule handle | the primitives |
| bowl | non_convex | surface of revolution, Ø 140 × 52 mm, 4 mm rim | CoACD |
| screwdriver | tool | capsule handle r 14 mm + shaft r 3.5 mm, 195 mm | the primitives |
| hammer | tool | capsule handle r 13 mm + 100 × 25 × 30 mm head, 275 mm | the primitives |
| wrench | tool | 6 mm plate: 120 mm handle, open-end jaws (12 mm) at both ends | the primitives |
| frame | thin | 100 × 60 mm rectangular frame of 8 mm × 5 mm bars | the primitives |

Objects built from primitives get their visual mesh as the zero set of the primitives' union distance field
(marching tetrahedra, vertices projected onto the surface; sharp edges rounded over about half the grid
step); their collision model and surface samples are the exact primitives. Every object is moved so its
centre of mass is at the origin (axes unchanged).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from dexray.assets.hands.builder import axis_angle, rotation_between
from dexray.assets.hands.surface import CollisionGeom
from dexray.assets.objects.geometry import marching_tetrahedra, revolve, tube

LIBRARY_VERSION = 1  # bump when any definition below changes: it keys the mesh cache


@dataclass(frozen=True)
class ObjectSpec:
    id: str
    category: str
    description: str
    density: float  # kg/m³
    kind: str  # "primitives" | "coacd"


SPECS = {
    s.id: s
    for s in [
        ObjectSpec("capsule_tiny", "tiny", "capsule, r 12 mm, 74 mm long", 600.0, "primitives"),
        ObjectSpec("sphere", "regular", "sphere, r 35 mm", 400.0, "primitives"),
        ObjectSpec("apple", "regular", "apple-like solid of revolution, 86 mm", 800.0, "coacd"),
        ObjectSpec("box", "regular", "box 50 × 65 × 90 mm", 300.0, "primitives"),
        ObjectSpec("can", "regular", "soda-can cylinder, r 33 mm, 122 mm", 350.0, "primitives"),
        ObjectSpec("banana", "regular", "banana-like curved tapered tube, 170 mm", 900.0, "coacd"),
        ObjectSpec("mug", "non_convex", "mug with handle, Ø 80 × 95 mm", 1200.0, "primitives"),
        ObjectSpec("bowl", "non_convex", "bowl, Ø 140 × 52 mm", 1200.0, "coacd"),
        ObjectSpec("screwdriver", "tool", "screwdriver, 195 mm", 900.0, "primitives"),
        ObjectSpec("hammer", "tool", "hammer, 275 mm, 100 mm head", 900.0, "primitives"),
        ObjectSpec("wrench", "tool", "open-end wrench, 6 mm plate, 194 mm", 7800.0, "primitives"),
        ObjectSpec("frame", "thin", "rectangular frame 100 × 60 mm, 8 × 5 mm bars", 1200.0, "primitives"),
    ]
}


def _g(type: str, size, pos=(0, 0, 0), rot=None, name: str = "p") -> CollisionGeom:
    return CollisionGeom(
        name,
        "object",
        type,
        np.asarray(size, float),
        np.asarray(pos, float),
        np.eye(3) if rot is None else np.asarray(rot, float),
    )


def _capsule_between(a, b, r: float) -> CollisionGeom:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return _g("capsule", (r, np.linalg.norm(b - a) / 2, 0), (a + b) / 2, rotation_between([0, 0, 1], b - a))


def primitives(object_id: str) -> list[CollisionGeom] | None:
    """The primitive union an object is built from (object modelling frame), or None for mesh objects."""
    if object_id == "capsule_tiny":
        return [_g("capsule", (0.012, 0.025, 0))]
    if object_id == "sphere":
        return [_g("sphere", (0.035, 0, 0))]
    if object_id == "box":
        return [_g("box", (0.025, 0.0325, 0.045))]
    if object_id == "can":
        return [_g("cylinder", (0.033, 0.061, 0))]
    if object_id == "mug":
        n, r_out, wall, height = 20, 0.040, 0.005, 0.095
        half_w = r_out * np.tan(np.pi / n) * 1.02
        parts = [_g("cylinder", (r_out - 0.0005, 0.003, 0), (0, 0, 0.003))]
        for k in range(n):
            th = 2 * np.pi * k / n
            c = (r_out - wall / 2) * np.array([np.cos(th), np.sin(th), 0.0]) + [0, 0, height / 2]
            parts.append(_g("box", (wall / 2, half_w, height / 2), c, axis_angle([0, 0, 1], th)))
        arc = np.deg2rad(np.linspace(-100, 100, 7))
        centre, radius = np.array([0.040, 0.0, 0.050]), 0.028
        pts = centre + radius * np.stack([np.cos(arc), 0 * arc, np.sin(arc)], 1)
        parts += [_capsule_between(pts[i], pts[i + 1], 0.006) for i in range(len(pts) - 1)]
        return parts
    if object_id == "screwdriver":
        return [
            _capsule_between((0, 0, 0.014), (0, 0, 0.076), 0.014),
            _g("cylinder", (0.0035, 0.055, 0), (0, 0, 0.140)),
        ]
    if object_id == "hammer":
        return [
            _capsule_between((0, 0, 0.013), (0, 0, 0.245), 0.013),
            _g("box", (0.05, 0.0125, 0.015), (0.01, 0, 0.260)),
        ]
    if object_id == "wrench":
        parts = [_g("box", (0.06, 0.009, 0.003))]
        for s in (-1, 1):
            parts.append(_g("box", (0.007, 0.017, 0.0035), (s * 0.066, 0, 0)))
            for t in (-1, 1):
                parts.append(_g("box", (0.012, 0.0045, 0.0035), (s * 0.085, t * 0.0105, 0)))
        return parts
    if object_id == "frame":
        return [
            _g("box", (0.05, 0.004, 0.0025), (0, 0.026, 0)),
            _g("box", (0.05, 0.004, 0.0025), (0, -0.026, 0)),
            _g("box", (0.004, 0.022, 0.0025), (0.046, 0, 0)),
            _g("box", (0.004, 0.022, 0.0025), (-0.046, 0, 0)),
        ]
    return None


# grid step for the visual mesh of each primitive union (keeps meshes to tens of thousands of faces)
_GRID = {"mug": 0.0025, "screwdriver": 0.0015, "hammer": 0.0025, "wrench": 0.0015, "frame": 0.0015}


def build_mesh(object_id: str) -> trimesh.Trimesh:
    """The watertight visual mesh of a library object, in its modelling frame (before COM centring)."""
    prims = primitives(object_id)
    if object_id == "capsule_tiny":
        return trimesh.creation.capsule(height=0.05, radius=0.012, count=[48, 48])
    if object_id == "sphere":
        return trimesh.creation.icosphere(subdivisions=4, radius=0.035)
    if object_id == "box":
        return trimesh.creation.box(extents=(0.05, 0.065, 0.09))
    if object_id == "can":
        return trimesh.creation.cylinder(radius=0.033, height=0.122, sections=96)
    if object_id == "apple":
        r0 = 0.042
        phi = np.linspace(0, np.pi, 41)
        r = r0 * np.sin(phi) * (1 + 0.06 * np.sin(phi)) * (1 - 0.10 * np.exp(-(((phi - 0.3) / 0.35) ** 2)))
        z = -0.90 * r0 * np.cos(phi)
        r[0] = r[-1] = 0.0
        z[0] += 0.010  # dimples at both poles
        z[-1] -= 0.012
        return revolve(np.stack([r, z], 1), sections=48)
    if object_id == "banana":
        s = np.linspace(0, 1, 61)
        ang = np.deg2rad(-40 + 80 * s)
        path = 0.12 * np.stack([np.sin(ang), 0 * s, -np.cos(ang)], 1)
        radii = 0.019 * np.sin(np.pi * s) ** 0.6
        return tube(path, radii, sections=40)
    if object_id == "bowl":
        t = np.linspace(0, 1, 25)
        outer = np.stack([0.03 + 0.04 * np.sin(t * np.pi / 2), 0.05 * (1 - np.cos(t * np.pi / 2))], 1)
        rim_t = np.linspace(0, np.pi, 9)[1:-1]
        rim = np.stack([0.068 + 0.002 * np.cos(rim_t), 0.05 + 0.002 * np.sin(rim_t)], 1)
        inner = np.stack([0.066 * np.sin(t * np.pi / 2), 0.005 + 0.045 * (1 - np.cos(t * np.pi / 2))], 1)[
            ::-1
        ]
        profile = np.vstack([[[0.0, 0.0]], outer, rim, inner[:-1], [[0.0, 0.005]]])
        return revolve(profile, sections=64)
    if prims is not None:
        lo = np.min([g.pos - np.sum(g.size) - 0.002 for g in prims], 0)
        hi = np.max([g.pos + np.sum(g.size) + 0.002 for g in prims], 0)
        sdf = lambda p: np.min([g.signed_distance(p) for g in prims], axis=0)  # noqa: E731
        return marching_tetrahedra(sdf, lo, hi, _GRID[object_id])
    raise KeyError(object_id)


def shift(geoms: list[CollisionGeom], offset: np.ndarray) -> list[CollisionGeom]:
    return [
        CollisionGeom(g.name, g.body, g.type, g.size, g.pos + offset, g.rot, g.vertices, g.faces)
        for g in geoms
    ]
