"""dexray/Piano-v0: spaces, registration, reward bounds, the F1 metrics, vector ≡ single, rendering."""

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from dexray.actors.envs.piano import (
    PianoEnv,
    PianoVecEnv,
    ScriptedPianist,
    episode_metrics,
    obs_layout,
    prf,
)
from dexray.assets.piano.songs import get_song
from dexray.cluster.errors import UserError


def _play(env, policy):
    env.reset(seed=0)
    rewards, terms, done = [], [], False
    while not done:
        _, r, term, trunc, info = env.step(policy(env))
        rewards.append(r)
        terms.append(info["reward_terms"])
        done = term or trunc
    return np.array(rewards), terms, info


def test_spaces_and_observation_layout():
    env = PianoEnv(song="twinkle")
    assert env.action_space.shape == (30,) and np.allclose(env.action_space.high, 0.1)
    assert env.observation_space.shape == (1230,) and env.observation_space.dtype == np.float32
    lay = obs_layout(10)
    assert sum(s.stop - s.start for s in lay.values()) == 1230 and lay == env.obs_layout
    obs, _ = env.reset(seed=0)
    assert obs.shape == (1230,) and obs.dtype == np.float32
    song = get_song("twinkle")
    assert np.array_equal(obs[lay["goal"]].reshape(11, 88), song.goal()[:11])
    assert np.array_equal(obs[lay["fingers"]].reshape(11, 10), song.finger_keys()[:11] >= 0)
    assert not obs[lay["keys"]].any()
    obs, *_ = env.step(np.zeros(30))
    assert np.array_equal(obs[lay["goal"]].reshape(11, 88), song.goal()[1:12])
    short = PianoEnv(song="twinkle", lookahead=2)
    assert short.observation_space.shape == (30 + 30 + 4 + 88 + 3 * 88 + 3 * 10,)


def test_registered_and_made_through_gymnasium():
    env = gym.make("dexray/Piano-v0", song="hot_cross_buns")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (1230,)
    n = 0
    done = False
    while not done:
        _, _, term, trunc, info = env.step(env.action_space.sample())
        done, n = term or trunc, n + 1
    assert n == 160 and "metrics" in info


def test_rollout_worker_vector_env_same_step_autoreset():
    from dexray.actors.rollout import make_vector_env

    env = make_vector_env(
        "dexray.actors.envs.piano:dexray/Piano-v0", 2, seed=0, env_kwargs={"song": "twinkle"}
    )
    assert isinstance(env.unwrapped, PianoVecEnv)
    for _ in range(160):
        _, _, term, trunc, info = env.step(np.zeros((2, 30), np.float32))
    assert trunc.all() and not term.any()
    block = info["final_info"]["metrics"]
    assert block["_f1"].all() and block["length"].tolist() == [160, 160]
    assert info["final_obs"][0].shape == (1230,)


def test_reward_bounds_under_random_actions():
    env = PianoEnv(song="prelude")
    rng = np.random.default_rng(0)
    rewards, terms, info = _play(env, lambda e: rng.uniform(-0.1, 0.1, 30))
    assert len(rewards) == 330
    assert rewards.min() >= -1.0 and rewards.max() <= 2.0
    for t in terms:
        assert 0.0 <= t["key_press"] <= 1.0 and 0.0 <= t["fingering"] <= 1.0 and -1.0 <= t["energy"] <= 0.0
    assert info["metrics"]["length"] == 330


def test_f1_of_a_scripted_perfect_press_and_of_no_press():
    env = PianoEnv(song="hot_cross_buns")
    pianist = ScriptedPianist(env.scene, env.song)
    rewards, terms, info = _play(env, pianist)
    m = info["metrics"]
    assert m["f1"] >= 0.95 and m["precision"] >= 0.95 and m["recall"] >= 0.95
    assert m["f1_left"] >= 0.95 and m["f1_right"] >= 0.95
    assert m == pytest.approx({**m, **episode_metrics(env.activation_history, env.goal)})
    played = rewards.mean()
    # no press: the fingers hover, nothing sounds — precision 1 (zero_division=1), recall 0, F1 0
    rewards, terms, info = _play(env, lambda e: np.zeros(30))
    m = info["metrics"]
    assert (m["f1"], m["precision"], m["recall"]) == (0.0, 1.0, 0.0)
    assert (m["f1_left"], m["f1_right"]) == (0.0, 0.0)
    assert not env.activation_history.any()
    assert played > rewards.mean() + 0.5  # playing the score is rewarded
    # silence earns the 0.3 for no wrong key (plus the gaussian's far tail on the keys to press)
    assert np.allclose([t["key_press"] for t in terms], 0.3, atol=1e-3)


def test_metric_definitions():
    goal = np.zeros((4, 88), bool)
    goal[1, 60] = goal[2, 20] = True
    assert episode_metrics(goal, goal)["f1"] == 1.0
    pressed = goal.copy()
    pressed[3, 61] = True  # one wrong key on the right half
    m = episode_metrics(pressed, goal)
    assert m["precision"] == pytest.approx(2 / 3) and m["recall"] == 1.0 and m["f1"] == pytest.approx(0.8)
    assert m["f1_left"] == 1.0 and m["precision_right"] == 0.5
    assert prf(0, 0, 0) == (1.0, 1.0, 1.0)  # nothing to play and nothing played


def test_note_events_in_info():
    env = PianoEnv(song="twinkle")
    pianist = ScriptedPianist(env.scene, env.song)
    env.reset(seed=0)
    ons = []
    for _ in range(8):
        _, _, _, _, info = env.step(pianist(env))
        ons.append(info["note_on"])
    assert sorted(ons[5]) == [48, 72]  # C3 and C5 sound at the first note frame
    assert all(not o for o in ons[:5])


def test_vector_env_matches_single_env():
    rng = np.random.default_rng(1)
    actions = rng.uniform(-0.1, 0.1, (40, 2, 30))
    vec = PianoVecEnv(2, song="twinkle")
    ov, _ = vec.reset(seed=3)
    singles = [PianoEnv(song="twinkle") for _ in range(2)]
    os_ = [e.reset(seed=3 + i)[0] for i, e in enumerate(singles)]
    assert np.array_equal(ov, np.stack(os_))
    for a in actions:
        ov, rv, *_ = vec.step(a)
        for i, e in enumerate(singles):
            o, r, *_ = e.step(a[i])
            assert np.array_equal(o, ov[i]) and r == pytest.approx(rv[i])


def test_bad_options_are_user_errors():
    with pytest.raises(UserError, match="unknown song"):
        PianoEnv(song="no_such_song")
    with pytest.raises(UserError, match="unknown Piano-v0 option"):
        PianoEnv(song="twinkle", bogus=1)
    with pytest.raises(UserError, match="key_shaping"):
        PianoEnv(song="twinkle", key_shaping="cubic")
    with pytest.raises(UserError, match="unknown scene parameter"):
        PianoEnv(song="twinkle", scene_params={"gravity": 0})


def test_binary_key_shaping_and_wrong_press_termination():
    env = PianoEnv(song="twinkle", key_shaping="binary", wrong_press_termination=True)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    ended = False
    for _ in range(160):
        _, _, term, trunc, info = env.step(rng.uniform(-0.1, 0.1, 30) + np.tile([0, 0.1, 0], 10))
        if term:
            ended = True
            break
    assert ended and info["metrics"]["false_positive_rate"] > 0


RENDER_SCRIPT = """
import sys
import numpy as np
from PIL import Image
from dexray.actors.envs.piano import PianoEnv, ScriptedPianist
env = PianoEnv(song="prelude", render_mode="rgb_array", width=480, height=270)
env.reset(seed=0)
pianist = ScriptedPianist(env.scene, env.song)
for _ in range(13):
    env.step(pianist(env))
frame = env.render()
Image.fromarray(frame).save(sys.argv[1])
green = ((frame[..., 1] > 150) & (frame[..., 0] < 80) & (frame[..., 2] < 80)).sum()
print(frame.shape, float(frame.std()), int(green))
"""


def test_render_piano_and_hands_offscreen_png(tmp_path):
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
    out = tmp_path / "piano.png"
    proc = subprocess.run(
        [sys.executable, "-c", RENDER_SCRIPT, str(out)], env=env, capture_output=True, text=True, timeout=180
    )
    if proc.returncode != 0 and ("EGL" in proc.stderr or "OpenGL" in proc.stderr):
        pytest.skip(f"no EGL on this machine: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    shape, std, green = proc.stdout.strip().rsplit(" ", 2)
    assert shape == "(270, 480, 3)" and float(std) > 20
    assert int(green) > 50  # correctly pressed keys are drawn green
    assert out.stat().st_size > 10_000
