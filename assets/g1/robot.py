"""A Unitree G1 class humanoid as procedural MJCF: 29 body joints, two Dex3-1 hands, primitive colliders.

Why procedural: no G1 meshes ship with dexray, and a model built from a table of facts can be checked by
tests and changed in one place. Link offsets, masses, joint ranges and torque limits follow Unitree's
published G1 29-DoF rev 1.0 description (rounded); the shapes are capsules, boxes and spheres sized to the
real links. Deliberate simplifications, each small against the real robot:

- the three hip axes meet in one point and the two ankle axes in another (the real hip-roll link has
  a 3 cm drop and 10° tilt, the ankle a 1.8 cm gap); this gives the leg a closed-form inverse kinematics
  (``dexray.actors.wbc.gait``) and changes the standing height by < 1 cm;
- the shoulder pitch axis is not tilted by the real 16° roll offset;
- link inertias are those of the primitive shapes at the published masses (total ≈ 34.4 kg);
- the robot does not collide with itself (hands may pass through the torso), only with the world.

Every joint has a position servo named like its joint (as Menagerie does), with torque limits from the
published motor ratings, reflected rotor inertia as joint armature and critical damping. A head camera
``head_camera`` sits at the published D435i mount on the torso (0.058, 0.018, 0.42 m, pitched 47.6°
down) with the D435i's 87°×58° field of view set as intrinsics.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dexray.assets.g1.layout import ALL_JOINTS, JointSpec, default_pose

MODEL_NAME = "dexray_g1"
HEAD_CAMERA = "head_camera"
# D435i depth/stereo field of view (horizontal × vertical); the RGB module alone is 69° × 42°.
D435I_FOV_DEG = (87.0, 58.0)
D435I_RESOLUTION = (640, 480)
D435I_MOUNT_POS = (0.0576, 0.0175, 0.4199)  # in the torso frame
D435I_MOUNT_PITCH = 0.8308  # rad, camera looks forward and down

# Collision classes: the robot touches the world but not itself; world objects touch everything.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
SITE_GROUP = 5  # sites stay out of camera images (MuJoCo draws site groups 0–2 by default)
WORLD_CONTYPE, WORLD_CONAFFINITY = 1, 3

# Leg geometry used by the closed-form leg IK (metres): hip centre in the pelvis frame, thigh and shin
# lengths between joint centres, and the sole below the ankle centre.
HIP_OFFSET = (0.0, 0.1165, -0.1027)
THIGH_LENGTH = 0.33
SHIN_LENGTH = 0.30
SOLE_DEPTH = 0.053
STANDING_HEIGHT = -HIP_OFFSET[2] + THIGH_LENGTH + SHIN_LENGTH + SOLE_DEPTH  # pelvis height, straight legs


@dataclass(frozen=True)
class ServoGains:
    """Position servo of one joint group: stiffness, damping ratio, rotor inertia, dry friction."""

    kp: float  # N·m/rad
    armature: float  # kg·m²
    frictionloss: float = 0.1  # N·m
    dampratio: float = 1.0


# Stiffer than RL deployment gains on purpose: the default WBC plays a kinematic gait open loop.
GAINS: dict[str, ServoGains] = {
    "hip": ServoGains(350.0, 0.025),
    "knee": ServoGains(450.0, 0.035),
    "ankle": ServoGains(150.0, 0.01),
    "waist": ServoGains(300.0, 0.025),
    "shoulder": ServoGains(150.0, 0.01),
    "elbow": ServoGains(100.0, 0.01),
    "wrist_roll": ServoGains(50.0, 0.005, 0.05),
    "wrist": ServoGains(25.0, 0.005, 0.05),
    "finger": ServoGains(4.0, 0.002, 0.02),
}


def gains_for(joint: str) -> ServoGains:
    if "hand" in joint:
        return GAINS["finger"]
    if "wrist_roll" in joint:
        return GAINS["wrist_roll"]
    for key in ("hip", "knee", "ankle", "waist", "shoulder", "elbow", "wrist"):
        if key in joint:
            return GAINS[key]
    raise KeyError(joint)


_CAPSULE, _BOX, _SPHERE, _CYL, _ELLIPSOID = (
    mujoco.mjtGeom.mjGEOM_CAPSULE,
    mujoco.mjtGeom.mjGEOM_BOX,
    mujoco.mjtGeom.mjGEOM_SPHERE,
    mujoco.mjtGeom.mjGEOM_CYLINDER,
    mujoco.mjtGeom.mjGEOM_ELLIPSOID,
)
_DARK, _METAL, _RUBBER = [0.18, 0.18, 0.2, 1.0], [0.72, 0.73, 0.76, 1.0], [0.12, 0.12, 0.12, 1.0]


def _geom(body, name: str, gtype, mass: float, rgba, *, size=None, pos=None, fromto=None, friction=None):
    g = body.add_geom(name=name, type=gtype, rgba=rgba, mass=mass)
    if size is not None:
        g.size = list(size) + [0.0] * (3 - len(size))
    if pos is not None:
        g.pos = list(pos)
    if fromto is not None:
        g.fromto = list(fromto)
    g.contype, g.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
    if friction is not None:
        g.friction = list(friction)
    return g


def _joint(body, spec: JointSpec) -> None:
    gain = gains_for(spec.name)
    body.add_joint(
        name=spec.name,
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=list(spec.axis),
        range=[spec.lower, spec.upper],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        armature=gain.armature,
        frictionloss=gain.frictionloss,
        actfrcrange=[-spec.torque, spec.torque],
        actfrclimited=mujoco.mjtLimited.mjLIMITED_TRUE,
    )


def _build_leg(pelvis, side: str, js: dict[str, JointSpec]) -> None:
    s = 1.0 if side == "left" else -1.0
    hip_pitch = pelvis.add_body(name=f"{side}_hip_pitch_link", pos=[0.0, s * 0.0645, HIP_OFFSET[2]])
    _joint(hip_pitch, js[f"{side}_hip_pitch_joint"])
    _geom(hip_pitch, f"{side}_hip_pitch_geom", _CYL, 1.35, _DARK, size=(0.045, 0.022), pos=(0, s * 0.026, 0))
    hip_pitch.geoms[-1].quat = [np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0]  # cylinder axis along y
    # shifted only along the pitch axis, so pitch and roll axes intersect at the hip centre
    hip_roll = hip_pitch.add_body(name=f"{side}_hip_roll_link", pos=[0.0, s * (HIP_OFFSET[1] - 0.0645), 0.0])
    _joint(hip_roll, js[f"{side}_hip_roll_joint"])
    _geom(
        hip_roll,
        f"{side}_hip_roll_geom",
        _CAPSULE,
        1.52,
        _METAL,
        size=(0.045,),
        fromto=(0, 0, 0, 0, 0, -0.09),
    )
    hip_yaw = hip_roll.add_body(
        name=f"{side}_hip_yaw_link", pos=[0.0, 0.0, -0.12]
    )  # yaw axis through the hip
    _joint(hip_yaw, js[f"{side}_hip_yaw_joint"])
    thigh_end = -(THIGH_LENGTH - 0.12)
    _geom(
        hip_yaw,
        f"{side}_thigh_geom",
        _CAPSULE,
        1.70,
        _METAL,
        size=(0.05,),
        fromto=(0, 0, 0, 0, 0, thigh_end + 0.05),
    )
    knee = hip_yaw.add_body(name=f"{side}_knee_link", pos=[0.0, 0.0, thigh_end])
    _joint(knee, js[f"{side}_knee_joint"])
    _geom(knee, f"{side}_shin_geom", _CAPSULE, 1.93, _METAL, size=(0.04,), fromto=(0, 0, -0.03, 0, 0, -0.25))
    ankle_pitch = knee.add_body(name=f"{side}_ankle_pitch_link", pos=[0.0, 0.0, -SHIN_LENGTH])
    _joint(ankle_pitch, js[f"{side}_ankle_pitch_joint"])
    _geom(ankle_pitch, f"{side}_ankle_geom", _SPHERE, 0.074, _DARK, size=(0.02,))
    ankle_roll = ankle_pitch.add_body(name=f"{side}_ankle_roll_link")  # ankle axes intersect
    _joint(ankle_roll, js[f"{side}_ankle_roll_joint"])
    foot = _geom(
        ankle_roll,
        f"{side}_foot_geom",
        _BOX,
        0.608,
        _DARK,
        size=(0.10, 0.036, 0.014),
        pos=(0.03, 0.0, -(SOLE_DEPTH - 0.014)),
        friction=(1.0, 0.02, 0.002),
    )
    foot.priority = 1
    ankle_roll.add_site(
        name=f"{side}_foot", pos=[0.0, 0.0, -SOLE_DEPTH], size=[0.01, 0.01, 0.01], group=SITE_GROUP
    )


def _build_hand(wrist_yaw, side: str, js: dict[str, JointSpec]) -> None:
    s = 1.0 if side == "left" else -1.0
    p = f"{side}_hand"
    grip = (1.2, 0.03, 0.003)
    palm = _geom(
        wrist_yaw,
        f"{p}_palm_geom",
        _BOX,
        0.457,
        _DARK,
        size=(0.042, 0.013, 0.042),
        pos=(0.078, 0.0, 0.0),
        friction=grip,
    )
    palm.condim = 4
    # palm centre on the palm face, where a grasped object sits; the palm faces -y (left) / +y (right)
    wrist_yaw.add_site(
        name=f"{p}_palm", pos=[0.125, -s * 0.047, 0.0], size=[0.01, 0.01, 0.01], group=SITE_GROUP
    )
    thumb0 = wrist_yaw.add_body(name=f"{p}_thumb_0_link", pos=[0.067, s * 0.003, 0.0])
    _joint(thumb0, js[f"{p}_thumb_0_joint"])
    _geom(thumb0, f"{p}_thumb_0_geom", _SPHERE, 0.086, _DARK, size=(0.013,), pos=(0, -s * 0.008, 0))
    thumb1 = thumb0.add_body(name=f"{p}_thumb_1_link", pos=[-0.0025, -s * 0.0193, 0.0])
    _joint(thumb1, js[f"{p}_thumb_1_joint"])
    g = _geom(
        thumb1,
        f"{p}_thumb_1_geom",
        _CAPSULE,
        0.059,
        _RUBBER,
        size=(0.011,),
        fromto=(0, 0, 0, 0, -s * 0.040, 0),
        friction=grip,
    )
    g.condim = 4
    thumb2 = thumb1.add_body(name=f"{p}_thumb_2_link", pos=[0.0, -s * 0.0458, 0.0])
    _joint(thumb2, js[f"{p}_thumb_2_joint"])
    g = _geom(
        thumb2,
        f"{p}_thumb_2_geom",
        _CAPSULE,
        0.020,
        _RUBBER,
        size=(0.010,),
        fromto=(0, 0, 0, 0, -s * 0.036, 0),
        friction=grip,
    )
    g.condim = 4
    for finger, z in (("middle", -0.0285), ("index", 0.0285)):
        f0 = wrist_yaw.add_body(name=f"{p}_{finger}_0_link", pos=[0.1192, s * 0.0046, z])
        _joint(f0, js[f"{p}_{finger}_0_joint"])
        g = _geom(
            f0,
            f"{p}_{finger}_0_geom",
            _CAPSULE,
            0.059,
            _RUBBER,
            size=(0.011,),
            fromto=(0, 0, 0, 0.040, 0, 0),
            friction=grip,
        )
        g.condim = 4
        f1 = f0.add_body(name=f"{p}_{finger}_1_link", pos=[0.0458, 0.0, 0.0])
        _joint(f1, js[f"{p}_{finger}_1_joint"])
        g = _geom(
            f1,
            f"{p}_{finger}_1_geom",
            _CAPSULE,
            0.020,
            _RUBBER,
            size=(0.010,),
            fromto=(0, 0, 0, 0.036, 0, 0),
            friction=grip,
        )
        g.condim = 4


def _build_arm(torso, side: str, js: dict[str, JointSpec]) -> None:
    s = 1.0 if side == "left" else -1.0
    sp = torso.add_body(name=f"{side}_shoulder_pitch_link", pos=[0.0040, s * 0.1002, 0.2478])
    _joint(sp, js[f"{side}_shoulder_pitch_joint"])
    g = _geom(
        sp, f"{side}_shoulder_pitch_geom", _CYL, 0.718, _DARK, size=(0.033, 0.022), pos=(0, s * 0.03, -0.008)
    )
    g.quat = [np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0]
    sr = sp.add_body(name=f"{side}_shoulder_roll_link", pos=[0.0, s * 0.038, -0.0138])
    _joint(sr, js[f"{side}_shoulder_roll_joint"])
    _geom(
        sr,
        f"{side}_shoulder_roll_geom",
        _CAPSULE,
        0.643,
        _METAL,
        size=(0.033,),
        fromto=(0, 0, -0.015, 0, s * 0.006, -0.07),
    )
    sy = sr.add_body(name=f"{side}_shoulder_yaw_link", pos=[0.0, s * 0.0062, -0.1032])
    _joint(sy, js[f"{side}_shoulder_yaw_joint"])
    _geom(
        sy,
        f"{side}_upper_arm_geom",
        _CAPSULE,
        0.734,
        _METAL,
        size=(0.032,),
        fromto=(0, 0, 0.0, 0.012, 0, -0.06),
    )
    el = sy.add_body(name=f"{side}_elbow_link", pos=[0.0158, 0.0, -0.0805])
    _joint(el, js[f"{side}_elbow_joint"])
    _geom(
        el,
        f"{side}_forearm_geom",
        _CAPSULE,
        0.60,
        _METAL,
        size=(0.029,),
        fromto=(0.0, 0, 0, 0.085, 0, -0.009),
    )
    wr = el.add_body(name=f"{side}_wrist_roll_link", pos=[0.100, s * 0.0019, -0.010])
    _joint(wr, js[f"{side}_wrist_roll_joint"])
    g = _geom(wr, f"{side}_wrist_roll_geom", _CYL, 0.0854, _DARK, size=(0.026, 0.016), pos=(0.018, 0, 0))
    g.quat = [np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0]  # axis along x
    wp = wr.add_body(name=f"{side}_wrist_pitch_link", pos=[0.038, 0.0, 0.0])
    _joint(wp, js[f"{side}_wrist_pitch_joint"])
    _geom(wp, f"{side}_wrist_pitch_geom", _SPHERE, 0.484, _DARK, size=(0.028,), pos=(0.022, 0, 0))
    wy = wp.add_body(name=f"{side}_wrist_yaw_link", pos=[0.046, 0.0, 0.0])
    _joint(wy, js[f"{side}_wrist_yaw_joint"])
    _build_hand(wy, side, js)


def add_head_camera(torso, name: str = HEAD_CAMERA, fov_deg: tuple[float, float] = D435I_FOV_DEG):
    """A D435i-like camera on `torso` at the published mount; the field of view is set as intrinsics.

    MuJoCo cameras look along their -z axis with +y up: x_cam = -y_torso (image right), y_cam is the
    torso's up vector pitched forward by the mount angle.
    """
    p = D435I_MOUNT_PITCH
    cam = torso.add_camera(name=name, pos=list(D435I_MOUNT_POS))
    right, up = np.array([0.0, -1.0, 0.0]), np.array([np.sin(p), 0.0, np.cos(p)])
    mat = np.stack([right, up, np.cross(right, up)], axis=1)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.reshape(-1))
    cam.quat = quat.tolist()
    focal = 1.93e-3  # m; only the ratio to the sensor size matters
    tan_h, tan_v = (np.tan(np.radians(f) / 2.0) for f in fov_deg)
    cam.sensor_size = [2.0 * focal * tan_h, 2.0 * focal * tan_v]
    cam.focal_length = [focal, focal]
    cam.resolution = list(D435I_RESOLUTION)
    return cam


def add_robot(spec: mujoco.MjSpec, pos=(0.0, 0.0, 0.76), yaw: float = 0.0) -> None:
    """Add the G1 (a free-floating pelvis with its tree and the 43 servos) to `spec`'s world."""
    js = {j.name: j for j in ALL_JOINTS}
    pelvis = spec.worldbody.add_body(
        name="pelvis", pos=list(pos), quat=[np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    )
    pelvis.add_freejoint(name="floating_base_joint")
    _geom(pelvis, "pelvis_geom", _BOX, 3.813, _DARK, size=(0.065, 0.105, 0.055), pos=(0.0, 0.0, -0.06))
    pelvis.add_site(name="imu_in_pelvis", pos=[0.045, 0.0, -0.083], size=[0.01, 0.01, 0.01], group=SITE_GROUP)
    for side in ("left", "right"):
        _build_leg(pelvis, side, js)
    wy = pelvis.add_body(name="waist_yaw_link")
    _joint(wy, js["waist_yaw_joint"])
    _geom(wy, "waist_yaw_geom", _CYL, 0.214, _METAL, size=(0.05, 0.02), pos=(0, 0, 0.02))
    wr = wy.add_body(name="waist_roll_link", pos=[-0.0040, 0.0, 0.044])
    _joint(wr, js["waist_roll_joint"])
    _geom(wr, "waist_roll_geom", _SPHERE, 0.086, _METAL, size=(0.02,))
    torso = wr.add_body(name="torso_link")
    _joint(torso, js["waist_pitch_joint"])
    _geom(torso, "chest_geom", _BOX, 6.2, _METAL, size=(0.07, 0.105, 0.13), pos=(0.0, 0.0, 0.17))
    _geom(torso, "neck_geom", _CAPSULE, 0.6, _DARK, size=(0.035,), fromto=(0, 0, 0.30, 0, 0, 0.34))
    _geom(torso, "head_geom", _ELLIPSOID, 1.0, _DARK, size=(0.05, 0.068, 0.075), pos=(-0.005, 0.0, 0.405))
    torso.add_site(
        name="imu_in_torso", pos=[-0.0396, -0.0022, 0.1479], size=[0.01, 0.01, 0.01], group=SITE_GROUP
    )
    add_head_camera(torso)
    for side in ("left", "right"):
        _build_arm(torso, side, js)
    for j in ALL_JOINTS:
        add_position_servo(spec, j.name, j)


def add_position_servo(spec: mujoco.MjSpec, joint: str, js: JointSpec) -> None:
    gain = gains_for(js.name)
    act = spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=gain.kp, dampratio=gain.dampratio, inheritrange=True)
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.forcerange = [-js.torque, js.torque]


def standing_qpos(model: mujoco.MjModel, height: float | None = None) -> np.ndarray:
    """qpos0 with the default standing pose; the pelvis is placed so the soles touch z = 0."""
    from dexray.assets.g1.mapping import G1JointMap  # local: mapping imports this module's constants

    jmap = G1JointMap.from_model(model)
    qpos = model.qpos0.copy()
    pose = default_pose()
    qpos[jmap.qpos_adr] = [pose[n] for n in jmap.names]
    qpos[jmap.base_qpos_adr + 3 : jmap.base_qpos_adr + 7] = model.qpos0[
        jmap.base_qpos_adr + 3 : jmap.base_qpos_adr + 7
    ]
    if height is None:
        data = mujoco.MjData(model)
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        soles = [data.site_xpos[i][2] for i in jmap.foot_sites]
        qpos[jmap.base_qpos_adr + 2] -= min(soles)
    else:
        qpos[jmap.base_qpos_adr + 2] = height
    return qpos


def build_robot_spec(timestep: float = 0.004) -> mujoco.MjSpec:
    """A spec holding only the G1 and a floor (for unit tests and as a template)."""
    spec = mujoco.MjSpec()
    spec.modelname = MODEL_NAME
    spec.compiler.degree = False  # every angle here is in radians
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05], rgba=[0.5, 0.5, 0.5, 1.0]
    )
    spec.worldbody.geoms[-1].contype, spec.worldbody.geoms[-1].conaffinity = WORLD_CONTYPE, WORLD_CONAFFINITY
    spec.worldbody.add_light(pos=[0.0, 0.0, 3.0], dir=[0.0, 0.0, -1.0])
    add_robot(spec)
    return spec
