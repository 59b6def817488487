"""Objects for grasp synthesis: a procedural library and import of user meshes.

    from dexray.assets.objects import list_objects, load_object
    obj = load_object("mug")     # ObjectAsset: .mesh (watertight trimesh), .content_hash, .mass, .collision
    obj.mjcf(name="obj")         # body/asset XML + mesh files for a MuJoCo scene (see scene.build_scene)

``load_object`` also takes a path to a .obj/.stl/.ply file (imported and validated, see ``importer``).
Meshes and CoACD decompositions are cached under ``$DEXRAY_CACHE`` (default ``~/.cache/dexray``).
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import trimesh

from dexray.assets.objects.asset import MjcfObject, ObjectAsset, content_hash
from dexray.assets.objects.cache import cache_dir, load_npz, save_npz
from dexray.assets.objects.decompose import convex_parts
from dexray.assets.objects.importer import MESH_SUFFIXES, import_mesh, validate_mesh
from dexray.assets.objects.library import LIBRARY_VERSION, SPECS, build_mesh, primitives, shift
from dexray.cluster.errors import UserError

_memo: dict[str, ObjectAsset] = {}
_lock = threading.Lock()


def list_objects(category: str | None = None) -> list[str]:
    """Library object ids (optionally of one category: tiny, regular, non_convex, tool, thin)."""
    return [k for k, s in SPECS.items() if category is None or s.category == category]


def categories() -> dict[str, str]:
    return {k: s.category for k, s in SPECS.items()}


def load_object(object_id: str, **import_kwargs) -> ObjectAsset:
    """A library object by id, or a user's mesh file by path (keyword arguments go to :func:`import_mesh`)."""
    if object_id in SPECS:
        with _lock:
            if object_id not in _memo:
                _memo[object_id] = _build(object_id)
            return _memo[object_id]
    if Path(object_id).suffix.lower() in MESH_SUFFIXES:
        return import_mesh(object_id, **import_kwargs)
    raise UserError(
        f"unknown object {object_id!r}; library objects: {', '.join(SPECS)} (or a path to a mesh file)"
    )


def _build(object_id: str) -> ObjectAsset:
    spec = SPECS[object_id]
    path = cache_dir("objects", "meshes") / f"{object_id}-v{LIBRARY_VERSION}.npz"
    data = load_npz(path)
    if data is None:
        mesh = build_mesh(object_id)
        offset = -np.asarray(mesh.center_mass)
        save_npz(
            path, vertices=np.asarray(mesh.vertices) + offset, faces=np.asarray(mesh.faces), offset=offset
        )
        data = load_npz(path)
    mesh = trimesh.Trimesh(data["vertices"], data["faces"], process=False)
    if spec.kind == "primitives":
        collision = shift(primitives(object_id), data["offset"])
    else:
        collision = convex_parts(mesh, content_hash(mesh))
    return ObjectAsset(object_id, spec.category, mesh, collision, spec.kind, spec.density, spec.description)


__all__ = [
    "MjcfObject",
    "ObjectAsset",
    "categories",
    "content_hash",
    "import_mesh",
    "list_objects",
    "load_object",
    "validate_mesh",
]
