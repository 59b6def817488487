"""The seam between a policy that emits WBC commands and whatever turns them into servo targets.

A `WholeBodyController` is reset on an episode's first state and then called once per control period
with the latest `WBCCommand`; it returns the full ``ctrl`` vector of the model (position targets for the
G1's servos, plus whatever auxiliary actuators the controller owns). The teacher env only ever talks to
this protocol, so the default assisted controller and a learned WBC policy (`learned.load_wbc_policy`)
are interchangeable. `run_controlled` is the one loop both use: the controller at its `control_dt`, the
physics at the model's timestep in between (ctrl held).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import mujoco
import numpy as np

from dexray.actors.wbc.command import WBCCommand
from dexray.assets.g1.mapping import G1JointMap


@runtime_checkable
class WholeBodyController(Protocol):
    control_dt: float  # seconds between calls

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None: ...

    def __call__(self, command: WBCCommand, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray: ...


def substeps(controller: WholeBodyController, model: mujoco.MjModel) -> int:
    n = round(controller.control_dt / model.opt.timestep)
    if n < 1 or abs(n * model.opt.timestep - controller.control_dt) > 1e-9:
        raise ValueError(
            f"control_dt {controller.control_dt} is not a multiple of the timestep {model.opt.timestep}"
        )
    return n


def run_controlled(
    controller: WholeBodyController,
    command: WBCCommand,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    n_control: int = 1,
) -> None:
    """Advance `n_control` control periods: call the controller, hold its ctrl over the physics substeps."""
    n = substeps(controller, model)
    for _ in range(n_control):
        data.ctrl[:] = controller(command, model, data)
        mujoco.mj_step(model, data, nstep=n)


def servo_limits(jmap: G1JointMap, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Target range of each canonical servo: its ctrlrange when limited, else its joint's range."""
    acts = jmap.actuator_ids
    limited = model.actuator_ctrllimited[acts].astype(bool)
    lo = np.where(limited, model.actuator_ctrlrange[acts, 0], model.jnt_range[jmap.joint_ids, 0])
    hi = np.where(limited, model.actuator_ctrlrange[acts, 1], model.jnt_range[jmap.joint_ids, 1])
    return lo, hi


def upper_body_ctrl(
    jmap: G1JointMap,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    upper: np.ndarray,
    fingers: np.ndarray,
    ctrl: np.ndarray,
    limits: tuple[np.ndarray, np.ndarray],
) -> None:
    """Write waist and arm targets `upper` and finger targets `fingers` into `ctrl`.

    Waist and arm targets get a gravity feed-forward: each servo's target is offset by the joint's
    gravity and Coriolis torque divided by its stiffness (``qfrc_bias / kp``), as a servo with a
    torque feed-forward would do, so the arms hold their targets instead of sagging under their weight.
    Targets are clipped to the servo ranges (`servo_limits`).
    """
    lo, hi = limits
    up, hand = jmap.upper, jmap.hand
    acts = jmap.actuator_ids[up]
    bias = data.qfrc_bias[jmap.dof_adr[up]] / model.actuator_gainprm[acts, 0]
    ctrl[acts] = np.clip(upper + bias, lo[up], hi[up])
    ctrl[jmap.actuator_ids[hand]] = np.clip(fingers, lo[hand], hi[hand])
