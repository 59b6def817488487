"""Procedural MJCF for a pendubot: two hinges about y in the x–z plane, qpos = 0 upright, θ2 relative.

Positive rotation about +y tips +z towards +x, so gravity on either link is destabilising about the
upright, matching dexray's convention. Geoms are visual only (no contacts). Rendering is set up for CPU
offscreen rendering through EGL: no shadows, no multisampling, and a fixed side camera.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dexray.assets.style import add_sky


@dataclass(frozen=True)
class PendubotBody:
    """Mass properties of both links; inertias are about each link's centre of mass on the hinge axis."""

    L1: float  # joint-1 axis to joint-2 axis [m]
    m1: float
    r1: float  # joint 1 to link-1 COM [m]
    I1: float
    m2: float
    r2: float  # joint 2 to link-2 COM [m]
    I2: float
    length2: float  # drawn length of link 2 [m]
    damping1: float = 0.0
    damping2: float = 0.0
    armature1: float = 0.0  # extra inertia on joint 1 (a stiff drive for the acceleration-input plant)
    g: float = 9.81


def build_spec(b: PendubotBody, timestep: float = 1e-3, integrator: str = "RK4") -> mujoco.MjSpec:
    """An MjSpec of the pendubot; compile with ``spec.compile()`` or write with ``spec.to_xml()``."""
    spec = mujoco.MjSpec()
    spec.modelname = "pendubot"
    spec.option.timestep = timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
    spec.option.gravity = [0.0, 0.0, -b.g]
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
    spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    add_sky(spec)
    reach = b.L1 + b.length2
    spec.stat.center = [0.0, 0.0, 0.0]
    spec.stat.extent = reach

    world = spec.worldbody
    world.add_camera(name="side", pos=[0.0, -2.8 * reach, 0.0], quat=[np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0])
    radius = 0.04 * reach
    world.add_geom(
        name="base",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[1.5 * radius, 1.5 * radius, 1.5 * radius],
        pos=[0.0, 2.5 * radius, 0.0],
        rgba=[0.3, 0.3, 0.3, 1.0],
        contype=0,
        conaffinity=0,
    )

    link1 = world.add_body(name="link1")
    link1.add_joint(
        name="joint1",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[0.0, 1.0, 0.0],
        damping=b.damping1,
        armature=b.armature1,
    )
    link1.explicitinertial = True
    link1.mass = b.m1
    link1.ipos = [0.0, 0.0, b.r1]
    link1.inertia = [b.I1, b.I1, b.I1]
    link1.add_geom(
        name="link1",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0.0, 0.0, 0.0, 0.0, 0.0, b.L1],
        size=[radius, 0.0, 0.0],
        rgba=[0.0, 0.47, 0.75, 1.0],
        contype=0,
        conaffinity=0,
    )

    link2 = link1.add_body(name="link2", pos=[0.0, 0.0, b.L1])
    link2.add_joint(name="joint2", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 1.0, 0.0], damping=b.damping2)
    link2.explicitinertial = True
    link2.mass = b.m2
    link2.ipos = [0.0, 0.0, b.r2]
    link2.inertia = [b.I2, b.I2, b.I2]
    link2.add_geom(
        name="link2",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[0.0, -1.2 * radius, 0.0, 0.0, -1.2 * radius, b.length2],
        size=[0.8 * radius, 0.0, 0.0],
        rgba=[0.96, 0.39, 0.22, 1.0],
        contype=0,
        conaffinity=0,
    )
    link2.add_site(name="tip", pos=[0.0, -1.2 * radius, b.length2], size=[1.2 * radius, 0.0, 0.0])
    return spec


def build_model(b: PendubotBody, timestep: float = 1e-3, integrator: str = "RK4") -> mujoco.MjModel:
    return build_spec(b, timestep, integrator).compile()


def pendubot_xml(b: PendubotBody, timestep: float = 1e-3, integrator: str = "RK4") -> str:
    """The MJCF text, e.g. to inspect or to load in ``python -m mujoco.viewer``."""
    spec = build_spec(b, timestep, integrator)
    spec.compile()
    return spec.to_xml()
