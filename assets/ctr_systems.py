"""Procedural MJCF builders for the Contact-Trust-Region systems (no downloads).

Each builder returns a :class:`dexray.planners.ctr.CqdcSystem` whose MuJoCo model has only explicit
``<pair>`` contacts (every geom has contype = conaffinity = 0), each with a margin large enough that
near contacts are reported, as the smoothed CQDC step needs (it exerts forces at a distance).

* ``planar_pushing``: a sphere (x, y slides) pushing a box (x, y, yaw) in the horizontal plane. Box
  5 kg, 0.2 m square; sphere radius 0.05 m; μ = 0.5; Kp = 100 N/m (the reference box-pushing set-up).
* ``iiwa_bimanual``: two planar 3-link arms (bases at y = ±0.406) with sphere collision geometry
  rotating a cylinder (r = 0.14 m, 1 kg) in SE(2). Kp = (800, 600, 200) per arm, μ = 0.5.
* ``allegro_hand``: a 16-dof Allegro-like hand (wrist fixed, palm up) with a free 6 cm cube (0.5 kg).
  A kinematic approximation from the published Allegro V4 link lengths; capsule links and sphere
  tips. Kp = 100 per joint (the reference Allegro set-up uses 100 throughout), μ = 1.0.
"""

from __future__ import annotations

import mujoco
import numpy as np

from dexray.planners.ctr.cqdc import CqdcParams, CqdcSystem

_FRICTION = "{mu} {mu} 0.005 0.0001 0.0001"


def _pair(g1: str, g2: str, margin: float, mu: float) -> str:
    return f'<pair geom1="{g1}" geom2="{g2}" margin="{margin}" friction="{_FRICTION.format(mu=mu)}"/>'


# ---- planar pushing ------------------------------------------------------------------------------
PUSH_BOX_HALF = 0.1
PUSH_SPHERE_R = 0.05


def planar_pushing_xml(margin: float = 0.25, mu: float = 0.5) -> str:
    b, r = PUSH_BOX_HALF, PUSH_SPHERE_R
    return f"""
<mujoco model="ctr_planar_pushing">
  <compiler angle="radian"/>
  <option gravity="0 0 -9.81" timestep="0.01"/>
  <worldbody>
    <body name="box">
      <joint name="box_x" type="slide" axis="1 0 0"/>
      <joint name="box_y" type="slide" axis="0 1 0"/>
      <joint name="box_yaw" type="hinge" axis="0 0 1"/>
      <geom name="box" type="box" size="{b} {b} 0.05" mass="5" contype="0" conaffinity="0" rgba=".8 .5 .2 1"/>
    </body>
    <body name="pusher">
      <joint name="pusher_x" type="slide" axis="1 0 0"/>
      <joint name="pusher_y" type="slide" axis="0 1 0"/>
      <geom name="pusher" type="sphere" size="{r}" mass="1" contype="0" conaffinity="0" rgba=".2 .4 .8 1"/>
    </body>
  </worldbody>
  <contact>{_pair("pusher", "box", margin, mu)}</contact>
</mujoco>"""


def planar_pushing(params: CqdcParams | None = None, margin: float = 0.25, mu: float = 0.5) -> CqdcSystem:
    """q = (box_x, box_y, box_yaw, pusher_x, pusher_y); u = pusher position command (2)."""
    model = mujoco.MjModel.from_xml_string(planar_pushing_xml(margin, mu))
    return CqdcSystem(
        model,
        ["pusher_x", "pusher_y"],
        kp=[100.0, 100.0],
        params=params or CqdcParams(h=0.1),
        planar_axis=[0, 0, 1],
        name="planar_pushing",
    )


# ---- IiwaBimanual (planar) -------------------------------------------------------------------------
BIMANUAL_BASE_Y = 0.406
BIMANUAL_LINKS = (0.40, 0.40, 0.20)  # link lengths (shoulder→elbow, elbow→wrist, wrist→tip)
# collision spheres per link: (position along the link as a fraction, radius)
BIMANUAL_SPHERES = (
    ((0.25, 0.06), (0.5, 0.06), (0.75, 0.06), (1.0, 0.06)),
    ((0.25, 0.05), (0.5, 0.05), (0.75, 0.05), (1.0, 0.05)),
    ((0.33, 0.04), (0.66, 0.04), (1.0, 0.04)),
)
CYLINDER_R = 0.14


def _planar_arm(prefix: str, base_y: float, side: float) -> tuple[str, list[str]]:
    bodies, geoms = [], []
    close = ""
    for k, (length, spheres) in enumerate(zip(BIMANUAL_LINKS, BIMANUAL_SPHERES)):
        pos = f"0 {base_y} 0" if k == 0 else f"{BIMANUAL_LINKS[k - 1]} 0 0"
        body = f'<body name="{prefix}_link{k + 1}" pos="{pos}">'
        body += f'<joint name="{prefix}_j{k + 1}" type="hinge" axis="0 0 1"/>'
        body += (
            f'<geom name="{prefix}_l{k + 1}_vis" type="capsule" fromto="0 0 0 {length} 0 0" size="0.02" '
            f'contype="0" conaffinity="0" mass="{2.0 / (k + 1)}" rgba=".6 .6 .7 .4"/>'
        )
        for j, (frac, r) in enumerate(spheres):
            g = f"{prefix}_s{k + 1}{j}"
            geoms.append(g)
            body += (
                f'<geom name="{g}" type="sphere" pos="{frac * length} 0 0" size="{r}" mass="0" '
                f'contype="0" conaffinity="0" rgba=".9 .6 .2 1"/>'
            )
        bodies.append(body)
        close += "</body>"
    return "".join(bodies) + close, geoms


def iiwa_bimanual_xml(margin: float = 0.1, mu: float = 0.5) -> str:
    left, lg = _planar_arm("left", BIMANUAL_BASE_Y, 1.0)
    right, rg = _planar_arm("right", -BIMANUAL_BASE_Y, -1.0)
    pairs = "".join(_pair(g, "cylinder", margin, mu) for g in lg + rg)
    return f"""
<mujoco model="ctr_iiwa_bimanual">
  <compiler angle="radian"/>
  <option gravity="0 0 -9.81" timestep="0.005"/>
  <worldbody>
    <body name="cylinder">
      <joint name="cyl_x" type="slide" axis="1 0 0"/>
      <joint name="cyl_y" type="slide" axis="0 1 0"/>
      <joint name="cyl_yaw" type="hinge" axis="0 0 1"/>
      <geom name="cylinder" type="cylinder" size="{CYLINDER_R} 0.25" mass="1" contype="0" conaffinity="0"
            rgba=".3 .7 .3 1"/>
      <geom name="cylinder_mark" type="box" pos="{CYLINDER_R * 0.6} 0 0.25" size="0.04 0.01 0.005" mass="0"
            contype="0" conaffinity="0" rgba="0 0 0 1"/>
    </body>
    {left}
    {right}
  </worldbody>
  <contact>{pairs}</contact>
</mujoco>"""


# A configuration with both arms wrapped around the cylinder at (0.65, 0, 0) (near contact).
BIMANUAL_Q0 = np.array([0.65, 0.0, 0.0, -0.2, -0.2, -0.6, 0.2, 0.2, 0.6])


def iiwa_bimanual(params: CqdcParams | None = None, margin: float = 0.1, mu: float = 0.5) -> CqdcSystem:
    """q = (cyl_x, cyl_y, cyl_yaw, left j1..j3, right j1..j3); u = the six joint commands."""
    model = mujoco.MjModel.from_xml_string(iiwa_bimanual_xml(margin, mu))
    joints = [f"{s}_j{k}" for s in ("left", "right") for k in (1, 2, 3)]
    return CqdcSystem(
        model,
        joints,
        kp=[800.0, 600.0, 200.0] * 2,
        params=params or CqdcParams(h=0.05),
        planar_axis=[0, 0, 1],
        name="iiwa_bimanual",
    )


# ---- Allegro hand (16 dof, wrist fixed, palm up) + 6 cm cube -------------------------------------------
# Kinematic approximation of the Allegro Hand V4 (right hand) from its published link lengths: fingers
# (index, middle, ring) = abduction offset 0.0164, proximal 0.054, medial 0.0384, distal 0.0267 (plus the
# tip); thumb = 0.0177, 0.0514, 0.0423, distal + tip. The palm faces up (+z), fingers point along +x and
# flex towards +z; the thumb sits on the −y side. Joint ranges are the V4 ones.
ALLEGRO_FINGER_Y = {"index": -0.0435, "middle": 0.0, "ring": 0.0435}
ALLEGRO_FINGER_LINKS = (0.054, 0.0384, 0.0267)
ALLEGRO_THUMB_LINKS = (0.0514, 0.0423, 0.0267)
ALLEGRO_FINGER_RANGE = ((-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618))
ALLEGRO_THUMB_RANGE = ((0.263, 1.396), (-0.105, 1.163), (-0.189, 1.644), (-0.162, 1.719))
ALLEGRO_TIP_R = 0.012
CUBE_HALF = 0.03
ALLEGRO_PALM = (0.05, 0.048, 0.01)  # half sizes; top surface at z = 0


def _along(direction: tuple[int, int, int], length: float) -> str:
    return " ".join(str(c * length) if c else "0" for c in direction)


def _allegro_chain(
    name: str,
    base: str,
    base_axis: str,
    offset: str,
    flex_axes: tuple[str, str, str],
    direction: tuple[int, int, int],
    ranges,
    links: tuple[float, float, float],
) -> tuple[str, list[str]]:
    """One digit: a base joint (abduction, or the thumb's rotation) at ``base``, then three capsule links
    along ``direction`` on ``flex_axes`` and a sphere tip; returns the MJCF and the contact geoms."""
    g = [f"{name}_prox", f"{name}_med", f"{name}_dist", f"{name}_tip"]
    cap = 'type="capsule" contype="0" conaffinity="0" rgba=".2 .2 .2 1"'
    sizes, masses = (0.012, 0.011, 0.011), (0.05, 0.03, 0.02)
    inner = (
        f'<geom name="{g[3]}" type="sphere" pos="{_along(direction, links[2])}" size="{ALLEGRO_TIP_R}" '
        f'mass="0.01" contype="0" conaffinity="0" rgba=".9 .9 .9 1"/>'
    )
    for k in (2, 1, 0):  # innermost link first, each wrapped by its parent
        length = links[k] * (0.5 if k == 2 else 1.0)  # the distal capsule is half, the tip sphere ends it
        pos = offset if k == 0 else _along(direction, links[k - 1])
        inner = (
            f'<body name="{name}_l{k + 1}" pos="{pos}">'
            f'<joint name="{name}_j{k + 1}" type="hinge" axis="{flex_axes[k]}" range="{ranges[k + 1][0]} '
            f'{ranges[k + 1][1]}"/>'
            f'<geom name="{g[k]}" {cap} fromto="0 0 0 {_along(direction, length)}" size="{sizes[k]}" '
            f'mass="{masses[k]}"/>{inner}</body>'
        )
    xml = (
        f'<body name="{name}_base" pos="{base}">'
        f'<joint name="{name}_j0" type="hinge" axis="{base_axis}" range="{ranges[0][0]} {ranges[0][1]}"/>'
        f'<geom type="sphere" size="0.005" mass="0.01" contype="0" conaffinity="0"/>{inner}</body>'
    )
    return xml, g


def _allegro_finger(name: str, y: float) -> tuple[str, list[str]]:
    """Index, middle or ring: abduction about z, then flexion about −y, links along +x."""
    return _allegro_chain(
        name,
        f"{ALLEGRO_PALM[0]} {y} 0.012",
        "0 0 1",
        "0.0164 0 0",
        ("0 -1 0",) * 3,
        (1, 0, 0),
        ALLEGRO_FINGER_RANGE,
        ALLEGRO_FINGER_LINKS,
    )


def _allegro_thumb() -> tuple[str, list[str]]:
    """The thumb on the −y side: rotation about −x, a yaw about z, then flexion about −x, links along −y."""
    return _allegro_chain(
        "thumb",
        f"-0.02 {-ALLEGRO_PALM[1]} 0.0",
        "-1 0 0",
        "0 -0.0177 0",
        ("0 0 1", "-1 0 0", "-1 0 0"),
        (0, -1, 0),
        ALLEGRO_THUMB_RANGE,
        ALLEGRO_THUMB_LINKS,
    )


ALLEGRO_JOINTS = [f"{f}_j{k}" for f in ("index", "middle", "ring", "thumb") for k in range(4)]


def _cube_on_palm_xml(model: str, bodies: str, pairs: str, palm_rgba: str | None = None) -> str:
    """The Allegro scenes' common world: a palm box, the 6 cm cube on a free joint, and ``bodies`` (fingers
    or fingertip spheres); collisions only through the explicit contact ``pairs``."""
    px, py, pz = ALLEGRO_PALM
    rgba = f' rgba="{palm_rgba}"' if palm_rgba else ""
    return f"""
<mujoco model="{model}">
  <compiler angle="radian"/>
  <option gravity="0 0 -10" timestep="0.002"/>
  <worldbody>
    <geom name="palm" type="box" pos="0 0 {-pz}" size="{px} {py} {pz}" contype="0" conaffinity="0"{rgba}/>
    {bodies}
    <body name="cube" pos="0 0 {CUBE_HALF}">
      <freejoint name="cube"/>
      <geom name="cube" type="box" size="{CUBE_HALF} {CUBE_HALF} {CUBE_HALF}" mass="0.5" contype="0"
            conaffinity="0" rgba=".8 .2 .2 1"/>
    </body>
  </worldbody>
  <contact>{pairs}</contact>
</mujoco>"""


def allegro_hand_xml(margin: float = 0.02, mu: float = 1.0, tip_only: bool = False) -> str:
    fingers, geoms = [], []
    for name, y in ALLEGRO_FINGER_Y.items():
        x, g = _allegro_finger(name, y)
        fingers.append(x)
        geoms += g
    x, g = _allegro_thumb()
    fingers.append(x)
    geoms += g
    if tip_only:
        geoms = [g for g in geoms if g.endswith("_tip")]
    pairs = "".join(_pair(g, "cube", margin, mu) for g in geoms) + _pair("palm", "cube", margin, mu)
    return _cube_on_palm_xml("ctr_allegro_cube", "".join(fingers), pairs, palm_rgba=".3 .3 .3 1")


def allegro_hand(
    params: CqdcParams | None = None, margin: float = 0.02, mu: float = 1.0, tip_only: bool = False
) -> CqdcSystem:
    """q = (cube pos (3), cube quat (4), 16 joints); u = the 16 joint commands. Kp = 100."""
    model = mujoco.MjModel.from_xml_string(allegro_hand_xml(margin, mu, tip_only))
    return CqdcSystem(
        model,
        ALLEGRO_JOINTS,
        kp=100.0,
        params=params or CqdcParams(h=0.1),
        name="allegro_hand",
    )


def allegro_q0(system: CqdcSystem) -> np.ndarray:
    """The cube resting on the palm (2 mm gap) with the four fingertips 1–2 mm from its top edges."""
    m = system.model
    q = m.qpos0.copy()
    joints = {
        "index": (0.0, 1.317, 1.24, 1.519),
        "middle": (0.0, 1.08, 1.375, 1.48),
        "ring": (0.0, 1.349, 1.184, 1.598),
        "thumb": (0.777, 0.041, 1.61, 1.256),
    }
    for f, vals in joints.items():
        for k, val in enumerate(vals):
            q[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{f}_j{k}")]] = val
    a = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "cube")]
    q[a : a + 7] = (0.0, 0.0, CUBE_HALF + 0.002, 1.0, 0.0, 0.0, 0.0)
    return q


# ---- Allegro reduced model: the palm, the cube and four free fingertip spheres -------------------------
ALLEGRO_FINGERS = ("index", "middle", "ring", "thumb")
REDUCED_TIP_KP = 2000.0  # N/m per axis ≈ joint Kp 100 / (0.07 m lever)² / 0.7, a fingertip's stiffness


def allegro_reduced_xml(margin: float = 0.02, mu: float = 1.0) -> str:
    tips = []
    for f in ALLEGRO_FINGERS:
        tips.append(f"""
    <body name="{f}_sphere">
      <joint name="{f}_x" type="slide" axis="1 0 0"/>
      <joint name="{f}_y" type="slide" axis="0 1 0"/>
      <joint name="{f}_z" type="slide" axis="0 0 1"/>
      <geom name="{f}_tip" type="sphere" size="{ALLEGRO_TIP_R}" mass="0.01" contype="0" conaffinity="0"
            rgba=".9 .9 .9 1"/>
    </body>""")
    pairs = "".join(_pair(f"{f}_tip", "cube", margin, mu) for f in ALLEGRO_FINGERS)
    pairs += _pair("palm", "cube", margin, mu)
    return _cube_on_palm_xml("ctr_allegro_reduced", "".join(tips), pairs)


def allegro_reduced(params: CqdcParams | None = None, margin: float = 0.02, mu: float = 1.0) -> CqdcSystem:
    """The 4-sphere reduced model of the Allegro hand (Section 7): q = (12 fingertip world coordinates,
    cube pos (3), quat (4)); u = the fingertip position commands (12), Cartesian stiffness per axis."""
    model = mujoco.MjModel.from_xml_string(allegro_reduced_xml(margin, mu))
    joints = [f"{f}_{a}" for f in ALLEGRO_FINGERS for a in "xyz"]
    return CqdcSystem(
        model, joints, kp=REDUCED_TIP_KP, params=params or CqdcParams(h=0.1), name="allegro_reduced"
    )
