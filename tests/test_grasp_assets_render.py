"""Offscreen pictures of every hand and a library object through EGL on the CPU, checked for content."""

import os
import subprocess
import sys

import pytest

RENDER_SCRIPT = """
import numpy as np
from dexray.assets.hands import list_hands, load_hand
from dexray.assets.hands.render import render
from dexray.assets.objects import load_object
from dexray.assets.objects.scene import compile_scene
for name in ["allegro", "leap", "shadow", "dclaw"]:
    hand = load_hand(name, root="fixed")
    img = render(hand.model, width=96, height=96)
    background = img[0, 0].astype(int)
    changed = (np.abs(img.astype(int) - background).sum(-1) > 30).mean()
    print(name, img.shape, round(float(changed), 3))
obj = load_object("mug")
img = render(compile_scene(None, [(obj, (0, 0, 0), (1, 0, 0, 0))]), width=96, height=96)
changed = (np.abs(img.astype(int) - img[0, 0].astype(int)).sum(-1) > 30).mean()
print("mug", img.shape, round(float(changed), 3))
"""


def test_hands_and_objects_render_offscreen_with_egl():
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
    proc = subprocess.run(
        [sys.executable, "-c", RENDER_SCRIPT], env=env, capture_output=True, text=True, timeout=300
    )
    if proc.returncode != 0 and ("EGL" in proc.stderr or "OpenGL" in proc.stderr):
        pytest.skip(f"no EGL on this machine: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert [line.split()[0] for line in lines] == ["allegro", "leap", "shadow", "dclaw", "mug"]
    for line in lines:
        name, shape, fraction = (
            line.split(" ", 1)[0],
            line.split("(")[1].split(")")[0],
            float(line.rsplit(" ", 1)[1]),
        )
        assert shape == "96, 96, 3"
        assert 0.03 < fraction < 0.9, (
            name,
            fraction,
        )  # the subject covers part of the frame, not none or all


SHEET_SCRIPT = """
import sys
from dexray.assets.objects.sheet import render_contact_sheet
sheet = render_contact_sheet(sys.argv[1], tile=64)
print(sheet.shape)
"""


def test_contact_sheet_of_all_hands_and_objects(tmp_path):
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
    out = tmp_path / "sheet.png"
    proc = subprocess.run(
        [sys.executable, "-c", SHEET_SCRIPT, str(out)], env=env, capture_output=True, text=True, timeout=600
    )
    if proc.returncode != 0 and ("EGL" in proc.stderr or "OpenGL" in proc.stderr):
        pytest.skip(f"no EGL on this machine: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    assert out.stat().st_size > 10_000
    assert proc.stdout.strip() == "(256, 384, 3)"  # 8 hand tiles + 12 objects in rows of 6
