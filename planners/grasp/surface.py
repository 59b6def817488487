"""Triangle meshes of a MuJoCo body's collision geoms, and surface samples on them, in the body frame.

The Contact Field samples contact patches from these; the collision filter builds its FCL shapes from the
same geoms, so what the synthesis plans against is what MuJoCo validates against.
"""

from __future__ import annotations

import logging

import mujoco
import numpy as np
import trimesh

from dexray.planners.grasp.kinematics import quat_to_mat


def geom_mesh(model: mujoco.MjModel, g: int) -> trimesh.Trimesh:
    """Geom ``g`` as a triangle mesh in its body's frame."""
    t, size = model.geom_type[g], model.geom_size[g]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif t == G.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[12, 12])
    elif t == G.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=16)
    elif t == G.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * size[:3])
    elif t == G.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size[:3])
    elif t == G.mjGEOM_MESH:
        m = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
        f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
        mesh = trimesh.Trimesh(model.mesh_vert[v0 : v0 + nv].copy(), model.mesh_face[f0 : f0 + nf].copy())
    else:
        raise ValueError(f"geom type {int(t)} has no surface to sample")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = quat_to_mat(model.geom_quat[g]), model.geom_pos[g]
    mesh.apply_transform(T)
    return mesh


def collision_geoms(model: mujoco.MjModel, body: int) -> list[int]:
    """The body's geoms that collide (contype or conaffinity set)."""
    return [
        g
        for g in range(model.ngeom)
        if model.geom_bodyid[g] == body and (model.geom_contype[g] or model.geom_conaffinity[g])
    ]


def body_mesh(model: mujoco.MjModel, body: int) -> trimesh.Trimesh | None:
    parts = [geom_mesh(model, g) for g in collision_geoms(model, body)]
    return trimesh.util.concatenate(parts) if parts else None


def even_samples(mesh: trimesh.Trimesh, n: int, seed: int):
    """Poisson-disc surface samples; trimesh warns when it returns fewer than asked, which is expected."""
    log = logging.getLogger("trimesh")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        return trimesh.sample.sample_surface_even(mesh, n, seed=seed)
    finally:
        log.setLevel(level)


def sample_surface(
    mesh: trimesh.Trimesh,
    n: int,
    rng: np.random.Generator,
    normal_axis: np.ndarray | None = None,
    min_cos: float = -1.0,
    oversample: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` area-uniform points and outward normals whose normal is within the cone (axis, min_cos)."""
    pts, faces = even_samples(mesh, n * oversample, int(rng.integers(1 << 31)))
    if len(pts) < n:  # sample_surface_even may return fewer than asked for on small meshes
        pts, faces = trimesh.sample.sample_surface(mesh, n * oversample, seed=int(rng.integers(1 << 31)))
    normals = mesh.face_normals[faces]
    if normal_axis is not None:
        axis = np.asarray(normal_axis, float) / np.linalg.norm(normal_axis)
        keep = normals @ axis >= min_cos
        pts, normals = pts[keep], normals[keep]
    if len(pts) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    pick = rng.choice(len(pts), size=min(n, len(pts)), replace=False)
    return pts[pick], normals[pick]
