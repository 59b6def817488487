"""Hands for grasp synthesis: DoF, joint limits, forward kinematics against the published URDFs, configs,
the registry's errors (bad configs, mimic joints) and surface sampling of contact patches."""

import json
import textwrap

import mujoco
import numpy as np
import pytest

from dexray.assets.hands import derive_finger_groups, list_hands, load_hand, parse_config, register_hand
from dexray.assets.hands.registry import CONFIG_DIR, unregister_hand
from dexray.cluster.errors import UserError

DOF = {"allegro": 16, "leap": 16, "shadow": 22, "dclaw": 9}
FINGERS = {"allegro": 4, "leap": 4, "shadow": 5, "dclaw": 3}

# Fingertip points at q = 0 in each hand frame, evaluated by hand from the published URDF chains
# (origins, rpy and tip offsets), independently of the builder.
TIPS_AT_ZERO = {
    "allegro": {
        "index_tip": (0, 0.0435 + 0.1475 * np.sin(0.0872665), -0.001542 + 0.1475 * np.cos(0.0872665)),
        "middle_tip": (0, 0, 0.0007 + 0.1475),
    },
    "leap": {
        "index_tip": (0.0195, 0.0456, 0.2282),
        "middle_tip": (0.0195, 0.0002, 0.2281),
        "ring_tip": (0.0195, -0.0452, 0.2281),
        "thumb_tip": (0.0219, 0.1747, 0.0157),
    },
    "shadow": {
        "first_tip": (0.033, 0, 0.191),
        "middle_tip": (0.011, 0, 0.195),
        "ring_tip": (-0.011, 0, 0.191),
        "little_tip": (-0.033, 0, 0.0866 + 0.096),
        "thumb_tip": (0.034 + 0.0975 * np.sqrt(0.5), -0.00858, 0.029 + 0.0975 * np.sqrt(0.5)),
    },
    "dclaw": {"f3_tip": (0.0138 + 2 * 0.0685 + 0.084, -0.060, 0.0)},
}
# Published finger lengths: first flexion joint to fingertip (sum of link lengths and tip offsets).
LENGTHS = {
    "allegro": {
        "joint_1": ("index_tip", 0.054 + 0.0384 + 0.0267 + 0.012),
        "joint_14": ("thumb_tip", 0.0514 + 0.0423 + 0.012),
    },
    "leap": {"if_mcp": ("index_tip", 0.13807), "th_mcp": ("thumb_tip", 0.1072)},
    "shadow": {
        "FFJ3": ("first_tip", 0.045 + 0.025 + 0.026),
        "LFJ3": ("little_tip", 0.096),
        "THJ4": ("thumb_tip", 0.038 + 0.032 + 0.0275),
    },
    "dclaw": {"joint_f1_0": ("f1_tip", 2 * 0.0685 + 0.084), "joint_f2_1": ("f2_tip", 0.0685 + 0.084)},
}
PUBLISHED_LIMITS = {
    "allegro": {
        "joint_0": (-0.47, 0.47),
        "joint_1": (-0.196, 1.61),
        "joint_2": (-0.174, 1.709),
        "joint_3": (-0.227, 1.618),
        "joint_12": (0.263, 1.396),
        "joint_15": (-0.162, 1.719),
    },
    "leap": {
        "if_mcp": (-0.314, 2.23),
        "if_rot": (-1.047, 1.047),
        "if_dip": (-0.366, 2.042),
        "th_cmc": (-0.349, 2.094),
        "th_axl": (-0.47, 2.443),
        "th_ipl": (-1.34, 1.88),
    },
    "shadow": {
        "FFJ4": (-0.349066, 0.349066),
        "FFJ3": (-0.261799, 1.570796),
        "FFJ1": (0.0, 1.570796),
        "LFJ5": (0.0, 0.785398),
        "THJ5": (-1.047198, 1.047198),
        "THJ4": (0.0, 1.22173),
    },
    "dclaw": {"joint_f1_0": (-1.32, 0.524), "joint_f2_1": (-1.57, 1.57), "joint_f3_2": (-1.57, 1.57)},
}
PALMAR = {"allegro": (1, 0, 0), "leap": (1, 0, 0), "shadow": (0, -1, 0)}


def _fk(hand, q):
    d = mujoco.MjData(hand.model)
    d.qpos[hand.qpos_adr] = q
    mujoco.mj_kinematics(hand.model, d)
    return d


def _site(hand, d, name):
    return d.site_xpos[mujoco.mj_name2id(hand.model, mujoco.mjtObj.mjOBJ_SITE, name)].copy()


def test_the_four_hands_are_listed():
    assert set(DOF) <= set(list_hands())


@pytest.mark.parametrize("name", sorted(DOF))
@pytest.mark.parametrize("root", ["mocap", "free", "fixed"])
def test_hand_compiles_with_its_dof_and_one_position_actuator_per_joint(name, root):
    hand = load_hand(name, root=root)
    m = hand.model
    assert hand.dof == DOF[name] == m.nu
    assert m.nv == DOF[name] + (6 if root == "free" else 0)
    assert (m.body_mocapid >= 0).sum() == (1 if root == "mocap" else 0)
    assert all(m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED for a in range(m.nu))
    assert sorted(hand.actuator_of) == list(range(m.nu))
    assert len(hand.config.fingers) == FINGERS[name]
    assert '<quality shadowsize="0" offsamples="0"' in hand.mjcf


@pytest.mark.parametrize("name", sorted(DOF))
def test_joint_limits_are_the_published_ones_in_model_and_config(name):
    hand = load_hand(name)
    m = hand.model
    for j, (lo, hi) in PUBLISHED_LIMITS[name].items():
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        assert m.jnt_limited[jid]
        np.testing.assert_allclose(m.jnt_range[jid], (lo, hi), atol=1e-5)
    for j, (lo, hi) in hand.config.joint_limits.items():
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        np.testing.assert_allclose(m.jnt_range[jid], (lo, hi), atol=1e-6)
        lo_ctrl, hi_ctrl = m.actuator_ctrlrange[hand.actuator_of[hand.config.joints.index(j)]]
        assert lo_ctrl == pytest.approx(m.jnt_range[jid][0]) and hi_ctrl == pytest.approx(m.jnt_range[jid][1])


@pytest.mark.parametrize("name", sorted(DOF))
def test_fingertips_at_zero_match_the_published_chains(name):
    hand = load_hand(name, root="fixed")
    d = _fk(hand, np.zeros(hand.dof))
    for site, expected in TIPS_AT_ZERO[name].items():
        np.testing.assert_allclose(_site(hand, d, site), expected, atol=1e-3, err_msg=f"{name} {site}")


@pytest.mark.parametrize("name", sorted(DOF))
def test_finger_lengths_match_the_published_totals_within_1mm(name):
    hand = load_hand(name, root="fixed")
    d = _fk(hand, np.zeros(hand.dof))
    for joint, (site, length) in LENGTHS[name].items():
        jid = mujoco.mj_name2id(hand.model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        mujoco.mj_forward(hand.model, d)
        anchor = d.xanchor[jid]
        assert np.linalg.norm(_site(hand, d, site) - anchor) == pytest.approx(length, abs=1e-3), (name, joint)


@pytest.mark.parametrize("name", sorted(DOF))
def test_flexing_curls_each_finger_towards_the_palm(name):
    hand = load_hand(name, root="fixed")
    q0 = hand.rest_q()
    for f in hand.config.fingers:
        if f.name == "thumb":
            continue
        # the first flexion joint: after the abduction joint; LEAP flexes first; Shadow's J3
        flex = {"leap": f.joints[0], "shadow": next((j for j in f.joints if j.endswith("J3")), None)}.get(
            name, f.joints[1]
        )
        q = q0.copy()
        q[hand.config.joints.index(flex)] = 0.8
        tip0, tip1 = _site(hand, _fk(hand, q0), f.tip_site), _site(hand, _fk(hand, q), f.tip_site)
        palmar = np.array(PALMAR.get(name, (0, 0, 0)), float)
        if name == "dclaw":  # towards the base's axis
            palmar = -np.array([0, tip0[1], tip0[2]]) / np.linalg.norm(tip0[1:])
        assert (tip1 - tip0) @ palmar > 0.02, (name, f.name)


@pytest.mark.parametrize("name", sorted(DOF))
def test_open_hand_has_no_self_contact_and_random_poses_simulate(name):
    hand = load_hand(name, root="fixed")
    m, d = hand.model, mujoco.MjData(hand.model)
    hand.set_q(d, hand.rest_q())
    mujoco.mj_forward(m, d)
    assert d.ncon == 0, [(m.geom(c.geom1).name, m.geom(c.geom2).name) for c in d.contact[: d.ncon]]
    rng = np.random.default_rng(0)
    lo, hi = hand.config.lower(), hand.config.upper()
    hand.set_q(d, lo + rng.uniform(size=hand.dof) * (hi - lo))
    for _ in range(200):
        mujoco.mj_step(m, d)
    assert np.isfinite(d.qpos).all()


@pytest.mark.parametrize("name", sorted(DOF))
def test_finger_groups_are_the_chains_of_the_tree_without_static_links(name):
    hand = load_hand(name)
    derived = derive_finger_groups(hand.model, hand.config.base_link, hand.config.static_links)
    assert sorted(map(sorted, (g["joints"] for g in derived))) == sorted(
        sorted(f.joints) for f in hand.config.fingers
    )
    assert {j for f in hand.config.fingers for j in f.joints} == set(hand.config.joints)


@pytest.mark.parametrize("name", sorted(DOF))
def test_contact_patch_samples_lie_on_the_link_surface_inside_the_cone(name):
    hand = load_hand(name)
    for patch in hand.config.contact_patches:
        pts, nrm = hand.sample_patch(patch.name, 3000, rng=1)
        assert len(pts) > 50, patch.name
        geoms = hand.collision_geoms([patch.link])
        dist = np.min([g.signed_distance(pts) for g in geoms], axis=0)
        assert np.abs(dist).max() < 1e-6
        np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-9)
        for cone in patch.allowed:
            assert (nrm @ np.asarray(cone.direction) >= np.cos(np.deg2rad(cone.max_angle_deg)) - 1e-9).all()
    tips = [p for p in hand.config.contact_patches if p.name.endswith("_tip")]
    assert len(tips) == FINGERS[name]


def test_canonical_object_space_is_in_front_of_the_palm():
    for name in ("allegro", "leap", "shadow"):
        lo, hi = map(np.asarray, load_hand(name).config.canonical_object_space)
        palmar = np.asarray(PALMAR[name], float)
        assert (lo + hi) / 2 @ palmar > 0.03


def test_model_hash_is_stable_and_depends_on_the_root():
    assert load_hand("allegro").model_hash == load_hand("allegro").model_hash
    assert load_hand("allegro").model_hash != load_hand("allegro", root="free").model_hash


def test_unknown_hand_and_root_are_user_errors():
    with pytest.raises(UserError, match="unknown hand 'nope'"):
        load_hand("nope")
    with pytest.raises(UserError, match="root mode"):
        load_hand("allegro", root="floating")


# --- configs: format errors and mismatches with the model ------------------------------------------------
def _allegro_doc():
    return json.loads((CONFIG_DIR / "allegro.json").read_text())


def _write(tmp_path, doc, name="cfg.json"):
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    return p


def _validate(doc):
    cfg = parse_config(doc)
    cfg.validate(load_hand("allegro").model)


def test_config_naming_missing_links_and_joints_is_a_user_error_naming_them():
    doc = _allegro_doc()
    doc["contact_patches"][0]["link"] = "link_3"  # keep it valid first
    doc["static_links"] = ["palm", "wrist_cam"]
    doc["contact_patches"].append({"name": "x", "link": "wrist_cam", "allowed_normals": []})
    with pytest.raises(UserError, match="links not in the model: wrist_cam"):
        _validate(doc)
    doc = _allegro_doc()
    doc["joints"][0] = "joint_99"
    doc["joint_limits"]["joint_99"] = [-1, 1]
    doc["fingers"]["index"]["joints"][0] = "joint_99"
    with pytest.raises(UserError, match="joints not in the model: joint_99"):
        _validate(doc)


def test_config_errors_are_user_errors():
    cases = [
        (lambda d: d.update(format="v0"), "'format' must be"),
        (lambda d: d.pop("joints"), "missing required key 'joints'"),
        (lambda d: d["joint_limits"].update(joint_0=[1.0, -1.0]), "lower < upper"),
        (lambda d: d["fingers"]["ring"]["joints"].append("joint_0"), "more than one finger"),
        (lambda d: d["contact_patches"][0].update(link="link_99"), "in no finger and is not a static link"),
        (lambda d: d["contact_patches"][0]["allowed_normals"][0].update(max_angle_deg=270), "max_angle_deg"),
        (lambda d: d["canonical_object_space"].update(min=[0.2, 0, 0]), "min < max"),
        (lambda d: d.update(colour="red"), "unknown keys"),
    ]
    for edit, message in cases:
        doc = _allegro_doc()
        edit(doc)
        with pytest.raises(UserError, match=message):
            _validate(doc)


def test_config_limits_beyond_the_model_and_wrong_finger_chains_are_caught():
    doc = _allegro_doc()
    doc["joint_limits"]["joint_1"] = [-0.5, 1.61]
    with pytest.raises(UserError, match="exceed the model's"):
        _validate(doc)
    doc = _allegro_doc()
    a, b = doc["fingers"]["index"], doc["fingers"]["middle"]
    a["joints"][3], b["joints"][3] = b["joints"][3], a["joints"][3]
    with pytest.raises(UserError, match="not one chain of the kinematic tree"):
        _validate(doc)


# --- user hands: URDF / MJCF, mimic joints ---------------------------------------------------------
_INERTIA = '<inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/>'
_FINGER = (
    '<collision><origin xyz="0 0 0.03"/><geometry><box size="0.01 0.01 0.06"/></geometry></collision>'
    f'<inertial><mass value="0.02"/>{_INERTIA}</inertial>'
)
_LIMIT = '<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>'
GRIPPER_URDF = f"""<robot name="g2">
  <link name="base"><collision><geometry><box size="0.04 0.04 0.02"/></geometry></collision>
    <inertial><mass value="0.1"/>{_INERTIA}</inertial></link>
  <link name="left">{_FINGER}</link>
  <link name="right">{_FINGER}</link>
  <joint name="j_left" type="revolute"><parent link="base"/><child link="left"/>
    <origin xyz="0.015 0 0.01"/>{_LIMIT}</joint>
  <joint name="j_right" type="revolute"><parent link="base"/><child link="right"/>
    <origin xyz="-0.015 0 0.01"/>{_LIMIT}MIMIC</joint>
</robot>"""
GRIPPER_CFG = {
    "format": "dexray-hand-config/1",
    "name": "g2",
    "base_link": "base",
    "joints": ["j_left", "j_right"],
    "joint_limits": {"j_left": [-1, 1], "j_right": [-1, 1]},
    "fingers": {
        "left": {"joints": ["j_left"], "links": ["left"]},
        "right": {"joints": ["j_right"], "links": ["right"]},
    },
    "static_links": ["base"],
    "contact_patches": [
        {
            "name": "left_pad",
            "link": "left",
            "allowed_normals": [{"direction": [-1, 0, 0], "max_angle_deg": 45}],
        }
    ],
    "canonical_object_space": {"min": [-0.01, -0.01, 0.04], "max": [0.01, 0.01, 0.06]},
}


def test_register_a_urdf_hand_then_load_it(tmp_path):
    urdf = tmp_path / "g2.urdf"
    urdf.write_text(GRIPPER_URDF.replace("MIMIC", ""))
    try:
        hand = register_hand("g2", urdf, _write(tmp_path, GRIPPER_CFG))
        assert hand.dof == 2 and hand.model.nu == 2 and "g2" in list_hands()
        again = load_hand("g2", root="free")
        assert again.model.nv == 8
        pts, nrm = again.sample_patch("left_pad", 500, rng=0)
        assert len(pts) > 0 and (nrm @ [-1, 0, 0] > 0.7).all()
    finally:
        unregister_hand("g2")


def test_urdf_mimic_joint_is_a_clear_user_error(tmp_path):
    urdf = tmp_path / "g2.urdf"
    urdf.write_text(GRIPPER_URDF.replace("MIMIC", '<mimic joint="j_left" multiplier="-1"/>'))
    with pytest.raises(UserError, match=r"mimic joints: j_right \(mimics j_left\)"):
        register_hand("g2", urdf, _write(tmp_path, GRIPPER_CFG))
    assert "g2" not in list_hands()


def test_mjcf_joint_equality_is_a_clear_user_error(tmp_path):
    xml = textwrap.dedent("""\
        <mujoco><compiler angle="radian"/><worldbody>
        <body name="base"><geom type="box" size="0.02 0.02 0.01"/>
          <body name="left" pos="0.015 0 0.01"><joint name="j_left" axis="0 1 0" range="-1 1"/>
            <geom type="box" size="0.005 0.005 0.03" pos="0 0 0.03"/></body>
          <body name="right" pos="-0.015 0 0.01"><joint name="j_right" axis="0 1 0" range="-1 1"/>
            <geom type="box" size="0.005 0.005 0.03" pos="0 0 0.03"/></body>
        </body></worldbody>
        <equality><joint joint1="j_right" joint2="j_left" polycoef="0 -1 0 0 0"/></equality></mujoco>""")
    path = tmp_path / "g2.xml"
    path.write_text(xml)
    with pytest.raises(UserError, match="couples joints through equality constraints"):
        register_hand("g2", path, _write(tmp_path, GRIPPER_CFG))
    path.write_text(
        xml.replace(
            '<equality><joint joint1="j_right" joint2="j_left" polycoef="0 -1 0 0 0"/></equality>', ""
        )
    )
    try:
        assert register_hand("g2", path, _write(tmp_path, GRIPPER_CFG)).dof == 2
    finally:
        unregister_hand("g2")


def test_user_config_that_does_not_match_the_model_names_the_problem(tmp_path):
    urdf = tmp_path / "g2.urdf"
    urdf.write_text(GRIPPER_URDF.replace("MIMIC", ""))
    cfg = json.loads(json.dumps(GRIPPER_CFG))
    cfg["contact_patches"][0]["link"] = "thumb"
    cfg["fingers"]["left"]["links"] = ["left", "thumb"]
    with pytest.raises(UserError, match="links not in the model: thumb"):
        register_hand("g2", urdf, _write(tmp_path, cfg))
    with pytest.raises(UserError, match="hand model not found"):
        register_hand("g2", tmp_path / "missing.urdf", _write(tmp_path, GRIPPER_CFG))
    with pytest.raises(UserError, match="hand config not found"):
        register_hand("g2", urdf, tmp_path / "missing.json")
