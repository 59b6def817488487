"""The look dexray's scenes share, so rendered frames and recordings of different rigs read alike."""

from __future__ import annotations

import mujoco

SKY_TOP = (0.85, 0.88, 0.92)
SKY_BOTTOM = (0.55, 0.6, 0.68)


def add_sky(spec: mujoco.MjSpec, top=SKY_TOP, bottom=SKY_BOTTOM) -> None:
    """A small gradient skybox: cheap to render offscreen, and a neutral background for camera images."""
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=list(top),
        rgb2=list(bottom),
        width=64,
        height=64,
    )
