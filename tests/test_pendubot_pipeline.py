"""`dexray pendubot train` end to end on the embedded cluster: run dir, checkpoints, --resume, export."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from dexray.cluster.metrics import read_metrics_csv
from dexray.learners.bundle import PolicyBundle

DEXRAY = str(Path(sys.executable).parent / "dexray")
SMALL = [
    "--set", "train.total_env_steps=2400",
    "--set", "train.warmup_env_steps=800",
    "--set", "train.eval_every_steps=1600",
    "--set", "train.num_workers=2",
    "--set", "train.envs_per_worker=4",
    "--set", "train.tqc.actor_hidden=[32,32]",
    "--set", "train.tqc.critic_hidden=[32,32]",
]  # fmt: skip


def dexray(*args, timeout=300):
    out = subprocess.run([DEXRAY, *args], capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    return out.stdout


def test_train_resume_export(tmp_path):
    export = tmp_path / "exported.npz"
    dexray("pendubot", "train", "--run-root", str(tmp_path), *SMALL, "--export", str(export))
    (run,) = (tmp_path / "pendubot").iterdir()
    assert (run / "config.yaml").is_file() and (run / "report.md").is_file()
    assert (run / "plots" / "learning_curves.png").stat().st_size > 10_000
    assert (run / "plots" / "eval_traces.png").stat().st_size > 10_000
    assert (run / "checkpoints" / "latest").is_file()
    metrics = read_metrics_csv(run / "metrics.csv")
    assert metrics["env_steps"][-1] >= 2400 and np.isfinite(metrics["eval/hold_error_rad"]).any()

    bundle = PolicyBundle.load(export)
    assert bundle.meta["plant"] == "accel" and "pendubot train" in bundle.meta["command"]
    assert [w.shape for w, _ in bundle.layers] == [(7, 32), (32, 32), (32, 2)]

    # --resume continues from the checkpoint's env steps up to the new total, in the same run directory
    dexray("pendubot", "train", "--resume", str(run), "--set", "train.total_env_steps=4000")
    resumed = read_metrics_csv(run / "metrics.csv")
    steps = resumed["env_steps"]
    assert steps[-1] >= 4000 and np.all(np.diff(steps) > 0)
    assert len(list((tmp_path / "pendubot").iterdir())) == 1

    # --init-from starts a new run from those networks with an empty replay and a fresh step count
    fresh = tmp_path / "fresh"
    dexray(
        "pendubot", "train", "--run-root", str(fresh), "--init-from", str(run), *SMALL,
        "--set", "train.total_env_steps=1600", "--set", "env.theta1_weight=3",
    )  # fmt: skip
    (tuned,) = (fresh / "pendubot").iterdir()
    tuned_steps = read_metrics_csv(tuned / "metrics.csv")["train/updates"]
    assert tuned_steps[-1] > resumed["train/updates"][-1]  # the update count carried over with the networks
    assert read_metrics_csv(tuned / "metrics.csv")["env_steps"][-1] < 4000


def test_score_baseline_quick(tmp_path):
    out = tmp_path / "score.json"
    table = dexray("pendubot", "score", "--controller", "energy-lqr", "--quick", "--json", str(out))
    assert "**dexray energy+LQR**" in table and "Quick battery" in table
    result = json.loads(out.read_text())
    assert result["mode"] == "quick" and result["sim"]["success"]
    assert 0.3 < result["sim"]["score_v2"] < 1.0 and 0.5 < result["robustness"]["score_v2"] <= 1.0


def test_score_exports_a_deployment_of_the_same_weights(tmp_path):
    """--control-hz / --velocity-filter / the LQR hold are scored and saved, the weights unchanged; bad
    values: one line."""
    shipped = Path(__file__).resolve().parents[1] / "assets" / "policies" / "pendubot_c1_tqc.npz"
    out = tmp_path / "deployed.npz"
    dexray("pendubot", "score", "--controller", str(shipped), "--quick", "--control-hz", "100",
           "--velocity-filter", "1.0", "--export", str(out))  # fmt: skip
    before, after = PolicyBundle.load(shipped), PolicyBundle.load(out)
    assert after.meta["control_hz"] == 100 and after.meta["velocity_filter_alpha"] == 1.0
    assert (
        after.meta["trained_hz"] == 100
        and json.loads(after.meta["leaderboard"])["robustness"]["mode"] == "quick"
    )
    # the hold is redesigned for the new rate: same R and gate, the 10 ms discretisation's gains
    held, moved = before.meta["lqr_hold"], after.meta["lqr_hold"]
    assert (moved["r"], moved["rho_in"]) == (held["r"], held["rho_in"]) and moved["K"] != held["K"]
    for (w0, b0), (w1, b1) in zip(before.layers, after.layers, strict=True):
        np.testing.assert_array_equal(w0, w1)
        np.testing.assert_array_equal(b0, b1)
    bare = tmp_path / "bare.npz"
    dexray(
        "pendubot", "score", "--controller", str(shipped), "--quick", "--lqr-gate", "0", "--export", str(bare)
    )
    assert "lqr_hold" not in PolicyBundle.load(bare).meta
    for bad in (["--control-hz", "300"], ["--velocity-filter", "0"], ["--lqr-r", "100"],
                ["--lqr-r", "-1", "--lqr-gate", "150"]):  # fmt: skip
        run = subprocess.run(
            [DEXRAY, "pendubot", "score", "--controller", str(shipped), "--quick", *bad],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert run.returncode == 2 and len(run.stderr.strip().splitlines()) == 1, run.stderr
