"""An object's contact surface S(O) (seed-004 Def. 4.3), prepared once per object for many passes.

Samples of (point, outward normal) spread evenly over the mesh; those in concavities a finger cannot
reach are removed (the paper's object preprocessing; it names no algorithm, so this is dexray's choice:
a sample is unreachable when every ray of a cone around its normal hits the object again within a
finger's width). A k-nearest-neighbour graph over the samples is the "project onto the domain" step of
the contact search: a perturbed contact moves to a neighbouring sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from dexray.planners.grasp.surface import even_samples


@dataclass
class ObjectSurface:
    points: np.ndarray  # [S, 3] object frame
    normals: np.ndarray  # [S, 3] outward
    neighbours: np.ndarray  # [S, K] indices of the nearest samples (excluding itself)
    center: np.ndarray  # [3] reference point of the wrench (the centroid)
    radius: float  # the object's size (max distance of a sample from the center): λ = 1/r²
    removed: int  # samples dropped as unreachable concavities


def _cone_directions(n: np.ndarray, half_angle: float, count: int) -> np.ndarray:
    """``count`` unit vectors on a cone of ``half_angle`` around each normal n [S, 3] → [S, count, 3]."""
    helper = np.where(np.abs(n[:, :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    x = np.cross(n, helper)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(n, x)
    phi = 2 * np.pi * np.arange(count) / count
    ring = np.cos(phi)[None, :, None] * x[:, None] + np.sin(phi)[None, :, None] * y[:, None]
    return np.cos(half_angle) * n[:, None] + np.sin(half_angle) * ring


def reachable(
    mesh: trimesh.Trimesh, points, normals, clearance: float = 0.02, half_angle: float = 0.6, rays=8
):
    """False where every ray of the cone (and the normal) meets the object again within ``clearance``."""
    dirs = np.concatenate([normals[:, None], _cone_directions(normals, half_angle, rays)], axis=1)
    S, R, _ = dirs.shape
    origins = np.repeat(points + 1e-4 * normals, R, axis=0)
    locs, ray_idx, _ = mesh.ray.intersects_location(origins, dirs.reshape(-1, 3), multiple_hits=False)
    blocked = np.zeros(S * R, dtype=bool)
    if len(ray_idx):
        dist = np.linalg.norm(locs - origins[ray_idx], axis=1)
        blocked[ray_idx[dist < clearance]] = True
    return ~blocked.reshape(S, R).all(axis=1)


def sample_count(mesh: trimesh.Trimesh, spacing: float = 0.005, lo: int = 256, hi: int = 2048) -> int:
    """Samples for about one per ``spacing`` of surface: contact search resolution, not object size."""
    return int(np.clip(mesh.area / spacing**2, lo, hi))


def prepare_surface(
    mesh: trimesh.Trimesh, n_samples: int | None = None, k: int = 12, seed: int = 0, clearance: float = 0.02
) -> ObjectSurface:
    n_samples = n_samples or sample_count(mesh)
    pts, faces = even_samples(mesh, n_samples, seed)
    normals = mesh.face_normals[faces]
    keep = reachable(mesh, pts, normals, clearance)
    pts, normals = pts[keep], normals[keep]
    center = np.asarray(mesh.center_mass if mesh.is_watertight else mesh.centroid, float)
    tree = cKDTree(pts)
    _, nb = tree.query(pts, k=min(k + 1, len(pts)))
    return ObjectSurface(
        points=pts,
        normals=normals,
        neighbours=nb[:, 1:],
        center=center,
        radius=float(np.linalg.norm(pts - center, axis=1).max()),
        removed=int((~keep).sum()),
    )
