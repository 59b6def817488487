"""The scripted demonstrator completes cycles; RSI snapshots round-trip through a versioned file and
restore the world exactly enough to continue; files of another scene version are refused in one line."""

import json
import subprocess
import sys

import numpy as np
import pytest

from dexray.actors.envs.g1_demo import ScriptedDemonstrator
from dexray.actors.envs.g1_placepick import G1PlacePickEnv
from dexray.actors.envs.g1_rsi import _ARRAYS, DemoSet, capture, record_demos
from dexray.actors.envs.g1_task import N_STAGES
from dexray.cluster.errors import UserError


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    demos, stats = record_demos(1, seed=2, cycles_per_demo=1, snapshot_every=5)
    path = demos.save(tmp_path_factory.mktemp("demos") / "demos.npz")
    return demos, stats, path


def test_the_demonstrator_completes_a_full_cycle_from_a_fresh_start(recorded):
    demos, stats, _ = recorded
    assert stats["successes"] == 1 and stats["cycles"] >= 1
    assert 10.0 < stats["cycle_time_s"] < 25.0  # walk, pre-place, place, grasp, turn (paper: 20.2 s)
    stages = set(demos.arrays["task"][:, 0].astype(int))
    assert stages == set(range(N_STAGES))  # the snapshots cover every stage


def test_snapshots_round_trip_and_restore_the_world(recorded):
    demos, _, path = recorded
    loaded = DemoSet.load(path)
    assert len(loaded) == len(demos) and loaded.meta["scene_version"] == "g1-placepick-v1"
    for k in _ARRAYS:
        np.testing.assert_array_equal(loaded.arrays[k], demos.arrays[k])
    env = G1PlacePickEnv(rsi_path=str(path))
    i = len(demos) // 2
    env.reset(seed=0, options={"snapshot": i})
    snap = {k: v[i] for k, v in demos.arrays.items()}
    np.testing.assert_allclose(env.layout.heights, snap["tables"])
    np.testing.assert_array_equal(env.task.to_vector(), snap["task"])
    np.testing.assert_allclose(env.command, snap["command"])
    again = capture(env)
    np.testing.assert_allclose(again["physics"], snap["physics"], atol=1e-12)
    np.testing.assert_allclose(again["wbc"], snap["wbc"], atol=1e-12)
    stages = set()
    for s in range(12):
        env.reset(seed=s)
        stages.add(env.task.stage)
    assert len(stages) >= 2  # resets sample different snapshots
    env.close()


def test_a_restored_snapshot_continues_like_the_original():
    """Same actions after a restore give the same motion (RSI resumes mid-step, controller included)."""
    env = G1PlacePickEnv()
    env.reset(seed=3)
    demo = ScriptedDemonstrator()
    demo.reset(env)
    for _ in range(57):
        env.step(demo(env))
    snap = capture(env)
    snap["demo"] = np.array(0)
    actions, ref = [], []
    for _ in range(30):
        actions.append(demo(env))
        ref.append(env.step(actions[-1])[0])
    other = G1PlacePickEnv()
    other.reset(seed=9)
    DemoSet({k: snap[k][None] for k in _ARRAYS}, {}).restore(other, 0)
    other.prev_action = other.restored_action
    other._episode_start()
    for a in actions:
        got = other.step(a)[0]
    assert np.abs(got - ref[-1]).max() < 1e-3 and np.abs(other.data.qpos - env.data.qpos).max() < 1e-3


def test_another_scene_version_is_refused_in_one_line(recorded, tmp_path):
    demos, _, _ = recorded
    bad = DemoSet(demos.arrays, {**demos.meta, "scene_version": "g1-placepick-v0"})
    path = bad.save(tmp_path / "old.npz")
    with pytest.raises(UserError, match="recorded in scene version 'g1-placepick-v0'"):
        DemoSet.load(path)
    with pytest.raises(UserError, match="not found"):
        DemoSet.load(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(UserError, match="not a dexray G1 RSI demo file"):
        DemoSet.load(tmp_path / "junk.npz")
    short = DemoSet({**demos.arrays, "physics": demos.arrays["physics"][:, :-1]}, demos.meta)
    with pytest.raises(UserError, match="MuJoCo state of"):
        G1PlacePickEnv(rsi_path=str(short.save(tmp_path / "short.npz")))
    out = subprocess.run(
        [sys.executable, "-m", "dexray.cluster.g1_cli", "teacher", "train", "--demos", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = [ln for ln in out.stderr.strip().splitlines() if ln]
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert lines[-1].startswith("error: ") and "scene version" in lines[-1]
    assert json.loads(str(np.load(path)["meta"]))["format"] == "dexray-g1-rsi/1"
