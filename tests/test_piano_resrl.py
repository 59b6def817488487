"""Stage 2 pieces: guided noise, the MIDI-only reward, the bounded residual, the compact observation."""

import numpy as np
import pytest

from dexray.actors.hardware.piano_rig import RigView
from dexray.assets.piano.keyboard import KeyboardLayout, parse_note
from dexray.assets.piano.scene import build_scene
from dexray.assets.piano.songs import get_song
from dexray.learners.piano_residual import (
    PLAYING_FINGERS,
    ResidualConfig,
    ResidualController,
    ResidualObservation,
    episode_directions,
    guided_noise,
    key_reward,
    numpy_actor,
    obs_dim,
    residual_joints,
)


def test_guided_noise_sets_lateral_signs_only_and_keeps_magnitudes():
    rng = np.random.default_rng(0)
    eps = rng.normal(size=18)
    direction = np.zeros(10)
    direction[PLAYING_FINGERS] = [1, -1, 0, 1, 1, -1]
    out, used = guided_noise(eps, direction, 1.0, rng)
    lat = np.arange(6) * 3
    assert used and np.abs(out) == pytest.approx(np.abs(eps))  # ‖ε̂‖ = ‖ε‖: only signs change
    expect = np.where(direction[PLAYING_FINGERS] != 0, np.sign(direction[PLAYING_FINGERS]), np.sign(eps[lat]))
    assert np.sign(out[lat]).tolist() == expect.tolist()
    flex = np.setdiff1d(np.arange(18), lat)
    assert np.array_equal(out[flex], eps[flex])
    same, used = guided_noise(eps, direction, 0.0, rng)
    assert not used and np.array_equal(same, eps)
    # with probability 0.5 about half the draws are guided
    hits = sum(guided_noise(eps, direction, 0.5, rng)[1] for _ in range(2000))
    assert 900 < hits < 1100


def test_key_reward_from_the_key_state_alone():
    goal = np.zeros(88, bool)
    goal[[40, 44]] = True
    keys = np.zeros(88, bool)
    assert key_reward(keys, goal) == pytest.approx(0.3)  # nothing pressed: no wrong key
    keys[40] = True
    assert key_reward(keys, goal) == pytest.approx(0.35 + 0.3)
    keys[44] = True
    assert key_reward(keys, goal) == pytest.approx(1.0)
    keys[45] = True
    assert key_reward(keys, goal) == pytest.approx(0.7)  # a wrong key costs the 0.3


def test_residual_controller_is_bounded_around_the_base():
    scene = build_scene()
    song = get_song("twinkle")
    cfg = ResidualConfig()
    base = np.tile(scene.finger_nominal, (song.horizon, 1))
    ctrl = ResidualController(
        base, scene.finger_nominal, scene.finger_range, cfg, actor=lambda o: np.ones(18), sigma=5.0, seed=0
    )
    view = RigView(0, scene.finger_nominal.copy(), np.zeros(30), np.zeros(4), np.zeros(88, bool))
    ctrl.reset(song, view)
    assert ctrl._o.shape == (obs_dim(cfg),)
    fingers, b = ctrl.act(view)
    delta = fingers - base[0]
    j = residual_joints()
    assert np.all(np.abs(delta[j]) <= np.tile(cfg.bound, 6) + 1e-9)
    assert not np.any(delta[np.setdiff1d(np.arange(30), j)])  # thumb and pinky never move
    assert np.array_equal(b, base[0])
    nxt = RigView(1, fingers, np.zeros(30), np.zeros(4), np.zeros(88, bool))
    ctrl.observe(view, nxt)
    o, a, r, o2, d = ctrl.transitions()
    assert o.shape == (1, obs_dim(cfg)) and a.shape == (1, 18) and np.all(np.abs(a) <= 1)
    assert r[0] == pytest.approx(0.3) and not d.any()


def test_observation_marks_the_keys_around_each_fingers_target():
    scene = build_scene()
    song = get_song("twinkle")
    cfg = ResidualConfig()
    base = np.tile(scene.finger_nominal, (song.horizon, 1))
    obs = ResidualObservation(song, base, scene.finger_nominal, cfg)
    fk = song.finger_keys()
    t = int(np.flatnonzero(fk[:, 1] >= 0)[0])  # right index's first note
    key = fk[t, 1]
    keys = np.zeros(88, bool)
    keys[key + 1] = True  # the key just above it sounds
    o = obs(t, RigView(t, scene.finger_nominal, np.zeros(30), np.zeros(4), keys))
    around = o[36 + 24 : 36 + 24 + 30].reshape(6, 5)
    assert around[0].tolist() == [0, 0, 0, 1, 0]
    assert o[-1] == pytest.approx(t / song.horizon)


def test_episode_directions_and_numpy_actor():
    song = get_song("twinkle")
    lay = KeyboardLayout()
    fk = song.finger_keys()
    pressed = np.zeros((song.horizon, 88), bool)
    for t in range(song.horizon):
        for f in np.flatnonzero(fk[t] >= 0):
            pressed[t, fk[t, f] + 2] = True  # always a whole tone too high
    d = episode_directions(pressed, song, lay.key_y)
    playing = fk[:, 1] >= 0
    assert set(np.unique(d[playing, 1])) <= {0.0, 1.0} and (d[playing, 1] == 1.0).mean() > 0.7
    import torch

    from dexray.learners.networks import DeterministicActor

    net = DeterministicActor(7, 3, [16, 16])
    w = {k: v.detach().numpy() for k, v in net.state_dict().items()}
    x = np.random.default_rng(0).normal(size=(5, 7)).astype(np.float32)
    assert numpy_actor(w)(x) == pytest.approx(net(torch.as_tensor(x))[0].detach().numpy(), abs=1e-5)
    assert parse_note("C5") == 51
