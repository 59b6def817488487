"""The hand's Contact Field (seed-004 Def. 4.1–4.2): where each contact patch can be, with which normal.

Built once per hand: points and outward normals sampled on every patch are moved by forward kinematics
through random joint configurations, and the resulting (position, normal) samples are binned into voxels
of the hand frame. Each sample keeps its patch, its body-local point and normal and the configuration that
put it there, so the kinematics stage can recover p̃, ñ and a joint seed for a contact.

The paper stores per-patch LBVHs on the GPU. On a CPU the equivalent is one flat, read-only set of arrays
per finger, sorted by voxel key: a lookup is a ``searchsorted`` plus a fixed-width gather, vectorised over
queries, and the arrays go into Ray's object store once per node (zero-copy numpy for every worker).
Voxels hold at most ``max_per_voxel`` samples (a random subset), which bounds memory and lookup width.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from dexray.planners.grasp.kinematics import HandKinematics

_OFFSET = 1 << 20  # voxel indices are packed as three 21-bit fields


@dataclass(frozen=True)
class Patch:
    """A contact patch: body-local points and outward normals on one link, and the finger it belongs to."""

    name: str
    body: str
    finger: int
    points: np.ndarray = field(repr=False)  # [m, 3]
    normals: np.ndarray = field(repr=False)  # [m, 3] unit, pointing out of the link


@dataclass(frozen=True)
class FieldParams:
    voxel: float = 0.01  # m: the paper's 1 cm reference resolution
    n_configs: int = 2048  # random joint configurations per build
    max_per_voxel: int = 8
    seed: int = 0


def voxel_keys(points: np.ndarray, voxel: float) -> np.ndarray:
    ijk = np.floor(np.asarray(points) / voxel).astype(np.int64) + _OFFSET
    return (ijk[..., 0] << 42) | (ijk[..., 1] << 21) | ijk[..., 2]


class ContactField:
    """Per-finger voxel tables of (position, normal) samples in the hand frame; see the module docstring."""

    ARRAYS = ("keys", "pos", "normal", "patch", "point", "config")

    def __init__(
        self, tables: list[dict[str, np.ndarray]], configs: np.ndarray, params: FieldParams, meta: dict
    ):
        self.tables, self.configs, self.params, self.meta = tables, configs, params, meta
        self.grids = [self._grid(t) for t in tables]

    def _grid(self, t: dict) -> dict:
        """A dense voxel → (start, count) index over the finger's bounding box: an O(1) lookup.

        Tables are sorted by packed (i, j, k) keys, which is the C order of the dense grid, so each
        voxel's samples are one contiguous run."""
        ijk = np.floor(t["pos"] / self.params.voxel).astype(np.int64)
        lo, dims = ijk.min(0), ijk.max(0) - ijk.min(0) + 1
        flat = np.ravel_multi_index((ijk - lo).T, dims)
        count = np.bincount(flat, minlength=int(np.prod(dims))).astype(np.int32)
        start = np.searchsorted(flat, np.arange(len(count)), side="left")
        return {"lo": lo, "dims": dims, "start": start, "count": count}

    @property
    def n_fingers(self) -> int:
        return len(self.tables)

    @classmethod
    def build(
        cls, kin: HandKinematics, patches: list[Patch], params: FieldParams = FieldParams()
    ) -> ContactField:
        rng = np.random.default_rng(params.seed)
        configs = rng.uniform(kin.lower, kin.upper, (params.n_configs, kin.nq))
        fk = kin.forward(configs)
        n_fingers = 1 + max(p.finger for p in patches)
        per_finger: list[list[dict]] = [[] for _ in range(n_fingers)]
        for pid, patch in enumerate(patches):
            body = kin.body_index(patch.body)
            m = len(patch.points)
            bodies = np.full((params.n_configs, m), body)
            pos = kin.points(fk, bodies, np.broadcast_to(patch.points, (params.n_configs, m, 3)))
            nrm = kin.vectors(fk, bodies, np.broadcast_to(patch.normals, (params.n_configs, m, 3)))
            per_finger[patch.finger].append(
                {
                    "pos": pos.reshape(-1, 3),
                    "normal": nrm.reshape(-1, 3),
                    "patch": np.full(params.n_configs * m, pid),
                    "point": np.tile(np.arange(m), params.n_configs),
                    "config": np.repeat(np.arange(params.n_configs), m),
                }
            )
        tables = [cls._table(parts, params, rng) for parts in per_finger]
        meta = {"patches": [(p.name, p.body, p.finger) for p in patches], "params": asdict(params)}
        return cls(tables, configs.astype(np.float32), params, meta)

    @staticmethod
    def _table(parts: list[dict], params: FieldParams, rng: np.random.Generator) -> dict[str, np.ndarray]:
        cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        keys = voxel_keys(cat["pos"], params.voxel)
        order = rng.permutation(len(keys))  # a random subset survives the per-voxel cap
        order = order[np.argsort(keys[order], kind="stable")]
        keys = keys[order]
        first = np.searchsorted(keys, keys, side="left")
        keep = order[(np.arange(len(keys)) - first) < params.max_per_voxel]
        keep = keep[np.argsort(voxel_keys(cat["pos"][keep], params.voxel), kind="stable")]
        return {
            "keys": voxel_keys(cat["pos"][keep], params.voxel),
            "pos": cat["pos"][keep].astype(np.float32),
            "normal": cat["normal"][keep].astype(np.float32),
            "patch": cat["patch"][keep].astype(np.int16),
            "point": cat["point"][keep].astype(np.int32),
            "config": cat["config"][keep].astype(np.int32),
        }

    def lookup(self, finger: int, points: np.ndarray, normals: np.ndarray, cos_hit: float) -> np.ndarray:
        """For object surface samples (points, *outward* normals) [N, 3]: the index of the finger's field
        sample in the same voxel whose normal opposes the surface normal best, if −ñᵀn ≥ ``cos_hit``; else −1.
        """
        t, g = self.tables[finger], self.grids[finger]
        out = np.full(len(points), -1, np.int64)
        ijk = np.floor(points * (1.0 / self.params.voxel) - g["lo"]).astype(np.int32)
        dims = g["dims"]
        inside = (ijk >= 0).all(1) & (ijk < dims).all(1)
        cell = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        count = np.where(inside, g["count"][np.where(inside, cell, 0)], 0)
        rows = np.flatnonzero(count)
        cell, count = cell[rows], count[rows]
        if not len(rows):
            return out
        width = int(count.max())
        idx = g["start"][cell][:, None] + np.arange(width)[None]
        valid = np.arange(width)[None] < count[:, None]
        idx = np.where(valid, idx, 0)
        align = np.where(valid, -np.einsum("nwk,nk->nw", t["normal"][idx], normals[rows]), -np.inf)
        best = np.argmax(align, axis=1)
        r = np.arange(len(rows))
        hit = align[r, best] >= cos_hit
        out[rows[hit]] = idx[r, best][hit]
        return out

    def sample(self, finger: int, index: np.ndarray) -> dict[str, np.ndarray]:
        t = self.tables[finger]
        return {k: t[k][index] for k in ("pos", "normal", "patch", "point", "config")}

    # --- persistence: a content-addressed cache, written atomically, loaded read-only ---

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"configs": self.configs}
        for f, t in enumerate(self.tables):
            out |= {f"f{f}_{k}": t[k] for k in self.ARRAYS}
        return out

    def save(self, path: str | Path) -> Path:
        from dexray.cluster.rundir import atomic_path

        meta = json.dumps(self.meta).encode()
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, meta=np.frombuffer(meta, np.uint8), **self.arrays())
        return Path(path)

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], meta: dict) -> ContactField:
        """Rebuild from ``arrays()`` (e.g. out of Ray's object store: read-only, zero-copy)."""
        n_fingers = 1 + max(f for _, _, f in meta["patches"])
        tables = [{k: arrays[f"f{f}_{k}"] for k in cls.ARRAYS} for f in range(n_fingers)]
        return cls(tables, arrays["configs"], FieldParams(**meta["params"]), meta)

    @classmethod
    def load(cls, path: str | Path) -> ContactField:
        with np.load(path) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            n_fingers = 1 + max(f for _, _, f in meta["patches"])
            tables = [{k: z[f"f{f}_{k}"] for k in cls.ARRAYS} for f in range(n_fingers)]
            for t in tables:
                for a in t.values():
                    a.setflags(write=False)
            return cls(tables, z["configs"], FieldParams(**meta["params"]), meta)


def field_key(kin: HandKinematics, patches: list[Patch], params: FieldParams, model_hash: str) -> str:
    """Content hash of everything the field depends on: the hand model, its patches and the parameters."""
    h = hashlib.sha256(model_hash.encode())
    h.update(json.dumps(asdict(params), sort_keys=True).encode())
    h.update(json.dumps(kin.joint_names).encode())
    for p in patches:
        h.update(f"{p.name}|{p.body}|{p.finger}".encode())
        h.update(np.round(np.asarray(p.points, float), 6).tobytes())
        h.update(np.round(np.asarray(p.normals, float), 6).tobytes())
    return h.hexdigest()[:20]


def cache_dir() -> Path:
    return Path(os.environ.get("DEXRAY_CACHE", Path.home() / ".cache" / "dexray")) / "contact_fields"


def cached_field(
    kin: HandKinematics, patches: list[Patch], params: FieldParams, model_hash: str, name: str = "hand"
) -> ContactField:
    """Load the field from the cache, or build and cache it (atomically: concurrent builders are safe)."""
    path = cache_dir() / f"{name}-{field_key(kin, patches, params, model_hash)}.npz"
    if path.is_file():
        return ContactField.load(path)
    field_ = ContactField.build(kin, patches, params)
    field_.save(path)
    return ContactField.load(path)
