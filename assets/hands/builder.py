"""Procedural MJCF for hinge-jointed hands, written from published kinematics.

A hand is described the way its URDF describes it: links, each attached to its parent by an origin
(xyz, rpy in the parent's frame) and, for a moving link, a hinge joint (axis in the link's frame, range in
radians). Geometry is primitive shapes (box, capsule, sphere, cylinder) given either in the link's URDF
frame or in the hand frame at q = 0, whichever the source makes easier to read.

The builder evaluates the chain once at q = 0 and writes every MuJoCo body with the hand frame's
orientation, at its joint anchor: each joint's anchor and axis at q = 0 fix the forward kinematics
completely (product of exponentials), so the model moves exactly as the URDF chain does, and all body
frames (hence contact-patch normals in the hand configs) read in hand-frame directions at q = 0.

Every collision geom is written twice: once in group 3 for collisions (``class="collision"``) and once in
group 2, non-colliding, coloured, for rendering (``class="visual"``), so what a picture shows is exactly
what collision and penetration checks use.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from dexray.cluster.errors import UserError

GEOM_TYPES = ("box", "capsule", "sphere", "cylinder")
ROOT_MODES = ("mocap", "free", "fixed")


def rpy_to_mat(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed-axis x, y, z) to a rotation matrix: R = Rz(y) Ry(p) Rx(r)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def axis_angle(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def mat_to_quat(m: np.ndarray) -> np.ndarray:
    """Rotation matrix → unit quaternion (w, x, y, z), w ≥ 0."""
    m = np.asarray(m, dtype=float)
    t = np.trace(m)
    if t > 0:
        s = np.sqrt(t + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def frame(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A 4×4 homogeneous transform from a URDF origin."""
    t = np.eye(4)
    t[:3, :3] = rpy_to_mat(rpy)
    t[:3, 3] = xyz
    return t


def rotation_between(a, b) -> np.ndarray:
    """The smallest rotation taking direction ``a`` to direction ``b``."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        return axis_angle(perp, np.pi)
    return axis_angle(v, np.arctan2(np.linalg.norm(v), c))


@dataclass
class Geom:
    """A primitive in MuJoCo's size convention: box half-extents (3), capsule/cylinder (radius, half-length
    along local z), sphere (radius,). ``pos``/``rot`` place it in its link's body frame (set by the builder).
    """

    type: str
    size: tuple
    pos: np.ndarray
    rot: np.ndarray
    material: str = "body"
    name: str | None = None


@dataclass
class Joint:
    name: str
    axis: tuple  # in the link's URDF frame
    range: tuple  # radians
    damping: float = 0.1
    armature: float = 0.001
    frictionloss: float = 0.0


@dataclass
class Link:
    name: str
    parent: str | None
    origin: np.ndarray  # 4×4, link URDF frame in the parent's URDF frame
    joint: Joint | None
    mass: float
    geoms: list[Geom] = field(default_factory=list)
    sites: dict[str, np.ndarray] = field(default_factory=dict)  # name → position in the hand frame at q=0
    # filled by the builder: the link's URDF frame in the hand frame at q = 0
    world: np.ndarray | None = None


MATERIALS = {
    "body": (0.22, 0.23, 0.25, 1.0),
    "palm": (0.30, 0.31, 0.34, 1.0),
    "link": (0.55, 0.57, 0.60, 1.0),
    "motor": (0.12, 0.12, 0.13, 1.0),
    "pad": (0.92, 0.92, 0.90, 1.0),
    "accent": (0.80, 0.33, 0.12, 1.0),
}


class HandBuilder:
    """Accumulates links and geoms; ``to_mjcf`` writes the model.

    Frames: ``add_link`` takes URDF origins; geoms can be given ``in_hand=True`` (hand frame at q = 0) or
    in the link's URDF frame. Helpers ``box_between`` / ``capsule_between`` take hand-frame points.
    """

    def __init__(self, name: str, base_link: str, *, kp: float = 2.0, kv: float = 0.05):
        self.name = name
        self.base_link = base_link
        self.kp, self.kv = kp, kv
        self.links: dict[str, Link] = {}
        self.excludes: list[tuple[str, str]] = []
        self.add_link(base_link, None, joint=None, mass=0.3)

    # --- structure -------------------------------------------------------------------------------
    def add_link(
        self,
        name: str,
        parent: str | None,
        *,
        xyz=(0.0, 0.0, 0.0),
        rpy=(0.0, 0.0, 0.0),
        origin: np.ndarray | None = None,
        joint: Joint | None = None,
        mass: float = 0.02,
    ) -> Link:
        if name in self.links:
            raise ValueError(f"duplicate link {name!r}")
        t = frame(xyz, rpy) if origin is None else np.asarray(origin, float)
        world = t if parent is None else self.links[parent].world @ t
        link = Link(name, parent, t, joint, mass, world=world)
        self.links[name] = link
        return link

    def world(self, link: str) -> np.ndarray:
        return self.links[link].world

    def point(self, link: str, xyz) -> np.ndarray:
        """A point given in a link's URDF frame, in the hand frame at q = 0."""
        w = self.links[link].world
        return w[:3, :3] @ np.asarray(xyz, float) + w[:3, 3]

    def anchor(self, link: str) -> np.ndarray:
        return self.links[link].world[:3, 3].copy()

    def exclude(self, a: str, b: str) -> None:
        self.excludes.append((a, b))

    def excluded_pairs(self) -> list[tuple[str, str]]:
        """Body pairs that never collide: each link with its parent and, through geom-less links, with its
        nearest ancestor that has geometry (MuJoCo's own parent filter skips bodies welded to the world, so
        the pairs are written out), then the hand's explicit ones (structural overlaps at the joints)."""
        pairs: list[tuple[str, str]] = []
        for lk in self.links.values():
            p = lk.parent
            while p is not None:
                pairs.append((p, lk.name))
                if self.links[p].geoms:
                    break
                p = self.links[p].parent
        for a, b in self.excludes:
            if (a, b) not in pairs and (b, a) not in pairs:
                pairs.append((a, b))
        return pairs

    def site(self, link: str, name: str, xyz, *, in_hand: bool = False) -> None:
        p = np.asarray(xyz, float) if in_hand else self.point(link, xyz)
        self.links[link].sites[name] = p

    # --- geometry ---------------------------------------------------------------------------------
    def geom(
        self,
        link: str,
        type: str,
        size,
        *,
        pos=(0.0, 0.0, 0.0),
        rpy=(0.0, 0.0, 0.0),
        rot: np.ndarray | None = None,
        in_hand: bool = False,
        material: str = "link",
        name: str | None = None,
    ) -> None:
        """Add a primitive to ``link``; pos/rpy (or rot) in the link's URDF frame, or the hand frame."""
        if type not in GEOM_TYPES:
            raise ValueError(f"geom type {type!r} not in {GEOM_TYPES}")
        r = rpy_to_mat(rpy) if rot is None else np.asarray(rot, float)
        p = np.asarray(pos, float)
        if not in_hand:
            w = self.links[link].world
            p, r = w[:3, :3] @ p + w[:3, 3], w[:3, :3] @ r
        self.links[link].geoms.append(Geom(type, tuple(float(s) for s in size), p, r, material, name))

    def box(self, link: str, lo, hi, *, in_hand: bool = True, material: str = "link", rot=None) -> None:
        """An axis-aligned box (in the chosen frame, optionally rotated about its centre) from corners."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        self.geom(
            link,
            "box",
            (hi - lo) / 2,
            pos=(hi + lo) / 2,
            rot=np.eye(3) if rot is None else rot,
            in_hand=in_hand,
            material=material,
        )

    def capsule_between(self, link: str, a, b, radius: float, *, material: str = "link") -> None:
        """A capsule whose segment runs from hand-frame point ``a`` to ``b`` (caps extend beyond)."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        self.geom(
            link,
            "capsule",
            (radius, np.linalg.norm(b - a) / 2),
            pos=(a + b) / 2,
            rot=rotation_between([0, 0, 1], b - a),
            in_hand=True,
            material=material,
        )

    def cylinder_between(self, link: str, a, b, radius: float, *, material: str = "link") -> None:
        a, b = np.asarray(a, float), np.asarray(b, float)
        self.geom(
            link,
            "cylinder",
            (radius, np.linalg.norm(b - a) / 2),
            pos=(a + b) / 2,
            rot=rotation_between([0, 0, 1], b - a),
            in_hand=True,
            material=material,
        )

    # --- output ------------------------------------------------------------------------------------
    def joint_names(self) -> list[str]:
        return [lk.joint.name for lk in self.links.values() if lk.joint is not None]

    def to_mjcf(self, root: str = "mocap", *, timestep: float = 0.002) -> str:
        """The MJCF text. ``root``: "mocap" (a mocap body the caller poses), "free" (a free joint; the
        hand floats under gravity compensation) or "fixed" (welded to the world at the origin)."""
        if root not in ROOT_MODES:
            raise UserError(f"unknown hand root mode {root!r}; choose one of {', '.join(ROOT_MODES)}")
        mj = ET.Element("mujoco", model=self.name)
        ET.SubElement(mj, "compiler", angle="radian", autolimits="true")
        ET.SubElement(
            mj, "option", timestep=_f(timestep), integrator="implicitfast", cone="elliptic", impratio="10"
        )
        vis = ET.SubElement(mj, "visual")
        ET.SubElement(vis, "quality", shadowsize="0", offsamples="0")
        light = {"ambient": "0.35 0.35 0.35", "diffuse": "0.65 0.65 0.65", "specular": "0.1 0.1 0.1"}
        ET.SubElement(vis, "headlight", light)
        ET.SubElement(vis, "global", offwidth="1280", offheight="1280")
        default = ET.SubElement(mj, "default")
        top = ET.SubElement(default, "default", {"class": self.name})
        ET.SubElement(top, "joint", damping="0.1", armature="0.001")
        ET.SubElement(top, "position", kp=_f(self.kp), kv=_f(self.kv), inheritrange="1")
        col = ET.SubElement(top, "default", {"class": "collision"})
        ET.SubElement(
            col, "geom", group="3", contype="1", conaffinity="1", condim="4", friction="1.0 0.02 0.0001"
        )
        vcls = ET.SubElement(top, "default", {"class": "visual"})
        ET.SubElement(vcls, "geom", group="2", contype="0", conaffinity="0", density="0")
        asset = ET.SubElement(mj, "asset")
        sky = {
            "name": "sky",
            "type": "skybox",
            "builtin": "gradient",
            "rgb1": "0.93 0.94 0.96",
            "rgb2": "0.62 0.66 0.72",
            "width": "64",
            "height": "64",
        }
        ET.SubElement(asset, "texture", sky)
        for mname, rgba in MATERIALS.items():
            ET.SubElement(asset, "material", name=f"{self.name}_{mname}", rgba=_v(rgba), specular="0.3")
        world = ET.SubElement(mj, "worldbody")
        children: dict[str | None, list[Link]] = {}
        for lk in self.links.values():
            children.setdefault(lk.parent, []).append(lk)

        def emit(parent_el: ET.Element, lk: Link, parent_anchor: np.ndarray) -> None:
            anchor = lk.world[:3, 3]
            attrs = {"name": lk.name, "pos": _v(anchor - parent_anchor), "gravcomp": "1"}
            if lk.parent is None:
                attrs["childclass"] = self.name
                attrs["pos"] = "0 0 0"
                if root == "mocap":
                    attrs["mocap"] = "true"
            body = ET.SubElement(parent_el, "body", attrs)
            if lk.parent is None and root == "free":
                ET.SubElement(body, "freejoint", name=f"{self.name}_root")
            if lk.joint is not None:
                axis = lk.world[:3, :3] @ np.asarray(lk.joint.axis, float)
                axis = axis / np.linalg.norm(axis)
                ET.SubElement(
                    body,
                    "joint",
                    name=lk.joint.name,
                    axis=_v(_clean(axis)),
                    range=_v(lk.joint.range),
                    damping=_f(lk.joint.damping),
                    armature=_f(lk.joint.armature),
                )
            vols = np.array([_volume(g) for g in lk.geoms])
            for i, g in enumerate(lk.geoms):
                gpos = g.pos - anchor
                base = {"type": g.type, "size": _v(g.size), "pos": _v(gpos)}
                q = mat_to_quat(g.rot)
                if not np.allclose(q, [1, 0, 0, 0], atol=1e-12):
                    base["quat"] = _v(q)
                cname = g.name or f"{lk.name}_c{i}"
                vname = f"{g.name}_vis" if g.name else f"{lk.name}_v{i}"
                m = lk.mass * vols[i] / vols.sum()
                col_attrs = {**base, "name": cname, "class": "collision", "mass": _f(max(m, 1e-5))}
                ET.SubElement(body, "geom", col_attrs)
                vis_attrs = {
                    **base,
                    "name": vname,
                    "class": "visual",
                    "material": f"{self.name}_{g.material}",
                }
                ET.SubElement(body, "geom", vis_attrs)
            if not lk.geoms:
                inertia = {"pos": "0 0 0", "mass": _f(max(lk.mass, 1e-4)), "diaginertia": "1e-7 1e-7 1e-7"}
                ET.SubElement(body, "inertial", inertia)
            for sname, sp in lk.sites.items():
                site = {
                    "name": sname,
                    "pos": _v(sp - anchor),
                    "size": "0.003",
                    "rgba": "0.9 0.2 0.2 1",
                    "group": "4",
                }
                ET.SubElement(body, "site", site)
            for ch in children.get(lk.name, []):
                emit(body, ch, anchor)

        emit(world, self.links[self.base_link], np.zeros(3))
        contact = ET.SubElement(mj, "contact")
        for a, b in self.excluded_pairs():
            ET.SubElement(contact, "exclude", body1=a, body2=b)
        act = ET.SubElement(mj, "actuator")
        for jn in self.joint_names():
            ET.SubElement(act, "position", name=f"act_{jn}", joint=jn, **{"class": self.name})
        ET.indent(mj)
        return ET.tostring(mj, encoding="unicode")


def _volume(g: Geom) -> float:
    s = g.size
    if g.type == "box":
        return 8 * s[0] * s[1] * s[2]
    if g.type == "sphere":
        return 4 / 3 * np.pi * s[0] ** 3
    if g.type == "cylinder":
        return np.pi * s[0] ** 2 * 2 * s[1]
    return np.pi * s[0] ** 2 * 2 * s[1] + 4 / 3 * np.pi * s[0] ** 3


def _clean(v: np.ndarray) -> np.ndarray:
    v = np.where(np.abs(v) < 1e-9, 0.0, v)
    return v


def _f(x: float) -> str:
    return f"{float(x):.9g}"


def _v(v) -> str:
    return " ".join(_f(0.0 if abs(float(x)) < 1e-12 else x) for x in v)
