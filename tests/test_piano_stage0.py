"""Stage 0: the env options it trains with, `piano train` end to end (run dir, τ_sim, --resume), bad input."""

import subprocess
import sys

import numpy as np
import pytest

from dexray.actors.envs.piano import PianoEnv, PianoVecEnv, ScriptedPianist
from dexray.cluster.metrics import read_metrics_csv

# the piano app as `dexray piano` runs it: user mistakes are one line on stderr and exit status 2
RUNNER = """
import sys
from dexray.cluster.errors import UserError
from dexray.cluster.piano_cli import app
try:
    app(sys.argv[1:], standalone_mode=True)
except UserError as exc:
    print(f"error: {exc}", file=sys.stderr)
    sys.exit(2)
"""

TINY = [
    "--set", "train.num_workers=1",
    "--set", "train.envs_per_worker=4",
    "--set", "train.steps_per_iteration=40",
    "--set", "train.iterations=3",
    "--set", "train.ppo.hidden=[32,32]",
    "--set", "eval_every=1",
    "--set", "checkpoint_every=2",
]  # fmt: skip


def piano(*args, timeout=300):
    return subprocess.run(
        [sys.executable, "-c", RUNNER, *args], capture_output=True, text=True, timeout=timeout
    )


def test_reduced_action_space_and_staggered_starts():
    env = PianoEnv(song="twinkle", action_fingers="index,middle,ring")
    assert env.action_space.shape == (18,)
    env.reset(seed=0)
    q0 = env.data.qpos[env.scene.finger_qpos].copy()
    rng = np.random.default_rng(0)
    for _ in range(10):
        env.step(rng.uniform(-0.1, 0.1, 18))
    q = env.data.qpos[env.scene.finger_qpos]
    still = [3 * f + j for f in (0, 4, 5, 9) for j in range(3)]  # thumbs and little fingers
    assert np.abs(q[still] - q0[still]).max() < 0.02 and np.abs(q - q0).max() > 0.05
    # the scripted pianist still plays through the reduced interface (it never uses thumb or pinky)
    env.reset(seed=0)
    p = ScriptedPianist(env.scene, env.song)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(p(env))
        done = term or trunc
    assert info["metrics"]["f1"] > 0.95
    vec = PianoVecEnv(4, song="twinkle", stagger_start=True)
    vec.reset(seed=0)
    assert vec._batch.t.tolist() == [0, 40, 80, 120]
    with pytest.raises(Exception, match="action_fingers"):
        PianoEnv(song="twinkle", action_fingers="index,toe")


def test_train_writes_the_open_loop_trajectory_and_resumes(tmp_path):
    out = piano("train", "--song", "hot_cross_buns", "--run-root", str(tmp_path), *TINY)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    (run,) = (tmp_path / "piano").iterdir()
    for f in (
        "config.yaml",
        "report.md",
        "stage0/trajectory_sim.npz",
        "stage0/policy_best.pt",
        "checkpoints/latest",
    ):
        assert (run / f).is_file(), f
    assert (run / "plots" / "learning_curves.png").stat().st_size > 5_000
    assert "eta" in out.stdout or "elapsed" in out.stdout  # the progress line
    with np.load(run / "stage0" / "trajectory_sim.npz") as z:
        fingers, pressed, f1 = z["fingers"], z["pressed"], float(z["f1"])
    assert fingers.shape == (160, 30) and pressed.shape == (160, 88)
    m = read_metrics_csv(run / "metrics.csv")
    assert np.nanmax(m["eval/best_f1"]) == pytest.approx(f1)  # the kept rollout is the best one evaluated
    steps = m["step"][np.isfinite(m["eval/f1"])]
    assert len(steps) == 3 and steps[-1] == 3 * 4 * 40

    # the kept rollout is the deterministic policy's: replaying its policy in sim gives the same F1
    from dexray.cluster.piano import deterministic_rollout, load_sim_policy

    act, env_kwargs, meta = load_sim_policy(run / "stage0" / "policy_best.pt")
    again = deterministic_rollout(act, PianoEnv(**env_kwargs))
    assert again["f1"] == pytest.approx(f1) and np.allclose(again["fingers"], fingers)
    assert meta["song"] == "hot_cross_buns"

    out = piano("train", "--resume", str(run), "--set", "train.iterations=5")
    assert out.returncode == 0, out.stderr[-3000:]
    m = read_metrics_csv(run / "metrics.csv")
    steps = m["step"][np.isfinite(m["eval/f1"])]
    assert steps[-1] == 5 * 4 * 40 and np.all(np.diff(steps) > 0)
    assert len(list((tmp_path / "piano").iterdir())) == 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["train", "--song", "no_such_song"], "unknown song 'no_such_song'"),
        (["train", "--song", "/nonexistent/x.mid"], "no such MIDI file"),
        (["train", "--set", "env.nope=1"], "unknown config key 'env.nope'"),
        (["refine", "--run", "/nonexistent/run"], "run directory not found"),
        (["eval", "--run", "/nonexistent/run"], "run directory not found"),
    ],
)
def test_user_mistakes_are_one_line(args, message):
    out = piano(*args, timeout=120)
    assert out.returncode == 2, out.stdout + out.stderr
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("error: ") and message in last, out.stderr
    assert "Traceback" not in out.stderr


def test_a_file_that_is_not_midi(tmp_path):
    bad = tmp_path / "song.mid"
    bad.write_bytes(b"this is not a MIDI file at all")
    out = piano("train", "--song", str(bad), timeout=120)
    assert out.returncode == 2 and "not a MIDI file" in out.stderr.strip().splitlines()[-1]


@pytest.mark.slow
def test_ppo_reaches_a_useful_f1_on_twinkle(tmp_path):
    """The defaults on 2 rollout workers: measured best deterministic F1 0.47 at 33k and 0.55 at 84k env
    steps (0.68 at 179k); 60 iterations are 61k env steps, about 3–6 minutes on two cores."""
    out = piano(
        "train",
        "--song",
        "twinkle",
        "--run-root",
        str(tmp_path),
        "--set",
        "train.iterations=60",
        timeout=1800,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    (run,) = (tmp_path / "piano").iterdir()
    with np.load(run / "stage0" / "trajectory_sim.npz") as z:
        assert float(z["f1"]) >= 0.4


def test_train_on_a_users_midi_file(tmp_path):
    from test_piano_songs import _write_midi

    rh = [(72, 0, 1), (74, 1, 1), (76, 2, 2)]  # C5 D5 E5, in beats at 120 bpm
    lh = [(48, 0, 4)]  # C3
    midi = _write_midi(tmp_path / "tune.mid", [rh, lh])
    tiny = [a.replace("iterations=3", "iterations=1") for a in TINY]
    out = piano("train", "--song", str(midi), "--run-root", str(tmp_path / "runs"), *tiny)
    assert out.returncode == 0, out.stderr[-3000:]
    (run,) = (tmp_path / "runs" / "piano").iterdir()
    assert run.name.endswith("-tune")
    with np.load(run / "stage0" / "trajectory_sim.npz") as z:
        assert z["fingers"].shape == (5 + 20 + 5, 30)  # lead-in, 2 s of music, tail
