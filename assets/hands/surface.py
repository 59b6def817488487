"""Collision geometry of a compiled hand model, read back as plain data, and samples of its surface.

Grasp synthesis needs three things from the hand's shapes: points and outward normals on each link's
surface (to build Contact Fields), the primitives themselves (for python-fcl collision checks) and an
inside test (to drop sample points buried in a neighbouring primitive of the same link). All of them work in
the link's MuJoCo body frame, on the exact shapes MuJoCo collides.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dexray.cluster.errors import UserError

_TYPES = {
    mujoco.mjtGeom.mjGEOM_BOX: "box",
    mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule",
    mujoco.mjtGeom.mjGEOM_SPHERE: "sphere",
    mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder",
    mujoco.mjtGeom.mjGEOM_ELLIPSOID: "ellipsoid",
    mujoco.mjtGeom.mjGEOM_MESH: "mesh",
}
_TYPES = {int(k): v for k, v in _TYPES.items()}


@dataclass(frozen=True)
class CollisionGeom:
    """One colliding geom in its body's frame. ``size`` follows MuJoCo (box half-extents; capsule and
    cylinder (radius, half-length along local z); sphere (radius,)); meshes carry their vertices/faces
    in the geom frame (MuJoCo collides their convex hull)."""

    name: str
    body: str
    type: str
    size: np.ndarray
    pos: np.ndarray
    rot: np.ndarray  # 3×3, geom frame in body frame
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None

    def to_body(self, local: np.ndarray) -> np.ndarray:
        return local @ self.rot.T + self.pos

    def to_local(self, body_pts: np.ndarray) -> np.ndarray:
        return (body_pts - self.pos) @ self.rot

    def signed_distance(self, body_pts: np.ndarray) -> np.ndarray:
        """Signed distance of body-frame points (negative inside); exact for primitives, the convex hull's
        face-plane distance for meshes (exact inside, a lower bound outside)."""
        p = self.to_local(np.atleast_2d(body_pts))
        s = self.size
        if self.type == "sphere":
            return np.linalg.norm(p, axis=1) - s[0]
        if self.type == "box":
            q = np.abs(p) - s[:3]
            return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
        if self.type == "capsule":
            z = np.clip(p[:, 2], -s[1], s[1])
            return np.linalg.norm(p - np.stack([0 * z, 0 * z, z], 1), axis=1) - s[0]
        if self.type == "cylinder":
            d = np.stack([np.linalg.norm(p[:, :2], axis=1) - s[0], np.abs(p[:, 2]) - s[1]], 1)
            return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)
        if self.type == "ellipsoid":
            k0 = np.linalg.norm(p / s[:3], axis=1)
            k1 = np.linalg.norm(p / s[:3] ** 2, axis=1)
            return np.where(k1 > 0, k0 * (k0 - 1) / np.maximum(k1, 1e-12), -s[:3].min())
        eq = _hull_planes(self.vertices)
        return (p @ eq[:, :3].T + eq[:, 3]).max(axis=1)


def collision_geoms(model: mujoco.MjModel, bodies: list[str] | None = None) -> list[CollisionGeom]:
    """The colliding geoms (contype or conaffinity set) of ``bodies`` (default: all but the world)."""
    want = None if bodies is None else set(bodies)
    out = []
    for g in range(model.ngeom):
        if not (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue
        b = model.geom_bodyid[g]
        bname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
        if b == 0 or (want is not None and bname not in want):
            continue
        t = int(model.geom_type[g])
        if t not in _TYPES:
            raise UserError(f"geom {g} on {bname!r} has unsupported type {t} for grasp synthesis")
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        verts = faces = None
        if t == mujoco.mjtGeom.mjGEOM_MESH:
            m = model.geom_dataid[g]
            va, vn = model.mesh_vertadr[m], model.mesh_vertnum[m]
            fa, fn = model.mesh_faceadr[m], model.mesh_facenum[m]
            verts = model.mesh_vert[va : va + vn].astype(float)
            faces = model.mesh_face[fa : fa + fn].astype(np.int64)
        out.append(
            CollisionGeom(
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}",
                bname,
                _TYPES[t],
                model.geom_size[g].copy(),
                model.geom_pos[g].copy(),
                rot.reshape(3, 3),
                verts,
                faces,
            )
        )
    return out


def sample_surface(
    geoms: list[CollisionGeom], n: int, rng: np.random.Generator | int | None = None, *, tol: float = 1e-6
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` area-uniform samples of the outer surface of the union of ``geoms`` (one body's geoms).

    Returns points [m, 3], outward unit normals [m, 3] (body frame) and the index of the geom each point
    lies on; ``m ≤ n``: samples inside another of the geoms (further in than ``tol``) are dropped.
    """
    rng = np.random.default_rng(rng)
    if not geoms:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=int)
    areas = np.array([_area(g) for g in geoms])
    counts = rng.multinomial(n, areas / areas.sum())
    pts, nrm, idx = [], [], []
    for i, (g, k) in enumerate(zip(geoms, counts)):
        if k == 0:
            continue
        p, q = _sample_local(g, int(k), rng)
        pts.append(g.to_body(p))
        nrm.append(q @ g.rot.T)
        idx.append(np.full(len(p), i))
    pts, nrm, idx = np.concatenate(pts), np.concatenate(nrm), np.concatenate(idx)
    keep = np.ones(len(pts), dtype=bool)
    for i, g in enumerate(geoms):
        others = idx != i
        if others.any():
            keep[others] &= g.signed_distance(pts[others]) > -tol
    return pts[keep], nrm[keep], idx[keep]


def _area(g: CollisionGeom) -> float:
    s = g.size
    if g.type == "sphere":
        return 4 * np.pi * s[0] ** 2
    if g.type == "box":
        return 8 * (s[0] * s[1] + s[1] * s[2] + s[0] * s[2])
    if g.type == "capsule":
        return 4 * np.pi * s[0] * s[1] + 4 * np.pi * s[0] ** 2
    if g.type == "cylinder":
        return 4 * np.pi * s[0] * s[1] + 2 * np.pi * s[0] ** 2
    return float(_mesh(g).area)


def _sample_local(g: CollisionGeom, k: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    s = g.size
    if g.type == "sphere":
        n = _unit(rng.normal(size=(k, 3)))
        return n * s[0], n
    if g.type == "box":
        h = s[:3]
        face_area = np.array([h[1] * h[2], h[1] * h[2], h[0] * h[2], h[0] * h[2], h[0] * h[1], h[0] * h[1]])
        f = rng.choice(6, size=k, p=face_area / face_area.sum())
        axis, sign = f // 2, np.where(f % 2 == 0, 1.0, -1.0)
        p = rng.uniform(-1, 1, size=(k, 3)) * h
        p[np.arange(k), axis] = sign * h[axis]
        n = np.zeros((k, 3))
        n[np.arange(k), axis] = sign
        return p, n
    if g.type in ("capsule", "cylinder"):
        r, hl = s[0], s[1]
        side = 4 * np.pi * r * hl
        ends = 4 * np.pi * r**2 if g.type == "capsule" else 2 * np.pi * r**2
        on_side = rng.uniform(size=k) < side / (side + ends)
        th = rng.uniform(0, 2 * np.pi, size=k)
        n = np.stack([np.cos(th), np.sin(th), np.zeros(k)], 1)
        p = n * r
        p[:, 2] = rng.uniform(-hl, hl, size=k)
        m = ~on_side
        if g.type == "capsule":
            u = _unit(rng.normal(size=(m.sum(), 3)))
            n[m] = u
            p[m] = u * r + np.stack([0 * u[:, 0], 0 * u[:, 0], np.sign(u[:, 2]) * hl], 1)
        else:
            rr = r * np.sqrt(rng.uniform(size=m.sum()))
            sgn = np.where(rng.uniform(size=m.sum()) < 0.5, 1.0, -1.0)
            p[m] = np.stack([rr * np.cos(th[m]), rr * np.sin(th[m]), sgn * hl], 1)
            n[m] = np.stack([0 * rr, 0 * rr, sgn], 1)
        return p, n
    mesh = _mesh(g)
    import trimesh

    pts, face = trimesh.sample.sample_surface(mesh, k, seed=int(rng.integers(2**31)))
    return np.asarray(pts), np.asarray(mesh.face_normals[face])


def _mesh(g: CollisionGeom):
    import trimesh

    if g.type == "ellipsoid":
        m = trimesh.creation.icosphere(3)
        m.apply_scale(g.size[:3])
        return m
    return trimesh.Trimesh(g.vertices, g.faces, process=False).convex_hull


def _hull_planes(vertices: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull

    return ConvexHull(vertices).equations


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)
