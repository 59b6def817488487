"""Run directories, atomic writes and checkpoints: where a run's outputs live, never half-written.

Layout: `<root>/<pipeline>/<YYYYmmdd-HHMMSS>-<name>/` holding config.yaml, metrics.csv, tb/,
checkpoints/, plots/, recordings/ and report.md. All path arithmetic is in `RunDir` and
`_resolve_root`, so a storage URI root only has to be taught there.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dexray.cluster.errors import UserError

MARKER = ".dexray-run"
_CKPT_RE = re.compile(r"^step_(\d+)\.pt$")
_LATEST = "latest"


# ---------------------------------------------------------------------------------------------
# Atomic writes


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success fsync it and rename it onto `path`.

    On an exception the temporary file is removed and `path` is left as it was, so readers
    see either the old file or the complete new one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write `data` to `path` atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write `text` (UTF-8) to `path` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _fsync_dir(path: Path) -> None:
    """Make a rename durable; some filesystems do not allow opening a directory, which is fine."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# ---------------------------------------------------------------------------------------------
# Run directories


def _resolve_root(root: str | Path) -> Path:
    """The local directory behind a runs root; the one place a storage URI would be handled."""
    text = str(root)
    if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*://", text) and not text.startswith("file://"):
        raise UserError(f"runs root {text!r}: only local paths and file:// are supported")
    return Path(text.removeprefix("file://")).expanduser()


def _slug(text: str, what: str) -> str:
    slug = re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-.")
    if not slug:
        raise UserError(f"{what} {text!r} has no usable characters (letters, digits, . _ -)")
    return slug


@dataclass(frozen=True)
class RunDir:
    """One run's directory; construct with `create` (new run) or `open` (`--resume RUN_DIR`)."""

    path: Path

    @classmethod
    def create(cls, pipeline: str, name: str, root: str | Path = "runs") -> RunDir:
        """Make `<root>/<pipeline>/<YYYYmmdd-HHMMSS>-<name>/` with its subdirectories."""
        parent = _resolve_root(root) / _slug(pipeline, "pipeline")
        parent.mkdir(parents=True, exist_ok=True)
        base = f"{time.strftime('%Y%m%d-%H%M%S')}-{_slug(name, 'run name')}"
        for i in range(1000):
            path = parent / (base if i == 0 else f"{base}-{i}")
            try:
                path.mkdir()
            except FileExistsError:
                continue
            run = cls(path)
            for sub in (run.tb_dir, run.checkpoints_dir, run.plots_dir, run.recordings_dir):
                sub.mkdir()
            marker = {"pipeline": pipeline, "name": name, "created": time.strftime("%Y-%m-%dT%H:%M:%S")}
            atomic_write_text(path / MARKER, json.dumps(marker) + "\n")
            return run
        raise UserError(f"could not create a run directory under {parent} named {base}")

    @classmethod
    def open(cls, path: str | Path) -> RunDir:
        """An existing run directory, e.g. for `--resume`; missing subdirectories are recreated."""
        p = _resolve_root(path)
        if not p.is_dir():
            raise UserError(f"run directory not found: {p}")
        if not (p / MARKER).is_file():
            raise UserError(f"not a dexray run directory (no {MARKER}): {p}")
        run = cls(p)
        for sub in (run.tb_dir, run.checkpoints_dir, run.plots_dir, run.recordings_dir):
            sub.mkdir(exist_ok=True)
        return run

    @property
    def pipeline(self) -> str:
        return json.loads((self.path / MARKER).read_text())["pipeline"]

    @property
    def config_path(self) -> Path:
        return self.path / "config.yaml"

    @property
    def metrics_csv(self) -> Path:
        return self.path / "metrics.csv"

    @property
    def tb_dir(self) -> Path:
        return self.path / "tb"

    @property
    def checkpoints_dir(self) -> Path:
        return self.path / "checkpoints"

    @property
    def plots_dir(self) -> Path:
        return self.path / "plots"

    @property
    def recordings_dir(self) -> Path:
        return self.path / "recordings"

    @property
    def report_path(self) -> Path:
        return self.path / "report.md"

    def __fspath__(self) -> str:
        return str(self.path)

    def __str__(self) -> str:
        return str(self.path)


# ---------------------------------------------------------------------------------------------
# Checkpoints


def _as_run(run_dir: RunDir | str | Path) -> RunDir:
    return run_dir if isinstance(run_dir, RunDir) else RunDir(Path(run_dir))


def _checkpoints(ckpt_dir: Path) -> list[tuple[int, Path]]:
    found = []
    for p in ckpt_dir.glob("step_*.pt"):
        m = _CKPT_RE.match(p.name)
        if m:
            found.append((int(m.group(1)), p))
    return sorted(found)


def save_checkpoint(run_dir: RunDir | str | Path, step: int, state: dict[str, Any], keep: int = 3) -> Path:
    """Write `checkpoints/step_<step>.pt` atomically, point `latest` at it, keep the newest `keep`."""
    import torch

    if keep < 1:
        raise ValueError("keep must be at least 1")
    ckpt_dir = _as_run(run_dir).checkpoints_dir
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    path = ckpt_dir / f"step_{int(step):012d}.pt"
    with atomic_path(path) as tmp:
        torch.save({"step": int(step), "state": state}, tmp)
    atomic_write_text(ckpt_dir / _LATEST, path.name + "\n")
    for _, old in _checkpoints(ckpt_dir)[:-keep]:
        if old != path:
            old.unlink(missing_ok=True)
    return path


def load_latest_checkpoint(
    run_dir: RunDir | str | Path, weights_only: bool = True
) -> tuple[int, dict[str, Any]] | None:
    """`(step, state)` of the newest checkpoint, or None when the run has none yet.

    `weights_only=True` (torch's safe loader) accepts tensors, containers and numbers; pass False
    only for checkpoints you trust that hold other objects such as numpy arrays.
    """
    import torch

    ckpt_dir = _as_run(run_dir).checkpoints_dir
    latest = ckpt_dir / _LATEST
    path = None
    if latest.is_file():
        candidate = ckpt_dir / latest.read_text().strip()
        if _CKPT_RE.match(candidate.name) and candidate.is_file():
            path = candidate
    if path is None:
        found = _checkpoints(ckpt_dir)
        if not found:
            return None
        path = found[-1][1]
    try:
        blob = torch.load(path, map_location="cpu", weights_only=weights_only)
    except Exception as e:
        raise UserError(f"cannot read checkpoint {path}: {type(e).__name__}: {str(e).splitlines()[0]}") from e
    return int(blob["step"]), blob["state"]


def resume_run(resume: str | Path) -> tuple[RunDir, dict[str, Any]]:
    """The run directory a training continues in and the state of its newest checkpoint (the driver's
    own file, so not torch's weights-only loader); a run with no checkpoint yet is a UserError."""
    run = RunDir.open(resume)
    found = load_latest_checkpoint(run, weights_only=False)
    if found is None:
        raise UserError(f"{resume} has no checkpoint to resume from")
    return run, found[1]
