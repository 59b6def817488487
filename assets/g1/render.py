"""Offscreen frames of the G1 scene: the head camera for observations, a free camera for pictures.

Rendering runs through whatever MuJoCo GL backend is selected (``MUJOCO_GL=egl`` on these machines).
Scene models are built with shadows and multisampling off (see DESIGN.md, rendering on CPUs), which is
what keeps a 96×96 head-camera frame at a few milliseconds.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from dexray.assets.g1.robot import HEAD_CAMERA
from dexray.cluster.rundir import atomic_path


class FrameRenderer:
    """A reusable offscreen renderer of one size (creating a GL context per frame is slow)."""

    def __init__(self, model: mujoco.MjModel, width: int = 96, height: int = 96):
        self.renderer = mujoco.Renderer(model, height=height, width=width)

    def render(self, data: mujoco.MjData, camera: str | int | mujoco.MjvCamera = HEAD_CAMERA) -> np.ndarray:
        """An RGB uint8 frame [height, width, 3] from `camera` (a camera name/id or a free camera)."""
        self.renderer.update_scene(data, camera=camera)
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


def look_at(target, distance: float, azimuth: float, elevation: float) -> mujoco.MjvCamera:
    """A free camera `distance` m from `target`, azimuth/elevation in degrees (MuJoCo convention)."""
    cam = mujoco.MjvCamera()
    cam.lookat[:] = target
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    return cam


def save_png(path: str | Path, frame: np.ndarray) -> Path:
    """Write `frame` as a PNG atomically."""
    from matplotlib.image import imsave

    path = Path(path)
    with atomic_path(path) as tmp:
        imsave(tmp, frame, format="png")
    return path
