"""Datasets as DESIGN.md defines them: sharded Parquet plus a ``manifest.json`` that makes runs resumable.

A run is a list of work units with stable ids; each unit's rows go into one shard, written under a
temporary name and renamed when complete, and the manifest (rewritten atomically after every shard)
records which units are done. Rerunning the same command therefore completes what is missing and writes
nothing twice, and a killed writer leaves at most a temporary file, never a half-written shard.

The manifest's ``identity`` (model hashes, object hashes, parameters) must match for a rerun to resume:
a directory that holds another run's manifest is a user error, and nothing is written to it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from dexray.cluster.errors import UserError
from dexray.cluster.rundir import atomic_path, atomic_write_text

MANIFEST = "manifest.json"


class ShardedDataset:
    def __init__(self, root: str | Path, kind: str, identity: dict, info: dict | None = None):
        """Open or create the dataset at ``root``; ``identity`` must match an existing manifest's."""
        self.root = Path(root)
        path = self.root / MANIFEST
        if path.is_file():
            try:
                manifest = json.loads(path.read_text())
            except json.JSONDecodeError as err:
                raise UserError(f"{path} is not a dataset manifest ({err})") from None
            if manifest.get("kind") != kind or manifest.get("identity") != _jsonable(identity):
                raise UserError(
                    f"{self.root} holds another run's dataset ({manifest.get('kind')}, different "
                    "parameters or inputs); choose a new --out"
                )
            self.manifest = manifest
        else:
            if self.root.exists() and any(self.root.iterdir()):
                raise UserError(f"{self.root} is not empty and has no {MANIFEST}; choose a new --out")
            self.manifest = {
                "kind": kind,
                "identity": _jsonable(identity),
                "info": _jsonable(info or {}),
                "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
                "shards": {},
                "totals": {},
            }

    def done(self, unit: str) -> bool:
        shard = self.manifest["shards"].get(unit)
        return shard is not None and (self.root / shard["file"]).is_file()

    def write(self, unit: str, table: pa.Table, stats: dict) -> Path:
        """Write one unit's shard atomically, then record it in the manifest (also atomically)."""
        self.root.mkdir(parents=True, exist_ok=True)
        name = "shard-" + unit.replace("/", "-") + ".parquet"
        with atomic_path(self.root / name) as tmp:
            pq.write_table(table, tmp, compression="zstd")
        self.manifest["shards"][unit] = {"file": name, "rows": table.num_rows, **_jsonable(stats)}
        self.save()
        return self.root / name

    def set_totals(self, totals: dict) -> None:
        self.manifest["totals"] = _jsonable(totals)
        self.save()

    def save(self) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.root / MANIFEST, json.dumps(self.manifest, indent=1) + "\n")

    def read(self, columns: list[str] | None = None) -> pa.Table:
        files = [self.root / s["file"] for s in self.manifest["shards"].values()]
        files = [f for f in files if f.is_file()]
        if not files:
            raise UserError(f"{self.root} has no shards yet")
        return pa.concat_tables([pq.read_table(f, columns=columns) for f in sorted(files)])

    @classmethod
    def open(cls, root: str | Path) -> ShardedDataset:
        path = Path(root) / MANIFEST
        if not path.is_file():
            raise UserError(f"{root} is not a dataset directory (no {MANIFEST})")
        manifest = json.loads(path.read_text())
        ds = cls.__new__(cls)
        ds.root, ds.manifest = Path(root), manifest
        return ds


def _jsonable(obj):
    """Round-trip through JSON so comparisons with a loaded manifest are exact (tuples → lists, ...)."""
    return json.loads(json.dumps(obj, default=str))
