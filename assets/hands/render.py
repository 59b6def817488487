"""Offscreen pictures of hand (and scene) models: one RGB frame from a free camera aimed at the model.

Works headless through EGL (``MUJOCO_GL=egl``) on the CPU. The models dexray writes already turn shadows
and multisampling off (``<quality shadowsize="0" offsamples="0"/>``), which EGL on a CPU renderer needs.
"""

from __future__ import annotations

import mujoco
import numpy as np


def render(
    model: mujoco.MjModel,
    qpos: np.ndarray | None = None,
    *,
    width: int = 320,
    height: int = 320,
    azimuth: float = 135.0,
    elevation: float = -20.0,
    distance: float | None = None,
    lookat: np.ndarray | None = None,
    groups: tuple[int, ...] = (0, 1, 2),
    data: mujoco.MjData | None = None,
) -> np.ndarray:
    """An RGB image [height, width, 3] uint8 of ``model`` at ``qpos`` (default: the model's qpos0).

    The camera looks at ``lookat`` (default: the centre of the geoms' bounding box) from ``distance``
    (default: 1.15 × the bounding box's diagonal). Geom groups not in ``groups`` are hidden: group 2 holds
    dexray's visual geoms, group 3 the collision geoms (identical shapes) and group 4 the fingertip sites.
    """
    d = data if data is not None else mujoco.MjData(model)
    if qpos is not None:
        d.qpos[:] = qpos
    mujoco.mj_forward(model, d)
    lo, hi = _geom_bounds(model, d, groups)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (lo + hi) / 2 if lookat is None else lookat
    cam.distance = 1.15 * float(np.linalg.norm(hi - lo)) if distance is None else distance
    cam.azimuth, cam.elevation = azimuth, elevation
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = 0
    for g in groups:
        opt.geomgroup[g] = 1
    with mujoco.Renderer(model, height, width) as r:
        r.update_scene(d, camera=cam, scene_option=opt)
        return r.render().copy()


def _geom_bounds(model: mujoco.MjModel, d: mujoco.MjData, groups) -> tuple[np.ndarray, np.ndarray]:
    sel = [g for g in range(model.ngeom) if model.geom_group[g] in groups and model.geom_rgba[g, 3] > 0]
    sel = [g for g in sel if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE] or list(range(model.ngeom))
    pos = d.geom_xpos[sel]
    r = model.geom_rbound[sel][:, None]
    return (pos - r).min(0), (pos + r).max(0)
