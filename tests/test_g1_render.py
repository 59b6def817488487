"""The head camera renders a non-blank 96×96 frame offscreen (EGL), with the table in view."""

import os
import subprocess
import sys

import pytest

RENDER_SCRIPT = """
import time
import numpy as np
from dexray.assets.g1.render import FrameRenderer
from dexray.assets.g1.scene import SceneConfig, build_scene
scene = build_scene(SceneConfig(seed=2, robot_pose=(0.55, 0.0, 0.0)))
data = scene.make_data()
renderer = FrameRenderer(scene.model, 96, 96)
frame = renderer.render(data)
start = time.perf_counter()
for _ in range(10):
    frame = renderer.render(data)
ms = (time.perf_counter() - start) / 10 * 1e3
table = np.array([0.75, 0.72, 0.65]) * 255  # table a's colour, lit
close = np.linalg.norm(frame.astype(float) - table, axis=-1) < 60
print(frame.shape, frame.dtype, float(frame.std()), float(close.mean()), ms)
"""


def test_head_camera_renders_a_non_blank_frame_offscreen():
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
    proc = subprocess.run(
        [sys.executable, "-c", RENDER_SCRIPT], env=env, capture_output=True, text=True, timeout=180
    )
    if proc.returncode != 0 and ("EGL" in proc.stderr or "OpenGL" in proc.stderr):
        pytest.skip(f"no EGL on this machine: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    shape, dtype, std, table_fraction, ms = (
        proc.stdout.strip().rsplit("\n", 1)[-1].replace("(96, 96, 3)", "96x96x3").split()
    )
    assert shape == "96x96x3" and dtype == "uint8"
    assert float(std) > 10.0  # not a blank frame
    assert float(table_fraction) > 0.05  # the table in front of the robot is in view
    assert float(ms) < 200.0
