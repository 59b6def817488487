"""User mistakes end in one line on stderr and a nonzero exit, never a traceback."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

DEXRAY = str(Path(sys.executable).parent / "dexray")


def run(*args, timeout=120):
    return subprocess.run([DEXRAY, *args], capture_output=True, text=True, timeout=timeout)


def test_version():
    out = run("--version")
    assert out.returncode == 0 and out.stdout.startswith("dexray 0.")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["bench", "rollout", "--env", "nope/Nope-v0", "--seconds", "0.1"], "unknown env id 'nope/Nope-v0'"),
        (["pendubot", "train", "--set", "train.nope=1"], "unknown config key 'train.nope'"),
        (["pendubot", "train", "--set", "env.plant=moon"], "unknown plant 'moon'"),
        (["pendubot", "train", "--address", "127.0.0.1:1"], "127.0.0.1:1 is not reachable"),
        (["pendubot", "eval", "--policy", "/nonexistent/policy.npz"], "policy file not found"),
        (["pendubot", "hil", "--policy", "energy-lqr", "--plot", "x.png"], "--plot reads the recording"),
    ],
)
def test_user_mistakes_are_one_line(args, message):
    out = run(*args)
    assert out.returncode == 2, out.stderr
    lines = [line for line in out.stderr.strip().splitlines() if not line.startswith("[")]
    assert lines[-1].startswith("error: ") and message in lines[-1], out.stderr
    assert "Traceback" not in out.stderr


def test_policy_of_the_wrong_shape_is_refused(tmp_path):
    from dexray.learners.bundle import PolicyBundle

    wrong = PolicyBundle(
        layers=[(np.zeros((5, 8), np.float32), np.zeros(8, np.float32)), (np.zeros((8, 2)), np.zeros(2))],
        obs_names=["a", "b", "c", "d", "e"],
        action_names=["u"],
        action_low=np.array([-1.0]),
        action_high=np.array([1.0]),
    )
    path = wrong.save(tmp_path / "wrong.npz")
    out = run("pendubot", "eval", "--policy", str(path))
    assert out.returncode == 2 and "policy expects observation ['a', 'b', 'c', 'd', 'e']" in out.stderr
    assert "Traceback" not in out.stderr
