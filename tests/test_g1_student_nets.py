"""The G1 vision student's networks (learners/student_nets.py) and the shipped self-supervised encoder."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from dexray.actors.envs.g1_files import read_npz, write_npz
from dexray.actors.envs.g1_obs import ACTION_DIM, PROPRIO_DIM
from dexray.cluster.errors import UserError
from dexray.learners.student_nets import (
    STUDENT_FORMAT,
    ConvEncoder,
    StudentNetConfig,
    StudentPolicy,
    load_encoder,
    load_student,
    save_encoder,
    save_student,
)

SHIPPED = Path(__file__).resolve().parents[1] / "assets" / "policies" / "g1_encoder_ssl.npz"
S = 32  # a small frame keeps these tests fast; the architecture is the same at 64
VARIANTS = [(e, h) for e in ("cnn", "pretrained") for h in ("mlp", "stack", "lstm")]


@pytest.fixture(scope="module")
def encoder_file(tmp_path_factory):
    torch.manual_seed(1)
    path = tmp_path_factory.mktemp("enc") / "enc.npz"
    save_encoder(path, ConvEncoder(S, [8, 16, 16], 24), {"command": "test"})
    return path


def make(encoder, history, encoder_file, k=3, **kw):
    torch.manual_seed(0)
    cfg = StudentNetConfig(
        encoder=encoder,
        encoder_path=str(encoder_file) if encoder == "pretrained" else None,
        history=history,
        history_len=k,
        image_size=S,
        channels=[8, 16, 16],
        feature_dim=16,
        hidden=[32],
        lstm_hidden=24,
        **kw,
    )
    return StudentPolicy(cfg)


def batch(b=2, t=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    rgb = torch.randint(0, 256, (b, t, S, S, 3), generator=g, dtype=torch.uint8)
    return rgb, torch.randn(b, t, PROPRIO_DIM, generator=g)


@pytest.mark.parametrize("encoder,history", VARIANTS)
def test_shapes_and_action_range(encoder, history, encoder_file):
    pol = make(encoder, history, encoder_file)
    rgb, pro = batch()
    act, state = pol(rgb, pro)
    assert act.shape == (2, 6, ACTION_DIM) and act.abs().max() <= 1.0
    step_act, _ = pol.step(rgb[:, 0], pro[:, 0], pol.initial_state(2))
    assert step_act.shape == (2, ACTION_DIM)
    if encoder == "pretrained":  # the file's architecture replaces the config's
        assert pol.cfg.feature_dim == 24 and pol.encoder.channels == [8, 16, 16]


@pytest.mark.parametrize("history", ["mlp", "stack", "lstm"])
def test_causal_over_time(history, encoder_file):
    pol = make("cnn", history, encoder_file)
    rgb, pro = batch()
    with torch.no_grad():
        base, _ = pol(rgb, pro)
        rgb2, pro2 = rgb.clone(), pro.clone()
        rgb2[:, 3], pro2[:, 3] = 255 - rgb2[:, 3], pro2[:, 3] + 1.0
        changed, _ = pol(rgb2, pro2)
    assert torch.equal(base[:, :3], changed[:, :3])  # the past does not see the future
    assert (base[:, 3] - changed[:, 3]).abs().max() > 1e-4  # the present does see the present
    if history == "mlp":
        assert torch.equal(base[:, 4:], changed[:, 4:])
    if history == "stack":  # the window K = 3 sees step 3 from steps 3–5 only
        assert (base[:, 5] - changed[:, 5]).abs().max() > 1e-4


@pytest.mark.parametrize("history", ["mlp", "stack", "lstm"])
def test_step_by_step_equals_forward(history, encoder_file):
    pol = make("cnn", history, encoder_file)
    rgb, pro = batch(t=7)
    with torch.no_grad():
        full, _ = pol(rgb, pro)
        first, state = pol(rgb[:, :4], pro[:, :4])
        rest, _ = pol(rgb[:, 4:], pro[:, 4:], state)
    state, steps = pol.initial_state(2), []
    for t in range(7):
        a, state = pol.step(rgb[:, t].numpy(), pro[:, t].numpy(), state)
        steps.append(a)
    assert torch.allclose(torch.stack(steps, 1), full, atol=1e-5)
    assert torch.allclose(torch.cat([first, rest], 1), full, atol=1e-5)


@pytest.mark.parametrize("history", ["stack", "lstm"])
def test_reset_state_restarts_only_the_done_elements(history, encoder_file):
    pol = make("cnn", history, encoder_file)
    rgb, pro = batch(t=4)
    state = pol.initial_state(2)
    for t in range(3):
        _, state = pol.step(rgb[:, t], pro[:, t], state)
    state = pol.reset_state(state, np.array([True, False]))
    a, _ = pol.step(rgb[:, 3], pro[:, 3], state)
    fresh, _ = pol.step(rgb[:1, 3], pro[:1, 3], pol.initial_state(1))
    carried, _ = pol(rgb[1:], pro[1:])
    assert torch.allclose(a[0], fresh[0], atol=1e-6) and torch.allclose(a[1], carried[0, 3], atol=1e-5)


def test_frozen_pretrained_encoder_gets_no_gradient(encoder_file):
    rgb, pro = batch()
    for freeze in (True, False):
        pol = make("pretrained", "stack", encoder_file, freeze_encoder=freeze)
        pol(rgb, pro)[0].square().mean().backward()
        grads = [p.grad for p in pol.encoder.parameters()]
        assert all(g is None for g in grads) if freeze else all(g is not None for g in grads)
        assert pol.head[0].weight.grad is not None


@pytest.mark.parametrize("encoder,history", [("cnn", "lstm"), ("pretrained", "stack")])
def test_save_load_round_trip(encoder, history, encoder_file, tmp_path):
    pol = make(encoder, history, encoder_file, freeze_encoder=True).eval()
    path = save_student(tmp_path / "student.npz", pol, {"command": "dexray g1 student train --x"})
    loaded = load_student(path, image_size=S)  # needs no encoder file: the weights are in the student
    rgb, pro = batch()
    with torch.no_grad():
        assert torch.equal(pol(rgb, pro)[0], loaded(rgb, pro)[0])
    assert loaded.meta["command"] == "dexray g1 student train --x" and loaded.cfg == pol.cfg
    assert loaded.meta["format"] == STUDENT_FORMAT and loaded.meta["image_size"] == S


def test_files_of_another_layout_or_size_fail_in_one_line(encoder_file, tmp_path):
    path = save_student(tmp_path / "student.npz", make("cnn", "mlp", encoder_file))
    meta, arrays = read_npz(path, "student", STUDENT_FORMAT)
    cases = {
        "layout": {**meta, "obs_layout": "dexray-g1-placepick-obs-v0"},
        "proprio": {**meta, "proprio_dim": PROPRIO_DIM + 1},
        "actions": {**meta, "action_dim": ACTION_DIM - 2},
        "format": {**meta, "format": "dexray-g1-teacher/1"},
    }
    for name, bad in cases.items():
        write_npz(tmp_path / f"{name}.npz", bad, arrays)
        with pytest.raises(UserError) as err:
            load_student(tmp_path / f"{name}.npz")
        assert "\n" not in str(err.value)
    with pytest.raises(UserError, match="64px"):
        load_student(path, image_size=64)
    with pytest.raises(UserError, match="not found"):
        load_student(tmp_path / "missing.npz")
    with pytest.raises(UserError, match="RGB frames"):
        load_student(path)(torch.zeros(1, 2, 64, 64, 3, dtype=torch.uint8), torch.zeros(1, 2, PROPRIO_DIM))
    with pytest.raises(UserError, match="encodes 32px"):
        load_encoder(encoder_file, image_size=64)


def test_torch_image_augment_matches_g1_visual_dr():
    """The training batches' augmentation is g1_visual_dr.augment's (noise off: equal up to rounding)."""
    from dexray.actors.envs.g1_visual_dr import VisualDRConfig, augment, sample_image_params
    from dexray.learners.encoder_pretrain import augment_torch

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (16, 24, 24, 3), dtype=np.uint8)
    params = sample_image_params(rng, VisualDRConfig.full(), 16)
    params["noise"][:] = 0.0
    ref = augment(frames, params, rng).astype(int)
    mine = augment_torch(torch.as_tensor(frames), params, torch.Generator()).numpy().astype(int)
    assert np.abs(ref - mine).max() <= 1 and (ref != mine).mean() < 1e-3
    assert np.abs(ref - frames).mean() > 5  # the augmentation did change the frames


# Two looks of one state vs different states, through the shipped encoder and its random initialisation
INVARIANCE_SCRIPT = """
import json, sys
import numpy as np, torch
from dexray.actors.envs.g1_demo import ScriptedDemonstrator
from dexray.actors.envs.g1_placepick import G1PlacePickEnv
from dexray.learners.encoder_pretrain import LookRenderer, encode, image_augment, look_invariance
from dexray.learners.student_nets import ConvEncoder, load_encoder
torch.set_num_threads(1)
enc, meta = load_encoder(sys.argv[1], image_size=64)
env = G1PlacePickEnv(obs_mode="dict")
looks, rng, gen = LookRenderer(env.model, 64), np.random.default_rng(7), torch.Generator().manual_seed(7)
views = []
for seed in (5000, 5001):  # episodes the encoder was not trained on (training used seeds 0-19)
    env.reset(seed=seed)
    demo = ScriptedDemonstrator()
    demo.reset(env)
    for t in range(120):
        if t % 8 == 0:
            views.append(looks.render(env.data, rng, looks=2))
        env.step(demo(env))
views = np.asarray(views)
a, b = (image_augment(views[:, i], rng, gen).numpy() for i in (0, 1))
arch = meta["arch"]
torch.manual_seed(0)
rand = ConvEncoder(arch["image_size"], arch["channels"], arch["feature_dim"]).eval()
out = {name: look_invariance(encode(e, a), encode(e, b)) for name, e in (("shipped", enc), ("random", rand))}
print(json.dumps(out))
"""


def test_shipped_encoder_puts_two_looks_of_a_state_closer_than_other_states():
    """Mean cosine distance between two randomised looks (g1_visual_dr, full) of one state over that
    between different states, for 30 states of two unseen episodes. Measured at shipping: 0.33
    (shipped) vs 0.90 (random init); the test asks for under 0.5 and under half the random one's."""
    assert SHIPPED.is_file(), "assets/policies/g1_encoder_ssl.npz is missing"
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl", OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, "-c", INVARIANCE_SCRIPT, str(SHIPPED)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if proc.returncode != 0 and ("EGL" in proc.stderr or "OpenGL" in proc.stderr):
        pytest.skip(f"no EGL on this machine: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    shipped, random = res["shipped"]["ratio"], res["random"]["ratio"]
    assert shipped < 0.5 and shipped < 0.5 * random, res


def test_pretrain_encoder_cli_refuses_bad_sizes_in_one_line(tmp_path):
    dexray = str(Path(sys.executable).parent / "dexray")
    out = subprocess.run(
        [dexray, "g1", "student", "pretrain-encoder", "--out", str(tmp_path / "e.npz"), "--frames", "5"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2 and out.stderr.strip().splitlines()[-1].startswith("error: --frames")
    assert "Traceback" not in out.stderr and not (tmp_path / "e.npz").exists()
