"""Convex decomposition with CoACD, cached on disk by the mesh's content hash and the parameters."""

from __future__ import annotations

import hashlib
import json
import threading

import numpy as np
import trimesh

from dexray.assets.hands.surface import CollisionGeom
from dexray.assets.objects.cache import cache_dir, load_npz, save_npz

# CoACD settings: concavity threshold 0.05 (its default), at most 24 parts, no remeshing (meshes reaching
# here are validated watertight manifolds), a lighter search than the defaults, a fixed seed.
COACD_PARAMS = {
    "threshold": 0.05,
    "max_convex_hull": 24,
    "preprocess_mode": "off",
    "resolution": 1000,
    "mcts_iterations": 60,
    "mcts_nodes": 10,
    "seed": 0,
}
_lock = threading.Lock()


def params_key(params: dict) -> str:
    return hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:12]


def convex_parts(mesh: trimesh.Trimesh, mesh_hash: str, params: dict | None = None) -> list[CollisionGeom]:
    """CoACD's convex parts of ``mesh`` (object frame), from the cache when this mesh and parameter set
    have been decomposed before (``<cache>/objects/decomp/<hash>-coacd-<params>.npz``)."""
    params = dict(COACD_PARAMS if params is None else params)
    path = cache_dir("objects", "decomp") / f"{mesh_hash}-coacd-{params_key(params)}.npz"
    data = load_npz(path)
    if data is None:
        import coacd

        with _lock:  # CoACD is not re-entrant across threads
            coacd.set_log_level("error")
            parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), **params)
        data = {}
        for i, (v, f) in enumerate(parts):
            data[f"v{i}"] = np.asarray(v, float)
            data[f"f{i}"] = np.asarray(f, np.int64)
        save_npz(path, **data)
    n = len([k for k in data if k.startswith("v")])
    return [_part(data[f"v{i}"], data[f"f{i}"], f"part{i}") for i in range(n)]


def convex_hull_part(mesh: trimesh.Trimesh) -> list[CollisionGeom]:
    h = mesh.convex_hull
    return [_part(np.asarray(h.vertices), np.asarray(h.faces), "hull")]


def _part(v: np.ndarray, f: np.ndarray, name: str) -> CollisionGeom:
    return CollisionGeom(name, "object", "mesh", np.zeros(3), np.zeros(3), np.eye(3), v, f)
