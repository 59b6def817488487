"""The piano scene: 88-key keyboard + two DG-5F-layout hands, compiled once per configuration.

Physics at the public code's 200 Hz (5 ms; ``sim_freq=200``) with the implicit-in-velocity integrator, so
the servos' damping is integrated implicitly. Rendering is set up for CPU offscreen rendering through EGL:
no shadows, no multisampling.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from dexray.assets.piano.hands import (
    FINGERS,
    SIDES,
    HandParams,
    actuated_joint_names,
    add_hand,
    inner_extent,
    nominal_pose,
    nominal_tip_offsets,
    wrist_height,
)
from dexray.assets.piano.keyboard import NUM_KEYS, KeyboardLayout, KeyParams, add_piano
from dexray.assets.style import add_sky

PHYSICS_DT = 0.005
HOME_Y = {"right": -0.2, "left": 0.2}  # where the wrist slides are zero (the hands' home positions)


@dataclass(frozen=True)
class SceneParams:
    """Everything that changes the compiled model."""

    keys: KeyParams = field(default_factory=KeyParams)
    hands: HandParams = field(default_factory=HandParams)
    timestep: float = PHYSICS_DT
    solver_iterations: int = 20
    ls_iterations: int = 8


@dataclass
class Scene:
    """A compiled model and the indices the env needs (all arrays ordered right hand, then left)."""

    model: mujoco.MjModel
    params: SceneParams
    layout: KeyboardLayout
    key_qpos: np.ndarray  # (88,) qpos addresses of the key joints
    key_dof: np.ndarray  # (88,) dof addresses
    activation_angles: np.ndarray  # (88,)
    finger_qpos: np.ndarray  # (30,) qpos addresses of the commanded finger joints
    finger_dof: np.ndarray  # (30,)
    finger_ctrl: np.ndarray  # (30,) actuator ids
    finger_range: np.ndarray  # (30, 2)
    finger_nominal: np.ndarray  # (30,)
    wrist_qpos: np.ndarray  # (2, 2) [hand, (x, y)]
    wrist_dof: np.ndarray  # (2, 2)
    wrist_ctrl: np.ndarray  # (2, 2)
    home: np.ndarray  # (2, 3) world position of each hand's wrist at zero slide
    tip_sites: np.ndarray  # (10,) site ids, finger ids 0–9
    tip_offsets: np.ndarray  # (10, 3) nominal fingertip offsets from the wrist
    min_hand_separation: float  # wrist-to-wrist y distance below which the hands overlap
    distal_ctrl: np.ndarray  # (10,) actuators of the held last joints ("joint" mode), else empty

    def reset_data(self, data: mujoco.MjData, wrist_xy: np.ndarray) -> None:
        """Keys up, fingers in the nominal pose, wrists at ``wrist_xy`` (2, 2) world (x, y), at rest."""
        m = self.model
        mujoco.mj_resetData(m, data)  # also wakes every tree
        data.qvel[:] = 0.0
        data.act[:] = 0.0
        data.qpos[self.finger_qpos] = self.finger_nominal
        rel = np.asarray(wrist_xy, dtype=float) - self.home[:, :2]
        data.qpos[self.wrist_qpos.ravel()] = rel.ravel()
        data.ctrl[self.finger_ctrl] = self.finger_nominal
        data.ctrl[self.wrist_ctrl.ravel()] = rel.ravel()
        if len(self.distal_ctrl):
            data.ctrl[self.distal_ctrl] = 1.0
            for side in SIDES:
                for f in FINGERS:
                    data.qpos[m.jnt_qposadr[m.joint(f"{side[0]}h_{f}_j4").id]] = 1.0
        mujoco.mj_forward(m, data)


def build_spec(params: SceneParams = SceneParams()) -> tuple[mujoco.MjSpec, KeyboardLayout, np.ndarray]:
    spec = mujoco.MjSpec()
    spec.modelname = "dexray_piano"
    spec.compiler.degree = False  # every angle here is in radians
    spec.option.timestep = params.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
    spec.option.iterations = params.solver_iterations
    spec.option.ls_iterations = params.ls_iterations
    if params.keys.rest == "limit":  # 88 one-row islands cost more than one solve (measured 76 → 50 µs)
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_ISLAND
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    spec.visual.headlight.ambient = [0.45, 0.45, 0.45]
    spec.visual.headlight.diffuse = [0.55, 0.55, 0.55]
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 720
    spec.stat.center = [0.1, 0.0, 0.05]
    spec.stat.extent = 0.8
    add_sky(spec)
    spec.add_material(name="floor", rgba=[0.42, 0.36, 0.3, 1])
    layout = KeyboardLayout(front_x=0.0, base_z=0.0)
    world = spec.worldbody
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.25, 0.7, 0.01],
        pos=[0.12, 0, -0.0101],
        material="floor",
        contype=0,
        conaffinity=0,
    )
    world.add_light(pos=[-0.4, 0, 1.2], dir=[0.3, 0, -1], diffuse=[0.4, 0.4, 0.4])
    world.add_camera(name="player", pos=[-0.55, 0.0, 0.55], xyaxes=[0, -1, 0, 0.7, 0, 0.714])
    world.add_camera(name="top", pos=[0.05, 0.0, 1.25], xyaxes=[0, -1, 0, 1, 0, 0])
    add_piano(spec, layout, params.keys, key_solref=(2 * params.timestep, 1.0))
    z = wrist_height(params.hands, layout.white_top_z)
    home = np.array([[-0.1, HOME_Y[s], z] for s in SIDES])
    for i, side in enumerate(SIDES):
        add_hand(spec, side, tuple(home[i]), params.hands)
    return spec, layout, home


def scene_xml(params: SceneParams = SceneParams()) -> str:
    """The scene as MJCF text (for viewers and inspection; the env compiles the spec directly)."""
    spec, _, _ = build_spec(params)
    spec.compile()
    return spec.to_xml()


def build_scene(params: SceneParams = SceneParams()) -> Scene:
    spec, layout, home = build_spec(params)
    m = spec.compile()
    key_jnt = [m.joint(f"key_joint_{k}").id for k in range(NUM_KEYS)]
    fj = [m.joint(n).id for s in SIDES for n in actuated_joint_names(s)]
    wj = np.array([[m.joint(f"{s[0]}h_wrist_{a}").id for a in "xy"] for s in SIDES])
    nominal = np.array(
        [nominal_pose(f)[k] for _ in SIDES for f in FINGERS for k in ("lateral", "flex1", "flex2")]
    )
    distal = (
        np.array([m.actuator(f"{s[0]}h_{f}_j4").id for s in SIDES for f in FINGERS])
        if params.hands.distal == "joint"
        else np.zeros(0, dtype=int)
    )
    return Scene(
        model=m,
        params=params,
        layout=layout,
        key_qpos=m.jnt_qposadr[key_jnt].copy(),
        key_dof=m.jnt_dofadr[key_jnt].copy(),
        activation_angles=layout.activation_angles(params.keys),
        finger_qpos=m.jnt_qposadr[fj].copy(),
        finger_dof=m.jnt_dofadr[fj].copy(),
        finger_ctrl=np.array([m.actuator(n).id for s in SIDES for n in actuated_joint_names(s)]),
        finger_range=m.jnt_range[fj].copy(),
        finger_nominal=nominal,
        wrist_qpos=m.jnt_qposadr[wj].copy(),
        wrist_dof=m.jnt_dofadr[wj].copy(),
        wrist_ctrl=np.array([[m.actuator(f"{s[0]}h_wrist_{a}").id for a in "xy"] for s in SIDES]),
        home=home,
        tip_sites=np.array([m.site(f"{s[0]}h_{f}_tip").id for s in SIDES for f in FINGERS]),
        tip_offsets=np.concatenate([nominal_tip_offsets(s) for s in SIDES]),
        min_hand_separation=2 * inner_extent(),
        distal_ctrl=distal,
    )
