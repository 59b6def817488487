"""The four hands of the Lightning Grasp experiments, built from their published kinematics.

Sources (read for numbers, not copied): joint origins, axes and limits and link lengths come from the public
URDFs of each hand — Allegro v4 right (``allegro_hand_description_right.urdf``, SimLab/Wonik), LEAP right
(LEAP_Hand_Sim ``robot.urdf`` and dex-urdf ``leap_hand_right.urdf``, which adds the fingertip points), Shadow
E3M5 right in the 22-DoF form used by DexGraspNet and Lightning Grasp (wrist removed), and the ROBEL D'Claw
(dex-urdf ``dclaw_gripper.urdf``). Collision geometry is primitives: the published collision boxes where the
URDF has them (Allegro, LEAP, D'Claw), capsules sized to the links elsewhere (Shadow), and rounded tips in
place of the tip meshes. Every geom is both the collision shape and, in another group, the rendered shape.

Hand frames are the published base frames, so each hand's canonical object box (in its config) reads in the
same coordinates as the reference implementation's:
- Allegro ``palm`` (URDF ``base_link``): fingers along +z, palm faces +x, index finger at +y.
- LEAP ``palm`` (dex-urdf ``base``): fingers along +z, palm faces +x, thumb out along +y at q = 0.
- Shadow ``palm``: fingers along +z, palm faces -y, first finger at +x.
- D'Claw ``base`` (``base_link``): fingers along +x, 120° apart about x.

Each ``build_*`` returns a :class:`HandBuilder`; ``HAND_BUILDERS`` maps names to them.
"""

from __future__ import annotations

import numpy as np

from dexray.assets.hands.builder import HandBuilder, Joint, axis_angle, frame, rpy_to_mat

PI_2 = np.pi / 2


# ---------------------------------------------------------------------------------------------------
# Allegro v4, right hand. Link boxes 19.6 mm (palm normal) × 27.5 mm (width); fingertip spheres r = 12 mm.
# ---------------------------------------------------------------------------------------------------
ALLEGRO_FINGER = {  # name: (first joint index, origin xyz, origin roll)
    "index": (0, (0.0, 0.0435, -0.001542), -0.08726646255),
    "middle": (4, (0.0, 0.0, 0.0007), 0.0),
    "ring": (8, (0.0, -0.0435, -0.001542), 0.08726646255),
}
ALLEGRO_LIMITS = [(-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618)]
ALLEGRO_THUMB_LIMITS = [(0.263, 1.396), (-0.105, 1.163), (-0.189, 1.644), (-0.162, 1.719)]
ALLEGRO_LEN = [0.0164, 0.054, 0.0384, 0.0267]  # link_0 … link_3 (link_3 to the tip sphere's centre)
ALLEGRO_THUMB_LEN = [0.0177, 0.0514, 0.0423]  # link_13 … link_15
ALLEGRO_TIP_R = 0.012
ALLEGRO_MASS = [0.0119, 0.065, 0.0355, 0.0264]
ALLEGRO_THUMB_MASS = [0.0176, 0.0119, 0.038, 0.0556]


def build_allegro() -> HandBuilder:
    b = HandBuilder("allegro", "palm", kp=3.0, kv=0.05)
    b.links["palm"].mass = 0.4154
    b.geom("palm", "box", (0.0204, 0.0565, 0.0475), pos=(-0.0093, 0.0, -0.0475), material="palm")
    hx, hy = 0.0098, 0.01375

    def phalanx(link: str, length: float, knuckle: bool) -> None:
        b.geom(link, "box", (hx, hy, length / 2), pos=(0, 0, length / 2))
        if knuckle:  # fills the wedge a flexed box joint leaves open, as the real rounded links do
            b.geom(link, "cylinder", (hx * 0.999, hy * 0.999), rpy=(PI_2, 0, 0))

    for finger, (j0, xyz, roll) in ALLEGRO_FINGER.items():
        parent = "palm"
        for k in range(4):
            j = j0 + k
            axis = (0, 0, 1) if k == 0 else (0, 1, 0)
            origin = {"xyz": xyz, "rpy": (roll, 0, 0)} if k == 0 else {"xyz": (0, 0, ALLEGRO_LEN[k - 1])}
            b.add_link(
                f"link_{j}",
                parent,
                joint=Joint(f"joint_{j}", axis, ALLEGRO_LIMITS[k]),
                mass=ALLEGRO_MASS[k],
                **origin,
            )
            phalanx(f"link_{j}", ALLEGRO_LEN[k], knuckle=k >= 1)
            parent = f"link_{j}"
        b.geom(parent, "sphere", (ALLEGRO_TIP_R,), pos=(0, 0, ALLEGRO_LEN[3]), material="pad")
        b.site(parent, f"{finger}_tip", (0, 0, ALLEGRO_LEN[3] + ALLEGRO_TIP_R))

    b.add_link(
        "link_12",
        "palm",
        xyz=(-0.0182, 0.019333, -0.045987),
        rpy=(0, -1.65806278845, -1.5707963259),
        joint=Joint("joint_12", (-1, 0, 0), ALLEGRO_THUMB_LIMITS[0]),
        mass=ALLEGRO_THUMB_MASS[0],
    )
    b.geom("link_12", "box", (0.0179, 0.017, 0.02275), pos=(0.0091, -0.009, 0.0145), material="motor")
    b.add_link(
        "link_13",
        "link_12",
        xyz=(-0.027, 0.005, 0.0399),
        joint=Joint("joint_13", (0, 0, 1), ALLEGRO_THUMB_LIMITS[1]),
        mass=ALLEGRO_THUMB_MASS[1],
    )
    phalanx("link_13", ALLEGRO_THUMB_LEN[0], knuckle=False)
    parent = "link_13"
    for k in (1, 2):
        j = 13 + k
        b.add_link(
            f"link_{j}",
            parent,
            xyz=(0, 0, ALLEGRO_THUMB_LEN[k - 1]),
            joint=Joint(f"joint_{j}", (0, 1, 0), ALLEGRO_THUMB_LIMITS[k + 1]),
            mass=ALLEGRO_THUMB_MASS[k + 1],
        )
        phalanx(f"link_{j}", ALLEGRO_THUMB_LEN[k], knuckle=True)
        parent = f"link_{j}"
    b.geom("link_15", "sphere", (ALLEGRO_TIP_R,), pos=(0, 0, ALLEGRO_THUMB_LEN[2]), material="pad")
    b.site("link_15", "thumb_tip", (0, 0, ALLEGRO_THUMB_LEN[2] + ALLEGRO_TIP_R))
    # the thumb's rotator sits inside the palm's back corner by design
    b.exclude("palm", "link_13")
    return b


# ---------------------------------------------------------------------------------------------------
# LEAP hand, right. Chains and collision boxes of LEAP_Hand_Sim / dex-urdf; the tip meshes are replaced
# by a box with a half-cylinder end reaching the published fingertip points.
# ---------------------------------------------------------------------------------------------------
LEAP_BASE = frame((0.0, 0.038, 0.098), (0.0, -PI_2, 0.0))  # dex-urdf base → palm_lower
LEAP_FINGERS = {
    "if": (-0.0070, 0.0230, -0.0187),
    "mf": (-0.0071, -0.0224, -0.0187),
    "rf": (-0.00709, -0.0678, -0.0187),
}
LEAP_LIMITS = {"mcp": (-0.314, 2.23), "rot": (-1.047, 1.047), "pip": (-0.506, 1.885), "dip": (-0.366, 2.042)}
LEAP_THUMB_LIMITS = {
    "cmc": (-0.349, 2.094),
    "axl": (-0.47, 2.443),
    "mcp": (-1.20, 1.90),
    "ipl": (-1.34, 1.88),
}
LEAP_PALM_BOXES = [  # (centre, rpy, size) in palm_lower
    ((-0.009, 0.008, -0.011), (0, 0, 0), (0.022, 0.026, 0.034)),
    ((-0.009, -0.037, -0.011), (0, 0, 0), (0.022, 0.026, 0.034)),
    ((-0.009, -0.082, -0.011), (0, 0, 0), (0.022, 0.026, 0.034)),
    ((-0.066, -0.078, -0.0115), (0, 0, -0.2967), (0.058, 0.02, 0.046)),
    ((-0.03, -0.035, -0.003), (0, 0, 0), (0.02, 0.12, 0.03)),
    ((-0.032, -0.035, -0.024), (0, 0.785, 0), (0.01, 0.12, 0.02)),
    ((-0.048, -0.033, -0.0115), (0, 0, 0), (0.024, 0.116, 0.046)),
    ((-0.078, -0.053, -0.0115), (0, 0, 0), (0.044, 0.052, 0.046)),
    ((-0.098, -0.009, -0.006), (0, 0, 0), (0.004, 0.036, 0.034)),
    ((-0.078, -0.003, 0.01), (0, 0, 0), (0.044, 0.056, 0.004)),
]
LEAP_BS_BOXES = [  # mcp_joint link (the MCP-abduction motor and its bracket)
    ((0, 0.018, 0.0147), (0.02, 0.006, 0.034)),
    ((-0.027, 0.042, 0.015), (0.028, 0.04, 0.02)),
    ((-0.0262, 0.02, 0.0146), (0.034, 0.006, 0.02)),
    ((-0.0295, 0.035, 0.029), (0.02, 0.024, 0.008)),
    ((0, 0.005, 0.03), (0.014, 0.02, 0.004)),
    ((0, 0.005, -0.001), (0.014, 0.02, 0.004)),
]
LEAP_PX_BOXES = [((0.0075, -0.0002, -0.011), (0.034, 0.026, 0.022))]
LEAP_MD_BOXES = [
    ((0, -0.02, 0.015), (0.016, 0.006, 0.026)),
    ((0, -0.016, 0.015), (0.02, 0.004, 0.034)),
    ((0, -0.0045, 0.03), (0.014, 0.02, 0.004)),
    ((0, -0.0045, 0), (0.014, 0.02, 0.004)),
    ((0.0075, -0.035, 0.015), (0.034, 0.022, 0.026)),
]
LEAP_DS_BOXES = [
    ((0, -0.017, 0.015), (0.02, 0.006, 0.03)),
    ((0, -0.006, 0.03), (0.014, 0.022, 0.004)),
    ((0, -0.006, -0.001), (0.014, 0.022, 0.004)),
]
LEAP_TIP = (0.0, -0.048, 0.015)  # fingertip point in the distal link (dex-urdf index_tip_head)
LEAP_THUMB_TIP = (0.0, -0.060, -0.015)
LEAP_TH_MP_BOXES = [((-0.0075, -0.0002, -0.011), (0.034, 0.026, 0.022))]
LEAP_TH_BS_BOXES = [
    ((0, 0, -0.0015), (0.018, 0.033, 0.004)),
    ((0, -0.015, -0.013), (0.014, 0.004, 0.02)),
    ((0, 0.015, -0.013), (0.014, 0.004, 0.02)),
]
LEAP_TH_PX_BOXES = [
    ((0, 0.0105, -0.014), (0.02, 0.04, 0.024)),
    ((0, 0.031, -0.015), (0.02, 0.004, 0.032)),
    ((0, 0.042, 0.001), (0.014, 0.02, 0.004)),
    ((0, 0.042, -0.029), (0.014, 0.02, 0.004)),
    ((-0.0135, 0.0175, -0.011656), (0.01, 0.024, 0.018)),
]
LEAP_TH_DS_BOXES = [
    ((0, -0.0085, -0.015), (0.02, 0.036, 0.024)),
    ((0, -0.029, -0.014), (0.02, 0.004, 0.03)),
    ((0.015, -0.0175, -0.0115), (0.008, 0.024, 0.018)),
]


def build_leap() -> HandBuilder:
    b = HandBuilder("leap", "palm", kp=3.0, kv=0.05)
    b.links["palm"].mass = 0.237
    for c, rpy, size in LEAP_PALM_BOXES:
        t = LEAP_BASE @ frame(c, rpy)
        b.geom(
            "palm", "box", np.asarray(size) / 2, pos=t[:3, 3], rot=t[:3, :3], in_hand=True, material="palm"
        )

    def boxes(link: str, spec, material: str = "link") -> None:
        for c, size in spec:
            b.geom(link, "box", np.asarray(size) / 2, pos=c, material=material)

    def tip(link: str, point, width_axis: int) -> None:
        """A pad box and a half-cylinder end, 20 mm thick and 24 mm wide, ending at ``point`` (the published
        fingertip point); ``width_axis`` is the hand-frame axis along the finger's joint axes at q = 0."""
        p = b.point(link, point)
        along = p - b.anchor(link)
        along[width_axis] = 0.0
        along /= np.linalg.norm(along)
        end = p - 0.010 * along
        start = end - 0.020 * along
        half = np.full(3, 0.010)
        half[width_axis] = 0.012
        b.geom(link, "box", half, pos=(start + end) / 2, in_hand=True, material="pad")
        offset = np.zeros(3)
        offset[width_axis] = 0.012
        b.cylinder_between(link, end - offset, end + offset, 0.010, material="pad")

    for f, xyz in LEAP_FINGERS.items():
        b.add_link(
            f"{f}_bs",
            "palm",
            origin=LEAP_BASE @ frame(xyz, (PI_2, PI_2, 0)),
            joint=Joint(f"{f}_mcp", (0, 0, -1), LEAP_LIMITS["mcp"]),
            mass=0.044,
        )
        boxes(f"{f}_bs", LEAP_BS_BOXES, "motor")
        b.add_link(
            f"{f}_px",
            f"{f}_bs",
            xyz=(-0.0122, 0.0381, 0.0145),
            rpy=(-PI_2, 0, PI_2),
            joint=Joint(f"{f}_rot", (0, 0, -1), LEAP_LIMITS["rot"]),
            mass=0.032,
        )
        boxes(f"{f}_px", LEAP_PX_BOXES, "motor")
        b.add_link(
            f"{f}_md",
            f"{f}_px",
            xyz=(0.015, 0.0143, -0.013),
            rpy=(PI_2, -PI_2, 0),
            joint=Joint(f"{f}_pip", (0, 0, -1), LEAP_LIMITS["pip"]),
            mass=0.037,
        )
        boxes(f"{f}_md", LEAP_MD_BOXES, "motor")
        b.add_link(
            f"{f}_ds",
            f"{f}_md",
            xyz=(0, -0.0361, 0.0002),
            joint=Joint(f"{f}_dip", (0, 0, -1), LEAP_LIMITS["dip"]),
            mass=0.016 + 0.012,
        )
        boxes(f"{f}_ds", LEAP_DS_BOXES)
        tip(f"{f}_ds", LEAP_TIP, width_axis=1)
        b.site(f"{f}_ds", {"if": "index", "mf": "middle", "rf": "ring"}[f] + "_tip", LEAP_TIP)

    b.add_link(
        "th_mp",
        "palm",
        origin=LEAP_BASE @ frame((-0.0693, -0.0012, -0.0216), (0, PI_2, 0)),
        joint=Joint("th_cmc", (0, 0, -1), LEAP_THUMB_LIMITS["cmc"]),
        mass=0.032,
    )
    boxes("th_mp", LEAP_TH_MP_BOXES, "motor")
    b.add_link(
        "th_bs",
        "th_mp",
        xyz=(0, 0.0143, -0.013),
        rpy=(PI_2, -PI_2, 0),
        joint=Joint("th_axl", (0, 0, -1), LEAP_THUMB_LIMITS["axl"]),
        mass=0.003,
    )
    boxes("th_bs", LEAP_TH_BS_BOXES)
    b.add_link(
        "th_px",
        "th_bs",
        xyz=(0, 0.0145, -0.017),
        rpy=(-PI_2, 0, 0),
        joint=Joint("th_mcp", (0, 0, -1), LEAP_THUMB_LIMITS["mcp"]),
        mass=0.038,
    )
    boxes("th_px", LEAP_TH_PX_BOXES, "motor")
    b.add_link(
        "th_ds",
        "th_px",
        xyz=(0, 0.0466, 0.0002),
        rpy=(0, 0, np.pi),
        joint=Joint("th_ipl", (0, 0, -1), LEAP_THUMB_LIMITS["ipl"]),
        mass=0.049,
    )
    boxes("th_ds", LEAP_TH_DS_BOXES)
    tip("th_ds", LEAP_THUMB_TIP, width_axis=0)
    b.site("th_ds", "thumb_tip", LEAP_THUMB_TIP)
    # the thumb's CMC bracket grazes the palm shell (≈ 1 mm) at the top of th_cmc's range
    b.exclude("palm", "th_bs")
    return b


# ---------------------------------------------------------------------------------------------------
# Shadow Dexterous Hand E3M5, right, 22 DoF (no wrist). Capsules: proximal r 9.5 mm, middle 9 mm, distal
# 8.5 mm; thumb 11 / 10.5 / 9.5 mm. Distal joints J1 are independent actuated joints (see the config).
# ---------------------------------------------------------------------------------------------------
SHADOW_KNUCKLES = {
    "ff": ((0.033, 0, 0.095), (0, -1, 0)),
    "mf": ((0.011, 0, 0.099), (0, -1, 0)),
    "rf": ((-0.011, 0, 0.095), (0, 1, 0)),
}
SHADOW_LEN = (0.045, 0.025, 0.026)  # proximal, middle, distal (J1 to the tip)
SHADOW_R = (0.0095, 0.009, 0.0085)
SHADOW_J3 = (-0.261799387799, 1.57079632679)
SHADOW_J21 = (0.0, 1.57079632679)
SHADOW_J4 = (-0.349065850399, 0.349065850399)
SHADOW_THUMB_LEN = (0.038, 0.032, 0.0275)
SHADOW_THUMB_R = (0.011, 0.0105, 0.0095)


def build_shadow() -> HandBuilder:
    b = HandBuilder("shadow", "palm", kp=2.0, kv=0.05)
    b.links["palm"].mass = 0.3
    b.box("palm", (-0.022, -0.012, 0.0), (0.043, 0.012, 0.086), material="palm")
    b.box("palm", (0.021, -0.022, -0.003), (0.042, 0.005, 0.013), material="palm")  # thenar pad
    b.geom(
        "palm",
        "box",
        (0.011, 0.0025, 0.016),
        pos=(0.0125, -0.015, 0.013),
        rpy=(0, 0, -0.48),
        in_hand=True,
        material="palm",
    )

    def finger(prefix: str, parent: str, knuckle_xyz, j4_axis, knuckle_origin=None) -> None:
        origin = {"xyz": knuckle_xyz} if knuckle_origin is None else {"origin": knuckle_origin}
        up = prefix.upper()
        b.add_link(
            f"{prefix}knuckle", parent, joint=Joint(f"{up}J4", j4_axis, SHADOW_J4), mass=0.008, **origin
        )
        b.add_link(
            f"{prefix}proximal", f"{prefix}knuckle", joint=Joint(f"{up}J3", (1, 0, 0), SHADOW_J3), mass=0.03
        )
        b.add_link(
            f"{prefix}middle",
            f"{prefix}proximal",
            xyz=(0, 0, SHADOW_LEN[0]),
            joint=Joint(f"{up}J2", (1, 0, 0), SHADOW_J21),
            mass=0.017,
        )
        b.add_link(
            f"{prefix}distal",
            f"{prefix}middle",
            xyz=(0, 0, SHADOW_LEN[1]),
            joint=Joint(f"{up}J1", (1, 0, 0), SHADOW_J21),
            mass=0.012,
        )
        for k, link in enumerate(("proximal", "middle", "distal")):
            name = f"{prefix}{link}"
            a = b.anchor(name)
            tip = b.point(name, (0, 0, SHADOW_LEN[k] - (SHADOW_R[k] if k == 2 else 0.0)))
            b.capsule_between(name, a, tip, SHADOW_R[k], material="pad" if k == 2 else "link")
        tip_name = {"ff": "first", "mf": "middle", "rf": "ring", "lf": "little"}[prefix] + "_tip"
        b.site(f"{prefix}distal", tip_name, (0, 0, SHADOW_LEN[2]))

    for prefix, (xyz, axis) in SHADOW_KNUCKLES.items():
        finger(prefix, "palm", xyz, axis)
    b.add_link(
        "lfmetacarpal",
        "palm",
        xyz=(-0.033, 0, 0.02071),
        rpy=(0, -0.9599, 0),
        joint=Joint("LFJ5", (1, 0, 0), (0.0, 0.785398163397)),
        mass=0.03,
    )
    b.box("lfmetacarpal", (-0.043, -0.012, 0.0), (-0.0225, 0.012, 0.080), material="palm")
    finger(
        "lf",
        "lfmetacarpal",
        None,
        (0, 1, 0),
        knuckle_origin=frame((0.05397275, 0, 0.03779463), (0, 0.9599, 0)),
    )

    b.add_link(
        "thbase",
        "palm",
        xyz=(0.034, -0.00858, 0.029),
        rpy=(-0.785398163397, 0, -PI_2),
        joint=Joint("THJ5", (0, 0, -1), (-1.0471975512, 1.0471975512)),
        mass=0.01,
    )
    b.add_link("thproximal", "thbase", joint=Joint("THJ4", (0, 1, 0), (0.0, 1.2217304764)), mass=0.04)
    b.add_link(
        "thhub",
        "thproximal",
        xyz=(0, 0, SHADOW_THUMB_LEN[0]),
        joint=Joint("THJ3", (0, 1, 0), (-0.209439510239, 0.209439510239)),
        mass=0.005,
    )
    b.add_link(
        "thmiddle", "thhub", joint=Joint("THJ2", (1, 0, 0), (-0.698131700798, 0.698131700798)), mass=0.02
    )
    b.add_link(
        "thdistal",
        "thmiddle",
        xyz=(0, 0, SHADOW_THUMB_LEN[1]),
        joint=Joint("THJ1", (1, 0, 0), (-0.261799387799, 1.57079632679)),
        mass=0.016,
    )
    for k, link in enumerate(("thproximal", "thmiddle", "thdistal")):
        a = b.anchor(link)
        tip = b.point(link, (0, 0, SHADOW_THUMB_LEN[k] - (SHADOW_THUMB_R[k] if k == 2 else 0.0)))
        b.capsule_between(link, a, tip, SHADOW_THUMB_R[k], material="pad" if k == 2 else "link")
    b.site("thdistal", "thumb_tip", (0, 0, SHADOW_THUMB_LEN[2]))
    # the little finger's proximal phalanx grazes the palm's knuckle edge (< 0.5 mm) with LFJ5 and LFJ3 bent;
    # the other finger/palm pairs are excluded automatically through their geometry-less knuckle links
    b.exclude("palm", "lfproximal")
    return b


# ---------------------------------------------------------------------------------------------------
# ROBEL D'Claw: three identical 3-DoF fingers of Dynamixel XM430 modules, 120° apart about the base's x axis.
# ---------------------------------------------------------------------------------------------------
DCLAW_RADIUS = 0.060  # finger base joints from the base axis (published 0.0597–0.0609)
DCLAW_X0 = 0.0138
DCLAW_LINK = 0.0685
DCLAW_TIP = 0.084  # last joint to the fingertip (dex-urdf link_f*_head)
DCLAW_ANGLES = {"f1": 60.0, "f2": 300.0, "f3": 180.0}  # position of each finger about x (deg, from +y)


def build_dclaw() -> HandBuilder:
    b = HandBuilder("dclaw", "base", kp=5.0, kv=0.1)
    b.links["base"].mass = 0.237
    b.cylinder_between("base", (-0.012, 0, 0), (0.0, 0, 0), 0.075, material="palm")
    for f, deg in DCLAW_ANGLES.items():
        phi = np.deg2rad(deg)
        radial = np.array([0.0, np.cos(phi), np.sin(phi)])
        tangent = np.array([0.0, -np.sin(phi), np.cos(phi)])
        # the base-joint servo, offset 12 mm counter-clockwise of the finger as in the published boxes
        centre = np.array([0.013, 0, 0]) + 0.059 * radial + 0.012 * tangent
        rot = axis_angle([1, 0, 0], phi - np.pi)  # f3's box axes, rotated to this finger
        b.geom("base", "box", (0.013, 0.020, 0.025), pos=centre, rot=rot, in_hand=True, material="motor")
        # the finger frame of the published f3 (roll = 90° at 180°), rotated to this finger
        origin = (
            frame((DCLAW_X0, 0, 0))
            @ _rot4(axis_angle([1, 0, 0], phi - np.pi))
            @ frame((0, -DCLAW_RADIUS, 0), (PI_2, 0, 0))
        )
        b.add_link(
            f"link_{f}_1",
            "base",
            origin=origin,
            joint=Joint(f"joint_{f}_0", (0, 0, -1), (-1.32, 0.524)),
            mass=0.05,
        )
        b.geom(f"link_{f}_1", "box", (0.029, 0.019, 0.015), pos=(0.05, -0.005, 0), material="motor")
        for s in (-1, 1):
            b.geom(f"link_{f}_1", "box", (0.015, 0.012, 0.005), pos=(0.013, -0.005, s * 0.018))
        b.add_link(
            f"link_{f}_2",
            f"link_{f}_1",
            xyz=(DCLAW_LINK, 0, 0),
            joint=Joint(f"joint_{f}_1", (0, 1, 0), (-1.57, 1.57)),
            mass=0.05,
        )
        b.geom(f"link_{f}_2", "box", (0.029, 0.018, 0.015), pos=(0.05, 0, 0), material="motor")
        for s in (-1, 1):
            b.geom(f"link_{f}_2", "box", (0.015, 0.005, 0.012), pos=(0.013, s * 0.018, 0))
        b.add_link(
            f"link_{f}_3",
            f"link_{f}_2",
            xyz=(DCLAW_LINK, 0, 0),
            joint=Joint(f"joint_{f}_2", (0, 1, 0), (-1.57, 1.57)),
            mass=0.026,
        )
        for s in (-1, 1):
            b.geom(f"link_{f}_3", "box", (0.015, 0.005, 0.012), pos=(0.013, s * 0.018, 0))
        b.geom(f"link_{f}_3", "box", (0.008, 0.013, 0.012), pos=(0.032, 0, 0))
        a, t = b.point(f"link_{f}_3", (0.035, 0, 0)), b.point(f"link_{f}_3", (DCLAW_TIP - 0.010, 0, 0))
        b.capsule_between(f"link_{f}_3", a, t, 0.010, material="pad")
        b.site(f"link_{f}_3", f"{f}_tip", (DCLAW_TIP, 0, 0))
    return b


def _rot4(r: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = r
    return t


HAND_BUILDERS = {"allegro": build_allegro, "leap": build_leap, "shadow": build_shadow, "dclaw": build_dclaw}

__all__ = ["HAND_BUILDERS", "build_allegro", "build_leap", "build_shadow", "build_dclaw", "rpy_to_mat"]
