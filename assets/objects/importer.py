"""Import of a user's mesh (.obj, .stl, .ply): validated, then given a CoACD collision model (cached)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from dexray.assets.objects.asset import ObjectAsset, content_hash
from dexray.assets.objects.decompose import convex_parts
from dexray.cluster.errors import UserError

MESH_SUFFIXES = (".obj", ".stl", ".ply")
MIN_EXTENT = 0.005  # m: smaller than this is no graspable object (or the file is not in metres)
MAX_EXTENT = 1.0  # m: larger is beyond any hand here, and the usual sign of a mesh in millimetres


def validate_mesh(mesh: trimesh.Trimesh, where: str) -> trimesh.Trimesh:
    """Check a mesh for grasp synthesis and return it cleaned (duplicate vertices merged, outward winding).

    Raises :class:`UserError` naming the first problem: empty, non-finite vertices, absurd scale, degenerate
    faces, non-manifold edges, open edges (not watertight), inconsistent winding, or no volume.
    """
    v = np.asarray(mesh.vertices, float)
    f = np.asarray(mesh.faces, np.int64)
    if len(v) == 0 or len(f) == 0:
        raise UserError(f"{where}: the mesh is empty ({len(v)} vertices, {len(f)} faces)")
    if not np.isfinite(v).all():
        raise UserError(f"{where}: the mesh has non-finite vertex coordinates (NaN or inf)")
    extent = float((v[f].reshape(-1, 3).max(0) - v[f].reshape(-1, 3).min(0)).max())
    if extent > MAX_EXTENT:
        hint = " — it looks like millimetres; pass scale=0.001" if 10 < extent < 5000 else ""
        raise UserError(
            f"{where}: absurd scale: the mesh is {extent:.4g} units across, but dexray's units are metres "
            "and "
            f"objects must be {MIN_EXTENT * 1000:g} mm – {MAX_EXTENT:g} m{hint}"
        )
    if extent < MIN_EXTENT:
        hint = " — it looks like kilometres or a wrong scale" if extent > 0 else ""
        raise UserError(
            f"{where}: absurd scale: the mesh is {extent:.4g} units across, "
            f"smaller than {MIN_EXTENT * 1000:g} mm{hint}"
        )
    m = trimesh.Trimesh(v, f, process=False)
    m.merge_vertices(digits_vertex=9)
    tri = m.vertices[m.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    repeated = (
        (m.faces[:, 0] == m.faces[:, 1]) | (m.faces[:, 1] == m.faces[:, 2]) | (m.faces[:, 0] == m.faces[:, 2])
    )
    degenerate = repeated | (area <= 1e-14 * max(extent, 1e-9) ** 2)
    if degenerate.any():
        raise UserError(
            f"{where}: {int(degenerate.sum())} degenerate faces (zero area or a repeated vertex), e.g. face "
            f"{int(np.flatnonzero(degenerate)[0])}; remove them before import"
        )
    edges = np.sort(m.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    if (counts > 2).any():
        raise UserError(
            f"{where}: non-manifold: {int((counts > 2).sum())} edges are shared by more than two faces"
        )
    if (counts == 1).any():
        raise UserError(
            f"{where}: not watertight: {int((counts == 1).sum())} open (boundary) edges; "
            "close the holes first"
        )
    if not m.is_winding_consistent:
        raise UserError(f"{where}: inconsistent face winding (neighbouring faces disagree on the outside)")
    if m.volume < 0:
        m.invert()  # consistently inside-out: flip it
    if m.volume <= 1e-12:
        raise UserError(f"{where}: the mesh encloses no volume")
    return m


def load_mesh_file(path: str | Path, scale: float = 1.0) -> trimesh.Trimesh:
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise UserError(
            f"{path}: unsupported mesh format {path.suffix!r}; use one of {', '.join(MESH_SUFFIXES)}"
        )
    if not path.is_file():
        raise UserError(f"mesh file not found: {path}")
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for malformed files
        raise UserError(f"{path}: cannot read the mesh: {exc}") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise UserError(f"{path}: the mesh is empty (no triangles)")
    if scale != 1.0:
        loaded = trimesh.Trimesh(np.asarray(loaded.vertices) * scale, loaded.faces, process=False)
    return loaded


def import_mesh(
    path: str | Path, *, scale: float = 1.0, density: float = 500.0, object_id: str | None = None
) -> ObjectAsset:
    """A user's mesh as an :class:`ObjectAsset` (frame as in the file, times ``scale``), with a CoACD
    collision model cached by content hash. Invalid meshes raise :class:`UserError`."""
    path = Path(path)
    if not density > 0:
        raise UserError(f"density must be positive (got {density})")
    mesh = validate_mesh(load_mesh_file(path, scale), str(path))
    h = content_hash(mesh)
    parts = convex_parts(mesh, h)
    return ObjectAsset(
        id=object_id or f"file:{path.stem}",
        category="imported",
        mesh=mesh,
        collision=parts,
        collision_kind="coacd",
        density=density,
        description=f"imported from {path.name}",
        source=str(path.resolve()),
    )
