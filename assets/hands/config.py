"""The hand config: what grasp synthesis needs to know about a hand beyond its kinematic model.

One JSON document per hand (format ``dexray-hand-config/1``, documented in ``README.md`` beside this file):
the hand frame's body, the actuated joints in q order with their limits, finger groups, static links,
contact patches with normal rules, and the canonical object box. :func:`load_config` reads and checks the
document on its own; :meth:`HandConfig.validate` checks it against a compiled MuJoCo model (every name it
uses exists, limits lie within the model's, finger groups match the kinematic tree). Every problem is a
:class:`~dexray.cluster.errors.UserError` that names what is wrong.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from dexray.cluster.errors import UserError

FORMAT = "dexray-hand-config/1"


@dataclass(frozen=True)
class NormalCone:
    """Unit ``direction`` (link frame) and half-angle: a normal n is inside when n·d ≥ cos(max_angle)."""

    direction: tuple[float, float, float]
    max_angle_deg: float

    def contains(self, normals: np.ndarray) -> np.ndarray:
        d = np.asarray(self.direction, float)
        return np.asarray(normals, float) @ d >= np.cos(np.deg2rad(self.max_angle_deg)) - 1e-12


@dataclass(frozen=True)
class ContactPatch:
    """A region of one link's surface that may touch the object, by its outward normals.

    A surface point with outward unit normal n (in the link's body frame) belongs to the patch when it lies
    in ``region`` (an axis-aligned box in the link frame, if given), n is inside at least one of ``allowed``
    (or ``allowed`` is empty) and n is inside none of ``disabled``.
    """

    name: str
    link: str
    allowed: tuple[NormalCone, ...] = ()
    disabled: tuple[NormalCone, ...] = ()
    region: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    finger: str | None = None  # the finger group the link belongs to; None for a static link

    def accepts(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Boolean mask over points [N, 3] / outward normals [N, 3] in the link frame."""
        points, normals = np.atleast_2d(points), np.atleast_2d(normals)
        ok = np.ones(len(points), dtype=bool)
        if self.region is not None:
            lo, hi = np.asarray(self.region[0]), np.asarray(self.region[1])
            ok &= np.all((points >= lo - 1e-12) & (points <= hi + 1e-12), axis=1)
        if self.allowed:
            ok &= np.any([c.contains(normals) for c in self.allowed], axis=0)
        for c in self.disabled:
            ok &= ~c.contains(normals)
        return ok


@dataclass(frozen=True)
class FingerGroup:
    """One independent kinematic chain (a connected component of the tree without the static links)."""

    name: str
    joints: tuple[str, ...]
    links: tuple[str, ...]
    tip_site: str | None = None


@dataclass(frozen=True)
class HandConfig:
    name: str
    base_link: str
    joints: tuple[str, ...]  # actuated joints, in q order
    joint_limits: dict[str, tuple[float, float]]
    fingers: tuple[FingerGroup, ...]
    static_links: tuple[str, ...]
    contact_patches: tuple[ContactPatch, ...]
    canonical_object_space: tuple[tuple[float, float, float], tuple[float, float, float]]
    description: str = ""
    source: str = ""
    raw: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def dof(self) -> int:
        return len(self.joints)

    def lower(self) -> np.ndarray:
        return np.array([self.joint_limits[j][0] for j in self.joints])

    def upper(self) -> np.ndarray:
        return np.array([self.joint_limits[j][1] for j in self.joints])

    def finger(self, name: str) -> FingerGroup:
        for f in self.fingers:
            if f.name == name:
                return f
        raise UserError(
            f"hand {self.name!r} has no finger {name!r}; fingers: {[f.name for f in self.fingers]}"
        )

    def patches_of(self, finger: str | None) -> list[ContactPatch]:
        """The contact patches on one finger (``None``: on the static links)."""
        return [p for p in self.contact_patches if p.finger == finger]

    def to_json(self) -> str:
        """The canonical JSON of this config (sorted keys), as hashed into a hand's model hash."""
        return json.dumps(self.raw, sort_keys=True, separators=(",", ":"))

    # --- validation against a model -----------------------------------------------------------------
    def validate(self, model: mujoco.MjModel) -> None:
        """Check every name and limit against ``model``; derive finger groups from its tree and compare."""
        bodies = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(model.nbody)}
        joints = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)}
        sites = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, s) for s in range(model.nsite)}
        problems: list[str] = []
        named_links = {self.base_link, *self.static_links, *(p.link for p in self.contact_patches)}
        named_links |= {lk for f in self.fingers for lk in f.links}
        missing_links = sorted(named_links - bodies)
        if missing_links:
            problems.append(f"links not in the model: {', '.join(missing_links)}")
        named_joints = set(self.joints) | set(self.joint_limits) | {j for f in self.fingers for j in f.joints}
        missing_joints = sorted(named_joints - joints)
        if missing_joints:
            problems.append(f"joints not in the model: {', '.join(missing_joints)}")
        missing_sites = sorted({f.tip_site for f in self.fingers if f.tip_site} - sites)
        if missing_sites:
            problems.append(f"sites not in the model: {', '.join(missing_sites)}")
        if problems:
            raise UserError(f"hand config {self.name!r} does not match its model: " + "; ".join(problems))

        base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.base_link)
        below = _subtree(model, base)
        hinge = {
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            for j in range(model.njnt)
            if model.jnt_bodyid[j] in below and model.jnt_bodyid[j] != base
        }
        for j in hinge:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            if model.jnt_type[jid] != mujoco.mjtJoint.mjJNT_HINGE:
                problems.append(f"joint {j!r} is not a hinge (only hinge joints are supported)")
        unlisted = sorted(hinge - set(self.joints))
        if unlisted:
            problems.append(f"model joints missing from 'joints': {', '.join(unlisted)}")
        outside = sorted(set(self.joints) - hinge)
        if outside:
            problems.append(f"joints not below the base link {self.base_link!r}: {', '.join(outside)}")
        for j in self.joints:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            if jid < 0 or not model.jnt_limited[jid]:
                continue
            lo, hi = model.jnt_range[jid]
            clo, chi = self.joint_limits[j]
            if clo < lo - 1e-6 or chi > hi + 1e-6:
                problems.append(
                    f"joint {j!r}: config limits [{clo:g}, {chi:g}] exceed the model's [{lo:g}, {hi:g}]"
                )
        if problems:
            raise UserError(f"hand config {self.name!r} does not match its model: " + "; ".join(problems))

        derived = derive_finger_groups(model, self.base_link, self.static_links)
        by_joints = {frozenset(g["joints"]): g for g in derived}
        for f in self.fingers:
            g = by_joints.get(frozenset(f.joints))
            if g is None:
                problems.append(
                    f"finger {f.name!r}: joints {list(f.joints)} are not one chain of the kinematic tree "
                    f"without "
                    f"the static links (the tree's chains: {[sorted(x['joints']) for x in derived]})"
                )
            elif set(f.links) != set(g["links"]):
                problems.append(
                    f"finger {f.name!r}: links {sorted(f.links)} differ from its chain's {sorted(g['links'])}"
                )
        covered = {j for f in self.fingers for j in f.joints}
        for g in derived:
            if g["joints"] and not set(g["joints"]) & covered:
                problems.append(f"a chain of the tree is in no finger group: joints {sorted(g['joints'])}")
        if problems:
            raise UserError(f"hand config {self.name!r} does not match its model: " + "; ".join(problems))


def derive_finger_groups(model: mujoco.MjModel, base_link: str, static_links) -> list[dict]:
    """The independent chains below ``base_link``: connected components of the kinematic tree once the
    base and the static links are removed. Each is ``{"links": [...], "joints": [...]}`` in model order."""
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, base_link)
    if base < 0:
        raise UserError(f"the hand model has no body {base_link!r}")
    static = {base} | {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, s) for s in static_links}
    below = _subtree(model, base)
    root_of: dict[int, int] = {}
    for b in sorted(below):
        if b in static:
            continue
        p = model.body_parentid[b]
        root_of[b] = root_of.get(p, b) if p not in static else b
    groups: dict[int, dict] = {}
    for b, r in root_of.items():
        g = groups.setdefault(r, {"links": [], "joints": []})
        g["links"].append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b))
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            g["joints"].append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j))
    return list(groups.values())


def _subtree(model: mujoco.MjModel, root: int) -> set[int]:
    out = {root}
    for b in range(root + 1, model.nbody):
        if model.body_parentid[b] in out:
            out.add(b)
    return out


# --- reading ---------------------------------------------------------------------------------------------
def load_config(path: str | Path) -> HandConfig:
    """Read and check a hand config file (structure, types, units); model checks are :meth:`validate`."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"hand config not found: {path}") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"hand config {path} is not valid JSON: {exc}") from None
    return parse_config(doc, source=str(path))


def parse_config(doc: dict, source: str = "<dict>") -> HandConfig:
    where = f"hand config {source}"
    if not isinstance(doc, dict):
        raise UserError(f"{where}: the document must be a JSON object")
    if doc.get("format") != FORMAT:
        raise UserError(f"{where}: 'format' must be {FORMAT!r} (got {doc.get('format')!r})")
    known = {
        "format",
        "name",
        "description",
        "base_link",
        "joints",
        "joint_limits",
        "fingers",
        "static_links",
        "contact_patches",
        "canonical_object_space",
    }
    unknown = sorted(set(doc) - known)
    if unknown:
        raise UserError(f"{where}: unknown keys {unknown}")
    for key in ("name", "base_link", "joints", "fingers", "contact_patches", "canonical_object_space"):
        if key not in doc:
            raise UserError(f"{where}: missing required key {key!r}")
    name = _str(doc["name"], f"{where}: name")
    joints = tuple(_str(j, f"{where}: joints[]") for j in _list(doc["joints"], f"{where}: joints"))
    if len(set(joints)) != len(joints):
        raise UserError(f"{where}: 'joints' lists a joint twice")
    limits_doc = doc.get("joint_limits", {})
    if not isinstance(limits_doc, dict):
        raise UserError(f"{where}: 'joint_limits' must map joint names to [lower, upper] in radians")
    limits: dict[str, tuple[float, float]] = {}
    for j, v in limits_doc.items():
        lo, hi = _vec(v, 2, f"{where}: joint_limits[{j!r}]")
        if not lo < hi:
            raise UserError(f"{where}: joint_limits[{j!r}] needs lower < upper (got [{lo}, {hi}])")
        limits[j] = (lo, hi)
    missing = [j for j in joints if j not in limits]
    if missing:
        raise UserError(f"{where}: joint_limits has no entry for {missing}")
    static = tuple(_str(s, f"{where}: static_links[]") for s in _list(doc.get("static_links", []), where))

    fingers = []
    for fname, f in _dict(doc["fingers"], f"{where}: fingers").items():
        fw = f"{where}: fingers[{fname!r}]"
        f = _dict(f, fw)
        bad = sorted(set(f) - {"joints", "links", "tip_site"})
        if bad:
            raise UserError(f"{fw}: unknown keys {bad}")
        fj = tuple(_str(j, fw) for j in _list(f.get("joints", []), f"{fw}.joints"))
        fl = tuple(_str(x, fw) for x in _list(f.get("links", []), f"{fw}.links"))
        if not fj or not fl:
            raise UserError(f"{fw}: needs non-empty 'joints' and 'links'")
        fingers.append(FingerGroup(fname, fj, fl, f.get("tip_site")))
    in_fingers = [j for f in fingers for j in f.joints]
    dup = sorted({j for j in in_fingers if in_fingers.count(j) > 1})
    if dup:
        raise UserError(f"{where}: joints in more than one finger: {dup}")
    stray = sorted(set(in_fingers) - set(joints))
    if stray:
        raise UserError(f"{where}: finger joints not in 'joints': {stray}")
    unassigned = sorted(set(joints) - set(in_fingers))
    if unassigned:
        raise UserError(f"{where}: joints in no finger: {unassigned}")
    link_finger = {lk: f.name for f in fingers for lk in f.links}

    patches = []
    names = set()
    for i, p in enumerate(_list(doc["contact_patches"], f"{where}: contact_patches")):
        pw = f"{where}: contact_patches[{i}]"
        p = _dict(p, pw)
        bad = sorted(set(p) - {"name", "link", "allowed_normals", "disabled_normals", "region"})
        if bad:
            raise UserError(f"{pw}: unknown keys {bad}")
        pname = _str(p.get("name"), f"{pw}.name")
        if pname in names:
            raise UserError(f"{pw}: duplicate patch name {pname!r}")
        names.add(pname)
        link = _str(p.get("link"), f"{pw}.link")
        if link not in link_finger and link not in static and link != doc["base_link"]:
            raise UserError(f"{pw}: link {link!r} is in no finger and is not a static link")
        region = None
        if "region" in p:
            r = _dict(p["region"], f"{pw}.region")
            region = (_vec(r.get("min"), 3, f"{pw}.region.min"), _vec(r.get("max"), 3, f"{pw}.region.max"))
        patches.append(
            ContactPatch(
                pname,
                link,
                tuple(_cone(c, f"{pw}.allowed_normals") for c in _list(p.get("allowed_normals", []), pw)),
                tuple(_cone(c, f"{pw}.disabled_normals") for c in _list(p.get("disabled_normals", []), pw)),
                region,
                link_finger.get(link),
            )
        )
    cos = _dict(doc["canonical_object_space"], f"{where}: canonical_object_space")
    lo = _vec(cos.get("min"), 3, f"{where}: canonical_object_space.min")
    hi = _vec(cos.get("max"), 3, f"{where}: canonical_object_space.max")
    if not all(a < b for a, b in zip(lo, hi)):
        raise UserError(f"{where}: canonical_object_space needs min < max on every axis (got {lo}, {hi})")
    if any(abs(v) > 1.0 for v in (*lo, *hi)):
        raise UserError(
            f"{where}: canonical_object_space is in metres in the hand frame; |values| > 1 m look wrong"
        )
    return HandConfig(
        name=name,
        base_link=_str(doc["base_link"], f"{where}: base_link"),
        joints=joints,
        joint_limits={j: limits[j] for j in joints},
        fingers=tuple(fingers),
        static_links=static,
        contact_patches=tuple(patches),
        canonical_object_space=(lo, hi),
        description=str(doc.get("description", "")),
        source=source,
        raw=doc,
    )


def _cone(c, where: str) -> NormalCone:
    c = _dict(c, where)
    d = np.asarray(_vec(c.get("direction"), 3, f"{where}.direction"))
    n = np.linalg.norm(d)
    if n < 1e-9:
        raise UserError(f"{where}: direction must be non-zero")
    ang = c.get("max_angle_deg")
    if not isinstance(ang, (int, float)) or not 0 <= ang <= 180:
        raise UserError(f"{where}: max_angle_deg must be a number in [0, 180] (got {ang!r})")
    return NormalCone(tuple(float(x) for x in d / n), float(ang))


def _str(v, where: str) -> str:
    if not isinstance(v, str) or not v:
        raise UserError(f"{where}: expected a non-empty string (got {v!r})")
    return v


def _list(v, where: str) -> list:
    if not isinstance(v, list):
        raise UserError(f"{where}: expected a list (got {type(v).__name__})")
    return v


def _dict(v, where: str) -> dict:
    if not isinstance(v, dict):
        raise UserError(f"{where}: expected an object (got {type(v).__name__})")
    return v


def _vec(v, n: int, where: str) -> tuple[float, ...]:
    if not isinstance(v, list) or len(v) != n or not all(isinstance(x, (int, float)) for x in v):
        raise UserError(f"{where}: expected a list of {n} numbers (got {v!r})")
    return tuple(float(x) for x in v)
