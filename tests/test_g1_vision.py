"""The student's vision env and its visual randomisation (actors.envs.g1_vision, g1_visual_dr).

Model-side randomisation and the image augmentation are checked in process (no GL needed); everything
that renders runs once in a subprocess with MUJOCO_GL=egl (the backend is fixed when MuJoCo is first
imported, as in test_g1_render) and reports numbers the tests below assert on.
"""

import json
import os
import subprocess
import sys
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from dexray.actors.envs.g1_vision import VisionConfig
from dexray.actors.envs.g1_visual_dr import (
    VisualDRConfig,
    VisualRandomizer,
    augment,
    sample_image_params,
    temperature_tint,
)
from dexray.assets.g1.scene import SceneConfig, build_scene
from dexray.cluster.errors import UserError

RENDER_SCRIPT = r"""
import json
import numpy as np
from dexray.actors.envs.g1_placepick import G1PlacePickEnv
from dexray.actors.envs.g1_vision import G1VisionEnv, teacher_obs
from dexray.actors.envs.g1_visual_dr import VisualDRConfig
from dexray.assets.g1.render import FrameRenderer
import gymnasium as gym
import dexray.actors.envs  # registers

out = {}
OFF = VisualDRConfig.off()
def mad(a, b):
    return float(np.abs(a.astype(float) - b.astype(float)).mean())
def run(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    seq = [obs]
    for a in actions:
        seq.append(env.step(a)[0])
    return seq

move = [np.full(31, 0.8, np.float32)] + [np.zeros(31, np.float32)] * 3
env = gym.make("dexray/G1PlacePickVision-v0", vision={"image_size": 48}).unwrapped
obs, _ = env.reset(seed=3)
out["keys"] = sorted(obs)
out["rgb"] = [list(obs["rgb"].shape), str(obs["rgb"].dtype)]
out["proprio"] = [list(obs["proprio"].shape), str(obs["proprio"].dtype)]
out["privileged"] = [list(obs["privileged"].shape), str(obs["privileged"].dtype)]
out["in_space"] = bool(env.observation_space.contains(obs))
batch = {k: np.stack([obs[k]] * 2) for k in obs}
out["teacher_obs"] = [list(teacher_obs(obs).shape), list(teacher_obs(batch).shape)]
vec = gym.make_vec("dexray/G1PlacePickVision-v0", num_envs=2, vectorization_mode="vector_entry_point",
                   vision={"image_size": 32, "dr": "off"})
out["vec_rgb"] = list(vec.reset(seed=0)[0]["rgb"].shape)
vec.close()
a1 = run(env, move, 3)
a2 = run(env, move, 3)
b = run(env, move, 4)
out["same_seed_mad"] = max(mad(x["rgb"], y["rgb"]) for x, y in zip(a1, a2))
out["other_seed_mad"] = mad(a1[0]["rgb"], b[0]["rgb"])

# off(): the nominal look equals a plain render of the base env in the same state
off = G1VisionEnv(vision={"image_size": 48, "dr": OFF})
plain = G1PlacePickEnv(obs_mode="dict")
plain.model.vis.quality.numslices, plain.model.vis.quality.numstacks = off.vision.tessellation
o, _ = off.reset(seed=5)
plain.reset(seed=5)
out["off_vs_plain_mad"] = mad(o["rgb"], FrameRenderer(plain.model, 48, 48).render(plain.data))
rig = G1VisionEnv(vision={"image_size": 48, "dr": VisualDRConfig.rig()})
r1 = rig.reset(seed=5)[0]["rgb"]
cam1 = rig.model.cam_pos.copy()
rig.reset(seed=6)
out["rig_vs_off_mad"] = mad(r1, o["rgb"])
out["rig_cam_same"] = bool(np.array_equal(cam1, rig.model.cam_pos))

# latency: one whole step (5 periods) and a sub-step latency (2 periods, against a 0.02 s policy step)
def frames(latency_s, actions, policy_dt=0.1):
    e = G1VisionEnv(vision={"image_size": 48, "dr": OFF, "latency_s": latency_s}, policy_dt=policy_dt)
    return [x["rgb"] for x in run(e, actions, 7)]
late, now = frames(0.1, move), frames(0.0, move)
out["step_latency_mad"] = max(mad(late[t], now[t - 1]) for t in range(1, len(move) + 1))
out["reset_frame_mad"] = mad(late[0], now[0])
out["scene_motion_mad"] = min(mad(now[t], now[t - 1]) for t in range(1, len(move) + 1))
sub = frames(0.04, move[:2])
fine = frames(0.0, [move[0]] + [move[1]] * 9, policy_dt=0.02)
out["substep_latency_mad"] = max(mad(sub[1], fine[3]), mad(sub[2], fine[8]))
out["substep_vs_step_end_mad"] = mad(sub[1], fine[5])

# proprio/privileged identical to the base env under the same seed and actions
rng = np.random.default_rng(0)
acts = [rng.uniform(-1, 1, 31).astype(np.float32) for _ in range(6)]
p = run(G1PlacePickEnv(obs_mode="dict"), acts, 11)
for dr in ("full", "without:table"):
    v = run(G1VisionEnv(vision={"image_size": 48, "dr": dr}), acts, 11)
    for k in ("proprio", "privileged"):
        out[f"{dr}_{k}_diff"] = max(float(np.abs(x[k] - y[k]).max()) for x, y in zip(v, p))
print("RESULT " + json.dumps(out))
"""


@pytest.fixture(scope="module")
def rendered():
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl", OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, "-c", RENDER_SCRIPT], env=env, capture_output=True, text=True, timeout=300
    )
    if proc.returncode != 0 and ("EGL" in proc.stderr or "OpenGL" in proc.stderr):
        pytest.skip(f"no EGL on this machine: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT ") :])


# -- rendered (one subprocess) ------------------------------------------------------------------------
def test_observation_shapes_and_dtypes(rendered):
    assert rendered["keys"] == ["privileged", "proprio", "rgb"]
    assert rendered["rgb"] == [[48, 48, 3], "uint8"]
    assert rendered["proprio"] == [[154], "float32"] and rendered["privileged"] == [[89], "float32"]
    assert rendered["in_space"]
    assert rendered["teacher_obs"] == [[243], [2, 243]]
    assert rendered["vec_rgb"] == [2, 32, 32, 3]


def test_randomised_look_is_reproducible_per_seed_and_varies_across_seeds(rendered):
    assert rendered["same_seed_mad"] == 0.0
    assert rendered["other_seed_mad"] > 8.0  # grey levels, mean over the frame


def test_off_is_the_nominal_look_and_rig_is_a_fixed_other_look(rendered):
    assert rendered["off_vs_plain_mad"] == 0.0
    assert rendered["rig_vs_off_mad"] > 15.0
    assert rendered["rig_cam_same"]


def test_latency_delays_the_frame(rendered):
    assert rendered["scene_motion_mad"] > 1.0  # the scene moves between steps, so the checks bite
    assert rendered["step_latency_mad"] == 0.0  # 0.1 s late = the previous step's frame
    assert rendered["reset_frame_mad"] == 0.0
    assert rendered["substep_latency_mad"] == 0.0  # 0.04 s late = 3 of 5 controller periods into the step
    assert rendered["substep_vs_step_end_mad"] > 1.0


def test_proprio_and_privileged_are_the_base_envs(rendered):
    assert rendered["without:table_proprio_diff"] == 0.0 and rendered["without:table_privileged_diff"] == 0.0
    # resized table tops move the contact points of the objects resting on them: they settle < 2 mm
    # differently (objects' privileged entries); the robot's state is untouched
    assert rendered["full_proprio_diff"] == 0.0
    assert rendered["full_privileged_diff"] < 2e-3


# -- model-side randomisation (no rendering) ----------------------------------------------------------
@pytest.fixture(scope="module")
def scene():
    return build_scene(SceneConfig(seed=0))


def test_extrinsic_offsets_stay_in_range_and_are_restored(scene):
    m = scene.model
    cfg = replace(VisualDRConfig.off(), extrinsics=True)
    dr = VisualRandomizer(m, cfg)
    c = dr.camera
    pos0, quat0 = m.cam_pos[c].copy(), m.cam_quat[c].copy()
    rng = np.random.default_rng(0)
    offsets, angles = [], []
    for _ in range(200):
        dr.apply(rng)
        offsets.append(m.cam_pos[c] - pos0)
        dq = np.zeros(4)
        mujoco.mju_negQuat(dq, quat0)
        mujoco.mju_mulQuat(dq, dq, m.cam_quat[c].copy())
        angles.append(2 * np.degrees(np.arccos(min(1.0, abs(dq[0])))))
    offsets = np.array(offsets)
    assert np.abs(offsets).max() <= 0.02 + 1e-12 and np.abs(offsets).max(axis=0).min() > 0.018
    assert max(angles) <= 2.0 * np.sqrt(3) + 1e-6 and max(angles) > 2.0
    assert np.array_equal(m.geom_rgba, dr.nominal["geom_rgba"])  # other categories untouched
    dr.restore()
    assert np.array_equal(m.cam_pos[c], pos0) and np.array_equal(m.cam_quat[c], quat0)


def test_full_randomisation_restores_exactly_and_categories_draw_independently(scene):
    m = scene.model
    dr = VisualRandomizer(m, VisualDRConfig.full())
    before = {f: v.copy() for f, v in dr.nominal.items()}
    p_full = dr.apply(np.random.default_rng(4))
    assert not np.array_equal(m.geom_rgba, before["geom_rgba"])
    assert not np.array_equal(m.light_diffuse, before["light_diffuse"])
    cam_full = m.cam_pos.copy()
    dr.cfg = VisualDRConfig.full().without("material", "lighting")
    dr.apply(np.random.default_rng(4))
    assert np.array_equal(m.cam_pos, cam_full)  # same seed, same extrinsics with materials left out
    assert np.array_equal(m.geom_rgba, before["geom_rgba"])
    assert np.array_equal(m.light_diffuse, before["light_diffuse"])
    dr.restore()
    for f, v in before.items():
        assert np.array_equal(getattr(m, f), v), f
    assert 500 <= p_full["lighting"]["intensity"] <= 2000


def test_the_rig_look_without_a_category_keeps_that_category_nominal(scene):
    m = scene.model
    dr = VisualRandomizer(m, VisualDRConfig.rig())
    nominal = {f: v.copy() for f, v in dr.nominal.items()}
    dr.apply(np.random.default_rng(0))
    rig_rgba, rig_light = m.geom_rgba.copy(), m.light_diffuse.copy()
    assert not np.array_equal(rig_rgba, nominal["geom_rgba"])
    dr.cfg = VisualDRConfig.from_dict("rig-without:material")
    dr.apply(np.random.default_rng(1))  # the rig's look does not depend on the generator
    assert np.array_equal(m.geom_rgba, nominal["geom_rgba"]) and np.array_equal(m.light_diffuse, rig_light)
    dr.restore()


def test_lighting_maps_dome_intensity_to_a_gain(scene):
    m = scene.model
    dr = VisualRandomizer(m, VisualDRConfig.off())
    assert np.allclose(temperature_tint(6500.0), 1.0)
    warm = temperature_tint(3000.0)
    assert warm[0] >= 1.0 > warm[1] > warm[2] and temperature_tint(8000.0)[2] > temperature_tint(8000.0)[0]
    p = dr.sample(np.random.default_rng(0))["lighting"]
    p.update(intensity=2000.0, temperature_k=6500.0, gain=np.ones(m.nlight))
    dr._apply_lighting(p)
    assert np.allclose(m.light_diffuse, 2.0 * dr.nominal["light_diffuse"])
    assert np.allclose(m.vis.headlight.diffuse, 2.0 * dr.nominal_headlight["diffuse"])
    dr.restore()


def test_table_size_keeps_front_edge_and_top_surface(scene):
    m = scene.model
    data = mujoco.MjData(m)
    dr = VisualRandomizer(m, replace(VisualDRConfig.off(), table=True))

    def edges():
        mujoco.mj_resetData(m, data)  # static bodies' poses are computed here (as in the env's reset)
        mujoco.mj_forward(m, data)
        out = []
        for t in dr.tables:
            g = t["top"]
            hx, hy, hz = m.geom_size[g]
            x = data.geom_xpos[g]
            out.append((x[0] - t["inward"] * hx, x[2] + hz, 2 * hx, 2 * hy, 2 * hz))
        return np.array(out)

    nominal = edges()
    rng = np.random.default_rng(1)
    for _ in range(20):
        dr.apply(rng)
        e = edges()
        assert np.allclose(e[:, :2], nominal[:, :2], atol=1e-9)  # front edge x, top surface z
        lo, hi = np.array([0.6, 1.1, 0.02]), np.array([0.7, 1.3, 0.05])
        assert (e[:, 2:] >= lo).all() and (e[:, 2:] <= hi).all()
        assert np.allclose(m.geom_aabb[dr.tables[0]["top"], 3:], m.geom_size[dr.tables[0]["top"]])
    dr.restore()
    assert np.allclose(edges(), nominal)


# -- image augmentation ---------------------------------------------------------------------------------
def _params(n=1, **kw):
    base = {"brightness": 0.0, "contrast": 1.0, "saturation": 1.0, "hue": 0.0, "blur": 0.0, "noise": 0.0}
    base.update(kw)
    return {k: np.full(n, v, dtype=np.float32) for k, v in base.items()}


def test_augmentation_identity_brightness_contrast_saturation():
    rng = np.random.default_rng(0)
    img = rng.integers(40, 216, (32, 32, 3)).astype(np.uint8)
    assert np.array_equal(augment(img, _params(), rng), img)
    grey = np.full((16, 16, 3), 128, np.uint8)
    assert abs(augment(grey, _params(brightness=0.2), rng).mean() - (128 + 51)) <= 1.0
    assert abs(augment(grey, _params(brightness=-0.2), rng).mean() - (128 - 51)) <= 1.0
    std0 = img.astype(float).std()
    for c in (0.8, 1.2):
        assert augment(img, _params(contrast=c), rng).astype(float).std() == pytest.approx(c * std0, rel=0.03)
    g = augment(img, _params(saturation=0.0), rng).astype(int)
    assert np.abs(g - g[..., :1]).max() <= 1  # no saturation: grey
    hue = augment(img, _params(hue=0.05), rng).astype(float)
    assert np.abs(hue - img).mean() > 2.0 and abs(hue.mean() - img.mean()) < 2.0  # colours turn, luma stays


def test_augmentation_noise_blur_and_batched_params():
    rng = np.random.default_rng(1)
    grey = np.full((64, 64, 3), 128, np.uint8)
    assert augment(grey, _params(noise=0.02), rng).astype(float).std() == pytest.approx(0.02 * 255, rel=0.05)
    checker = ((np.indices((32, 32)).sum(0) % 2) * 200 + 20).astype(np.uint8)[..., None].repeat(3, -1)
    blurred = augment(checker, _params(blur=0.8), rng).astype(float)
    assert blurred.std() < 0.7 * checker.std() and abs(blurred.mean() - checker.mean()) < 2.0
    batch = augment(np.stack([checker] * 3), _params(3, brightness=0.1), rng)
    assert batch.shape == (3, 32, 32, 3) and np.array_equal(batch[0], batch[2])


def test_sampled_image_parameters_match_the_documented_ranges():
    cfg = VisualDRConfig()
    p = sample_image_params(np.random.default_rng(2), cfg, 4000)
    for key, (lo, hi) in (("brightness", cfg.brightness), ("contrast", cfg.contrast), ("hue", cfg.hue)):
        assert lo <= p[key].min() and p[key].max() <= hi
        assert p[key].mean() == pytest.approx((lo + hi) / 2, abs=0.01 * (hi - lo) + 0.005)
        assert p[key].std() == pytest.approx((hi - lo) / np.sqrt(12), rel=0.05)
    assert 0.45 < (p["blur"] > 0).mean() < 0.55 and p["blur"].max() <= cfg.blur_sigma[1]
    rig = sample_image_params(np.random.default_rng(2), VisualDRConfig.rig(), 3)
    assert np.ptp(rig["brightness"]) == 0.0  # the rig look is fixed


def test_configs_presets_and_bad_options():
    assert VisualDRConfig.off().enabled() == ()
    assert VisualDRConfig.full().enabled() == (
        "image",
        "extrinsics",
        "latency",
        "lighting",
        "material",
        "table",
    )
    assert "material" not in VisualDRConfig.full().without("material").enabled()
    assert VisualDRConfig.from_dict("without:lighting,extrinsics").enabled() == (
        "image",
        "latency",
        "material",
        "table",
    )
    assert VisualDRConfig.from_dict("rig").look == "rig"
    rig_part = VisualDRConfig.from_dict("rig-without:material")
    assert (
        rig_part.look == "rig" and "material" not in rig_part.enabled() and "lighting" in rig_part.enabled()
    )
    with pytest.raises(UserError, match="unknown visual DR preset"):
        VisualDRConfig.from_dict("rig-with:material")
    with pytest.raises(UserError, match="colour"):
        VisualDRConfig.full().without("colour")
    with pytest.raises(UserError, match="image_sise"):
        VisionConfig.from_any({"image_sise": 64})
    assert VisionConfig.from_any({"image_size": 96, "dr": "off"}).dr == VisualDRConfig.off()


def test_rig_look_lies_within_the_training_ranges():
    from dexray.actors.envs.g1_visual_dr import RIG_LOOK

    c, r = VisualDRConfig(), RIG_LOOK
    for key, rng in (("brightness", c.brightness), ("contrast", c.contrast), ("saturation", c.saturation)):
        assert rng[0] <= r["image"][key] <= rng[1]
    assert c.hue[0] <= r["image"]["hue"] <= c.hue[1] and r["image"]["blur"] <= c.blur_sigma[1]
    assert np.abs(r["extrinsics"]["pos"]).max() <= c.cam_pos
    assert np.abs(r["extrinsics"]["rot_deg"]).max() <= c.cam_rot_deg
    assert c.light_intensity[0] <= r["lighting"]["intensity"] <= c.light_intensity[1]
    assert c.light_temperature_k[0] <= r["lighting"]["temperature_k"] <= c.light_temperature_k[1]
    for key, rng in (("depth", c.table_depth), ("width", c.table_width), ("thickness", c.table_thickness)):
        assert rng[0] <= r["table"][key] <= rng[1]
    lo, hi = VisionConfig().latency_range_s
    assert lo <= r["latency_s"] <= hi


def test_vision_env_refuses_another_obs_mode():
    from dexray.actors.envs.g1_vision import G1VisionEnv

    with pytest.raises(UserError, match="obs_mode"):
        G1VisionEnv(obs_mode="teacher")
