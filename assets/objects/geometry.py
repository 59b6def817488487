"""Watertight triangle meshes without mesh booleans: surfaces of revolution, swept tubes, and the
zero level set of a signed distance field (union of primitives) by marching tetrahedra.

All three produce closed, consistently wound, 2-manifold meshes by construction: revolve/tube close their
ends with pole vertices; marching tetrahedra on a Kuhn (Freudenthal) split of a grid whose border lies
outside the shape emits every crossing edge's vertex once, so each mesh edge borders exactly two triangles.
"""

from __future__ import annotations

from itertools import permutations

import numpy as np
import trimesh


def revolve(profile: np.ndarray, sections: int = 96) -> trimesh.Trimesh:
    """Revolve a closed profile about z. ``profile`` [(r, z), ...] runs from a point on the axis (r = 0)
    to another point on the axis, with r > 0 in between, counter-clockwise seen from +y (so the outward
    normal is on the right of the direction of travel... for a profile that goes up the outside)."""
    profile = np.asarray(profile, float)
    if profile[0, 0] != 0 or profile[-1, 0] != 0 or np.any(profile[1:-1, 0] <= 0):
        raise ValueError("a revolve profile must start and end on the axis and stay off it in between")
    rings = profile[1:-1]
    th = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    ring_v = np.stack(
        [
            (rings[:, :1] * np.cos(th)).ravel(),
            (rings[:, :1] * np.sin(th)).ravel(),
            np.repeat(rings[:, 1], sections),
        ],
        1,
    )
    bottom, top = len(ring_v), len(ring_v) + 1
    verts = np.vstack([ring_v, [[0, 0, profile[0, 1]]], [[0, 0, profile[-1, 1]]]])
    faces = []
    k = np.arange(sections)
    k1 = (k + 1) % sections
    faces.append(np.stack([np.full(sections, bottom), k1, k], 1))
    for i in range(len(rings) - 1):
        a, b = i * sections, (i + 1) * sections
        faces.append(np.stack([a + k, a + k1, b + k1], 1))
        faces.append(np.stack([a + k, b + k1, b + k], 1))
    last = (len(rings) - 1) * sections
    faces.append(np.stack([np.full(sections, top), last + k, last + k1], 1))
    mesh = trimesh.Trimesh(verts, np.vstack(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def tube(path: np.ndarray, radii: np.ndarray, sections: int = 48) -> trimesh.Trimesh:
    """A closed tube along ``path`` [n, 3] with radius ``radii`` [n]; the end radii should be 0 (poles)."""
    path, radii = np.asarray(path, float), np.asarray(radii, float)
    tangents = np.gradient(path, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    # rotation-minimising frames (parallel transport) so the tube does not twist
    ref = np.array([0.0, 0.0, 1.0]) if abs(tangents[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    normal = np.cross(tangents[0], ref)
    normal /= np.linalg.norm(normal)
    normals = [normal]
    for i in range(1, len(path)):
        n = normals[-1] - tangents[i] * (normals[-1] @ tangents[i])
        normals.append(n / np.linalg.norm(n))
    normals = np.array(normals)
    binormals = np.cross(tangents, normals)
    th = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    inner = range(1, len(path) - 1)
    ring_v = np.concatenate(
        [
            path[i] + radii[i] * (np.outer(np.cos(th), normals[i]) + np.outer(np.sin(th), binormals[i]))
            for i in inner
        ]
    )
    start, end = len(ring_v), len(ring_v) + 1
    verts = np.vstack([ring_v, path[:1], path[-1:]])
    k = np.arange(sections)
    k1 = (k + 1) % sections
    faces = [np.stack([np.full(sections, start), k1, k], 1)]
    nr = len(path) - 2
    for i in range(nr - 1):
        a, b = i * sections, (i + 1) * sections
        faces.append(np.stack([a + k, a + k1, b + k1], 1))
        faces.append(np.stack([a + k, b + k1, b + k], 1))
    last = (nr - 1) * sections
    faces.append(np.stack([np.full(sections, end), last + k, last + k1], 1))
    mesh = trimesh.Trimesh(verts, np.vstack(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


# Kuhn split of the unit cube into 6 tetrahedra sharing the diagonal 0→7; corner b = x + 2y + 4z.
_TETS = np.array([[0, a, a + b, 7] for a, b, _ in permutations((1, 2, 4))])
_CORNERS = np.array([[b & 1, (b >> 1) & 1, (b >> 2) & 1] for b in range(8)])


def marching_tetrahedra(sdf, lo, hi, h: float, *, margin: int = 2, project: int = 3) -> trimesh.Trimesh:
    """The surface sdf(p) = 0 (sdf < 0 inside) sampled on a grid of spacing ``h`` over the box [lo, hi].

    ``sdf`` maps points [N, 3] to distances [N]. The box is padded by ``margin`` cells, so the shape must
    lie inside [lo, hi]. Crossing points are placed by linear interpolation along each grid edge (clamped
    to 2–98 % of the edge so no triangle degenerates), then moved onto the surface by ``project`` Newton
    steps along the field's gradient: smooth regions come out exact whatever ``h``; sharp edges and corners
    stay rounded over about ``h / 2``.
    """
    lo = np.asarray(lo, float) - margin * h
    hi = np.asarray(hi, float) + margin * h
    shape = np.ceil((hi - lo) / h).astype(int) + 1
    axes = [lo[i] + h * np.arange(shape[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    f = np.asarray(sdf(grid), float)
    f = np.where(f == 0.0, 1e-12, f)
    inside = f < 0
    nx, ny, nz = shape
    cube = inside.reshape(shape)
    if cube[[0, -1]].any() or cube[:, [0, -1]].any() or cube[:, :, [0, -1]].any():
        raise ValueError("the shape reaches the grid border; widen [lo, hi]")
    ids = np.arange(nx * ny * nz).reshape(shape)
    base = ids[:-1, :-1, :-1].ravel()
    offs = _CORNERS @ np.array([ny * nz, nz, 1])
    cubes = base[:, None] + offs[None, :]  # [ncube, 8]
    cin = inside[cubes]
    mixed = cin.any(1) & ~cin.all(1)
    tets = cubes[mixed][:, _TETS].reshape(-1, 4)
    tin = inside[tets]
    count = tin.sum(1)
    tets, tin, count = (
        tets[(count > 0) & (count < 4)],
        tin[(count > 0) & (count < 4)],
        count[(count > 0) & (count < 4)],
    )

    tris_edges = []
    # one inside or one outside vertex: one triangle on the three edges at that vertex
    for k in (1, 3):
        sel = count == k
        if not sel.any():
            continue
        t, m = tets[sel], tin[sel]
        lone = np.argmax(m if k == 1 else ~m, axis=1)
        rest = np.array([[j for j in range(4) if j != i] for i in range(4)])[lone]
        rows = np.arange(len(t))[:, None]
        a = t[rows, lone[:, None]]
        b = t[rows, rest]
        tris_edges.append(np.stack([np.stack([a[:, 0], b[:, j]], 1) for j in range(3)], 1))
    sel = count == 2
    if sel.any():
        t, m = tets[sel], tin[sel]
        order = np.argsort(~m, axis=1, kind="stable")  # the two inside first
        rows = np.arange(len(t))[:, None]
        s = t[rows, order]
        a, b, c, d = s[:, 0], s[:, 1], s[:, 2], s[:, 3]
        quad = np.stack(
            [np.stack([a, c], 1), np.stack([a, d], 1), np.stack([b, d], 1), np.stack([b, c], 1)], 1
        )
        tris_edges.append(quad[:, [0, 1, 2]])
        tris_edges.append(quad[:, [0, 2, 3]])
    te = np.concatenate(tris_edges)  # [ntri, 3, 2] node pairs
    # orient: inside node of every edge first
    flip = ~inside[te[..., 0]]
    te = np.where(flip[..., None], te[..., ::-1], te)
    n_nodes = nx * ny * nz
    key = te[..., 0].astype(np.int64) * n_nodes + te[..., 1]
    uniq, inv = np.unique(key.ravel(), return_inverse=True)
    ia, ib = uniq // n_nodes, uniq % n_nodes
    fa, fb = f[ia], f[ib]
    tt = np.clip(fa / (fa - fb), 0.02, 0.98)
    verts = grid[ia] + tt[:, None] * (grid[ib] - grid[ia])
    faces = inv.reshape(-1, 3)
    # wind each triangle so its normal points from the inside nodes to the outside ones
    tri = verts[faces]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    outward = (grid[te[:, :, 1]] - grid[te[:, :, 0]]).sum(1)
    faces = np.where(((nrm * outward).sum(1) < 0)[:, None], faces[:, ::-1], faces)
    eps = 1e-3 * h
    start = verts.copy()
    for _ in range(project):
        d = np.asarray(sdf(verts), float)
        grad = np.stack([(sdf(verts + eps * e) - sdf(verts - eps * e)) / (2 * eps) for e in np.eye(3)], 1)
        g2 = np.maximum((grad**2).sum(1), 1e-12)
        step = (d / g2)[:, None] * grad
        verts = verts - np.clip(step, -0.5 * h, 0.5 * h)
    # where projection squeezed a triangle (several vertices onto one sharp edge), keep the grid positions
    for _ in range(4):
        tri = verts[faces]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        bad = np.unique(faces[area < 1e-3 * h * h])
        if len(bad) == 0:
            break
        verts[bad] = start[bad]
    return trimesh.Trimesh(verts, faces, process=False)


def mesh_key(mesh: trimesh.Trimesh, decimals: int = 6) -> bytes:
    """The bytes a mesh's content hash is taken over: vertices rounded to ``decimals`` (µm) and faces."""
    v = np.round(np.asarray(mesh.vertices, float), decimals)
    v = np.where(v == 0, 0.0, v)  # no -0.0
    return (
        np.ascontiguousarray(v).tobytes() + np.ascontiguousarray(np.asarray(mesh.faces, np.int64)).tobytes()
    )
