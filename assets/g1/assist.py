"""The base-assist rig: a 6-DoF spring-damper between the pelvis and a moving reference frame.

This is what the default WBC (``dexray.actors.wbc.assisted``) uses instead of a learned balance policy.
A mocap body ``wbc_base_target`` carries the reference pelvis pose; six position servos with site
transmission (pelvis site relative to the target site) pull the pelvis towards it. MuJoCo evaluates the
spring-damper at every physics step (implicitly damped), so the controller may run at 50 Hz. The servo
forces are an external wrench on the robot: not something a real G1 has. They are bounded by
`ASSIST_LIMITS` and reported by the controller every step (``assist_force`` / ``assist_torque``), so no
result produced with the assist can be mistaken for real balance.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

ASSIST_TARGET_BODY = "wbc_base_target"
ASSIST_TARGET_SITE = "wbc_base_target_site"
ASSIST_PELVIS_SITE = "wbc_base_site"
ASSIST_AXES = ("x", "y", "z", "roll", "pitch", "yaw")
ASSIST_ACTUATORS = tuple(f"wbc_assist_{a}" for a in ASSIST_AXES)


@dataclass(frozen=True)
class AssistGains:
    """Stiffness (N/m, N·m/rad), damping (N·s/m, N·m·s/rad) and force bounds (N, N·m) per axis."""

    kp: tuple[float, ...] = (3000.0, 3000.0, 1500.0, 1500.0, 1500.0, 400.0)
    kv: tuple[float, ...] = (500.0, 500.0, 300.0, 120.0, 120.0, 60.0)
    limit: tuple[float, ...] = (350.0, 350.0, 350.0, 150.0, 150.0, 60.0)


ASSIST_LIMITS = AssistGains().limit


def add_base_assist(spec: mujoco.MjSpec, pelvis_body: str, gains: AssistGains = AssistGains()) -> None:
    """Add the reference mocap body, the two sites and the six assist servos to `spec`."""
    pelvis = spec.body(pelvis_body)
    if pelvis is None:
        raise KeyError(pelvis_body)
    pelvis.add_site(name=ASSIST_PELVIS_SITE, size=[0.01, 0.01, 0.01], group=5)
    target = spec.worldbody.add_body(
        name=ASSIST_TARGET_BODY, mocap=True, pos=list(pelvis.pos), quat=list(pelvis.quat)
    )
    target.add_site(name=ASSIST_TARGET_SITE, size=[0.01, 0.01, 0.01], group=5)
    for i, name in enumerate(ASSIST_ACTUATORS):
        gear = np.zeros(6)
        gear[i] = 1.0
        act = spec.add_actuator(
            name=name,
            target=ASSIST_PELVIS_SITE,
            refsite=ASSIST_TARGET_SITE,
            trntype=mujoco.mjtTrn.mjTRN_SITE,
            gear=gear.tolist(),
        )
        act.set_to_position(kp=gains.kp[i], kv=gains.kv[i])
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-gains.limit[i], gains.limit[i]]


def assist_ids(model: mujoco.MjModel) -> np.ndarray | None:
    """Actuator ids of the six assist servos, or None when the model has no assist rig."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ASSIST_ACTUATORS]
    return None if min(ids) < 0 else np.array(ids)


def disable_base_assist(model: mujoco.MjModel) -> None:
    """Zero the assist servos' gains in `model` (for a learned WBC, which must balance on its own)."""
    ids = assist_ids(model)
    if ids is not None:
        model.actuator_gainprm[ids, 0] = 0.0
        model.actuator_biasprm[ids, :3] = 0.0
