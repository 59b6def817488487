"""Scalar metrics of a run, to metrics.csv (for plots and reports) and TensorBoard (for watching).

The CSV has one row per `log` call: `step`, `wall_time`, then every key seen so far. When a new key
appears, the file is rewritten once (atomically) with the wider header and empty cells in the old
rows; otherwise rows are appended and flushed. New keys are rare after the first few steps, so
the rewrite cost does not matter, and every reader sees a well-formed file with one header.
"""

from __future__ import annotations

import csv
import io
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from dexray.cluster.errors import UserError
from dexray.cluster.rundir import RunDir, atomic_write_text

_FIXED = ("step", "wall_time")


class MetricsLogger:
    """Append scalars to a run's metrics.csv and its tb/ TensorBoard logs.

    Reopening a run directory (`--resume`) continues the same CSV with its existing columns.
    """

    def __init__(self, run_dir: RunDir | str | Path, tensorboard: bool = True):
        run = run_dir if isinstance(run_dir, RunDir) else RunDir(Path(run_dir))
        self.path = run.metrics_csv
        self._tb_dir = run.tb_dir
        self._tensorboard = tensorboard
        self._writer: Any = None
        self._keys: list[str] = []
        if self.path.is_file() and self.path.stat().st_size > 0:
            with open(self.path, newline="") as f:
                header = next(csv.reader(f), [])
            self._keys = [k for k in header if k not in _FIXED]
            with open(self.path, "rb") as f:
                f.seek(-1, 2)
                torn = f.read(1) != b"\n"
            if torn:
                self._rewrite(_read_rows(self.path))
        else:
            self._rewrite([])
        self._file = open(self.path, "a", newline="")  # noqa: SIM115 (held open across log calls)

    def log(self, step: int, **scalars: float) -> None:
        """Record `scalars` at `step`; values must be numbers (python, numpy or 0-d torch)."""
        values = {k: _to_float(k, v) for k, v in scalars.items()}
        new = [k for k in values if k not in self._keys]
        if new:
            self._file.close()
            rows = _read_rows(self.path)
            self._keys.extend(new)
            self._rewrite(rows)
            self._file = open(self.path, "a", newline="")  # noqa: SIM115 (held open across log calls)
        row = {
            "step": int(step),
            "wall_time": f"{time.time():.3f}",
            **{k: repr(v) for k, v in values.items()},
        }
        csv.DictWriter(self._file, fieldnames=self._header(), restval="").writerow(row)
        self._file.flush()
        if self._tensorboard:
            writer = self._tb_writer()
            for k, v in values.items():
                writer.add_scalar(k, v, global_step=int(step))

    def close(self) -> None:
        """Flush and close the CSV and TensorBoard files."""
        if not self._file.closed:
            self._file.close()
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> MetricsLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _header(self) -> list[str]:
        return [*_FIXED, *self._keys]

    def _rewrite(self, rows: list[dict[str, str]]) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self._header(), restval="", extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
        atomic_write_text(self.path, buf.getvalue())

    def _tb_writer(self) -> Any:
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._tb_dir.mkdir(parents=True, exist_ok=True)
            self._writer = SummaryWriter(log_dir=str(self._tb_dir))
        return self._writer


def _to_float(key: str, value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise TypeError(f"metric {key!r} must be a number, got {type(value).__name__}") from None


def _read_rows(path: Path) -> list[dict[str, str]]:
    """Rows of a metrics CSV; a torn last line (the process died mid-write) is dropped."""
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            return []
        return [dict(zip(header, r)) for r in reader if len(r) == len(header)]


def read_metrics_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a metrics.csv as float arrays; empty cells are NaN."""
    path = Path(path)
    rows = _read_rows(path)
    with open(path, newline="") as f:
        header = next(csv.reader(f), [])
    return {k: np.array([_cell(r.get(k, "")) for r in rows], dtype=np.float64) for k in header}


def read_metrics_columns(path: str | Path, needed) -> dict[str, np.ndarray]:
    """``read_metrics_csv`` for a command a user pointed at a file: a missing file or column is one line."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"metrics file not found: {path}")
    cols = read_metrics_csv(path)
    missing = [k for k in needed if k not in cols]
    if missing:
        have = ", ".join(k for k in cols if k not in ("step", "wall_time"))
        raise UserError(f"{path} has no column {missing[0]!r} (it has: {have})")
    return cols


def _cell(text: str) -> float:
    if text == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        return math.nan
