"""Run directories: layout, resume, atomic writes, checkpoints, metrics CSV/TensorBoard and plots."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import torch

from dexray.cluster.errors import UserError
from dexray.cluster.metrics import MetricsLogger, read_metrics_csv
from dexray.cluster.plots import plot_learning_curves
from dexray.cluster.rundir import (
    RunDir,
    atomic_path,
    atomic_write_text,
    load_latest_checkpoint,
    save_checkpoint,
)


def test_create_lays_out_run_directory(tmp_path):
    run = RunDir.create("ppo", "my run/1", root=tmp_path)
    assert run.path.parent == tmp_path / "ppo"
    assert re.fullmatch(r"\d{8}-\d{6}-my-run-1", run.path.name)
    for sub in (run.tb_dir, run.checkpoints_dir, run.plots_dir, run.recordings_dir):
        assert sub.is_dir()
    assert run.config_path.name == "config.yaml" and run.metrics_csv.name == "metrics.csv"
    assert run.report_path.name == "report.md"
    again = RunDir.create("ppo", "my run/1", root=tmp_path)
    assert again.path != run.path  # same second, still a fresh directory
    assert run.pipeline == "ppo"


def test_open_for_resume(tmp_path):
    run = RunDir.create("tqc", "a", root=tmp_path)
    assert RunDir.open(run.path) == run
    with pytest.raises(UserError, match="not found"):
        RunDir.open(tmp_path / "nope")
    with pytest.raises(UserError, match="not a dexray run directory"):
        RunDir.open(tmp_path)
    with pytest.raises(UserError, match="only local paths"):
        RunDir.create("tqc", "a", root="s3://bucket/runs")


def test_atomic_write_leaves_old_file_and_no_temp_on_error(tmp_path):
    target = tmp_path / "data.txt"
    atomic_write_text(target, "old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half writ")
        raise RuntimeError("crash mid-write")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["data.txt"]
    atomic_write_text(target, "new")
    assert target.read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["data.txt"]


def test_checkpoints_keep_last_k_and_latest(tmp_path):
    run = RunDir.create("ppo", "ck", root=tmp_path)
    assert load_latest_checkpoint(run) is None
    for step in (10, 20, 30, 40):
        save_checkpoint(run, step, {"w": torch.full((3,), float(step)), "it": step}, keep=2)
    names = sorted(p.name for p in run.checkpoints_dir.iterdir())
    assert names == ["latest", "step_000000000030.pt", "step_000000000040.pt"]
    step, state = load_latest_checkpoint(RunDir.open(run.path))
    assert step == 40 and state["it"] == 40
    assert torch.equal(state["w"], torch.full((3,), 40.0))
    # A dangling `latest` falls back to the newest file present.
    (run.checkpoints_dir / "step_000000000040.pt").unlink()
    assert load_latest_checkpoint(run)[0] == 30
    (run.checkpoints_dir / "step_000000000030.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(UserError, match="cannot read checkpoint"):
        load_latest_checkpoint(run)


def test_metrics_csv_grows_header_and_resumes(tmp_path):
    run = RunDir.create("ppo", "m", root=tmp_path)
    with MetricsLogger(run) as log:
        log.log(1, loss=1.0)
        log.log(2, loss=0.5, reward=np.float32(3.0))
        log.log(3, reward=torch.tensor(4.0))
    header = run.metrics_csv.read_text().splitlines()[0]
    assert header == "step,wall_time,loss,reward"
    with MetricsLogger(RunDir.open(run.path), tensorboard=False) as log:
        log.log(4, loss=0.25)
    cols = read_metrics_csv(run.metrics_csv)
    np.testing.assert_array_equal(cols["step"], [1, 2, 3, 4])
    np.testing.assert_allclose(cols["loss"][[0, 1, 3]], [1.0, 0.5, 0.25])
    assert math.isnan(cols["loss"][2]) and math.isnan(cols["reward"][0])
    assert cols["reward"][2] == 4.0
    assert any(p.name.startswith("events.out.tfevents") for p in run.tb_dir.iterdir())
    with pytest.raises(TypeError, match="'loss'"), MetricsLogger(run, tensorboard=False) as log:
        log.log(5, loss="high")


def test_metrics_drop_torn_last_line_on_resume(tmp_path):
    run = RunDir.create("ppo", "t", root=tmp_path)
    with MetricsLogger(run, tensorboard=False) as log:
        log.log(1, loss=1.0)
    with open(run.metrics_csv, "a") as f:
        f.write("2,17")  # the process died mid-row
    with MetricsLogger(run, tensorboard=False) as log:
        log.log(3, loss=3.0)
    np.testing.assert_array_equal(read_metrics_csv(run.metrics_csv)["step"], [1, 3])


def test_plot_learning_curves_writes_png(tmp_path):
    run = RunDir.create("ppo", "p", root=tmp_path)
    with MetricsLogger(run, tensorboard=False) as log:
        for i in range(20):
            log.log(i, loss=1.0 / (i + 1), reward=float(i) if i % 2 else float("nan"))
    out = plot_learning_curves(run.metrics_csv, run.plots_dir / "curves.png", ["loss", "reward"])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 2000
    assert [p.name for p in run.plots_dir.iterdir()] == ["curves.png"]
    with pytest.raises(UserError, match="no column 'lossy'"):
        plot_learning_curves(run.metrics_csv, run.plots_dir / "x.png", ["lossy"])
