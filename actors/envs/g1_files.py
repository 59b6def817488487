"""Versioned `.npz` files of the G1 pipeline (RSI demos, BC data, teacher policies): arrays plus a JSON
`meta` entry whose ``format`` names what the file is, read back with one clear line on any mismatch."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dexray.cluster.errors import UserError


def write_npz(path: str | Path, meta: dict, arrays: dict[str, np.ndarray], compressed: bool = False) -> Path:
    """Write atomically (a reader never sees half a file)."""
    from dexray.cluster.rundir import atomic_path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save = np.savez_compressed if compressed else np.savez
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        save(f, meta=np.array(json.dumps(meta)), **arrays)
    return path


def read_npz(
    path: str | Path, what: str, fmt: str, keys=None, hint: str = ""
) -> tuple[dict, dict[str, np.ndarray]]:
    """(meta, arrays) of a file whose meta format is `fmt`; `keys` None reads every array but meta.

    `what` names the file kind in the errors ("dexray G1 BC data file"); `hint` follows "not found".
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{what} not found: {path}{hint}")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            names = [k for k in z.files if k != "meta"] if keys is None else keys
            arrays = {k: z[k] for k in names}
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as err:
        raise UserError(f"{path} is not a {what} ({type(err).__name__})") from None
    if meta.get("format") != fmt:
        raise UserError(f"{path}: format {meta.get('format')!r}, this dexray reads {fmt!r}")
    return meta, arrays
