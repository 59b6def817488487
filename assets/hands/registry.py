"""The hand registry: the built-in hands and any the user registers, each a model plus its config."""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

from dexray.assets.hands.builder import ROOT_MODES
from dexray.assets.hands.config import HandConfig, load_config
from dexray.assets.hands.models import HAND_BUILDERS
from dexray.assets.hands.surface import CollisionGeom, collision_geoms, sample_surface
from dexray.cluster.errors import UserError

CONFIG_DIR = Path(__file__).resolve().parent / "configs"


@dataclass
class HandAsset:
    """A hand ready for synthesis and simulation.

    - ``model``: the compiled ``MjModel``; ``mjcf``: its MJCF text (self-contained for built-in hands).
    - ``config``: the validated :class:`HandConfig` (q order = ``config.joints``, hand frame =
      ``config.base_link``).
    - ``root``: how the base body is held: "mocap" (pose it with ``data.mocap_pos/quat``), "free" (a free
      joint first in qpos) or "fixed".
    - ``model_hash``: sha256 of the MJCF text and the canonical config JSON; key caches (Contact Fields)
      on it.
    - ``excluded_pairs``: body pairs that never collide with each other (the model's ``<exclude>`` list,
      plus parent/child pairs); hand–hand collision checks outside MuJoCo should skip the same pairs.
    """

    name: str
    mjcf: str
    model: mujoco.MjModel
    config: HandConfig
    root: str
    model_hash: str
    excluded_pairs: frozenset[frozenset[str]] = field(repr=False)
    source: str = "builtin"

    @property
    def dof(self) -> int:
        return self.config.dof

    @cached_property
    def qpos_adr(self) -> np.ndarray:
        """qpos indices of ``config.joints`` (q order) in this model."""
        ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in self.config.joints]
        return self.model.jnt_qposadr[ids].copy()

    @cached_property
    def actuator_of(self) -> np.ndarray:
        """For each joint in q order, the index of the position actuator that drives it."""
        out = np.full(self.dof, -1)
        for a in range(self.model.nu):
            if self.model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
                jn = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_JOINT, self.model.actuator_trnid[a, 0])
                if jn in self.config.joints:
                    out[self.config.joints.index(jn)] = a
        return out

    def rest_q(self) -> np.ndarray:
        """q = 0 clipped into the config's joint limits (an open hand for the four built-in hands)."""
        return np.clip(0.0, self.config.lower(), self.config.upper())

    def set_q(self, data: mujoco.MjData, q: np.ndarray, *, ctrl: bool = True) -> None:
        """Write q (config order) into ``data.qpos`` and, with ``ctrl``, the matching actuator targets."""
        data.qpos[self.qpos_adr] = q
        if ctrl:
            ok = self.actuator_of >= 0
            data.ctrl[self.actuator_of[ok]] = np.asarray(q)[ok]

    def collision_geoms(self, links: list[str] | None = None) -> list[CollisionGeom]:
        """The colliding geoms of the hand's links (default: every body below the base, base included)."""
        return collision_geoms(self.model, links if links is not None else self.links)

    @cached_property
    def links(self) -> list[str]:
        base = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, self.config.base_link)
        sub = [base]
        for b in range(base + 1, self.model.nbody):
            if self.model.body_parentid[b] in sub:
                sub.append(b)
        return [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in sub]

    def sample_link_surface(self, link: str, n: int, rng=None) -> tuple[np.ndarray, np.ndarray]:
        """~``n`` points and outward normals on ``link``'s outer surface, in its body frame."""
        if link not in self.links:
            raise UserError(f"hand {self.name!r} has no link {link!r}")
        pts, nrm, _ = sample_surface(self.collision_geoms([link]), n, rng)
        return pts, nrm

    def sample_patch(self, patch: str, n: int, rng=None) -> tuple[np.ndarray, np.ndarray]:
        """~``n`` surface samples of ``link`` kept where the named contact patch's rules accept them."""
        p = next((p for p in self.config.contact_patches if p.name == patch), None)
        if p is None:
            raise UserError(f"hand {self.name!r} has no contact patch {patch!r}")
        pts, nrm = self.sample_link_surface(p.link, n, rng)
        keep = p.accepts(pts, nrm)
        return pts[keep], nrm[keep]

    def collides(self, body_a: str, body_b: str) -> bool:
        """Whether a hand–hand check should consider this pair of links."""
        return body_a != body_b and frozenset((body_a, body_b)) not in self.excluded_pairs


_USER: dict[str, tuple[Path, Path]] = {}


def list_hands() -> list[str]:
    return sorted(HAND_BUILDERS) + sorted(_USER)


def load_hand(name: str, root: str = "mocap") -> HandAsset:
    """The hand ``name`` (built in: allegro, leap, shadow, dclaw; or one given to :func:`register_hand`)."""
    if root not in ROOT_MODES:
        raise UserError(f"unknown hand root mode {root!r}; choose one of {', '.join(ROOT_MODES)}")
    if name in HAND_BUILDERS:
        builder = HAND_BUILDERS[name]()
        mjcf = builder.to_mjcf(root)
        model = mujoco.MjModel.from_xml_string(mjcf)
        config = load_config(CONFIG_DIR / f"{name}.json")
        config.validate(model)
        return _asset(name, mjcf, model, config, root, "builtin")
    if name in _USER:
        path, cfg = _USER[name]
        return _load_user(name, path, cfg, root)
    raise UserError(f"unknown hand {name!r}; known hands: {', '.join(list_hands())}")


def register_hand(name: str, model_path: str | Path, config_path: str | Path) -> HandAsset:
    """Register a user's hand from an MJCF (.xml) or URDF (.urdf) file and a hand config (JSON).

    The model and config are checked now: mimic joints (URDF ``<mimic>``, MJCF joint/tendon equality
    constraints) and config names the model lacks raise :class:`UserError`. Returns the loaded hand.
    """
    if name in HAND_BUILDERS:
        raise UserError(f"hand name {name!r} is taken by a built-in hand")
    model_path, config_path = Path(model_path), Path(config_path)
    asset = _load_user(name, model_path, config_path, "mocap")
    _USER[name] = (model_path, config_path)
    return asset


def unregister_hand(name: str) -> None:
    _USER.pop(name, None)


def _load_user(name: str, path: Path, config_path: Path, root: str) -> HandAsset:
    if not path.is_file():
        raise UserError(f"hand model not found: {path}")
    config = load_config(config_path)
    suffix = path.suffix.lower()
    if suffix not in (".xml", ".mjcf", ".urdf"):
        raise UserError(f"hand model {path}: expected an MJCF (.xml) or URDF (.urdf) file")
    if suffix == ".urdf":
        _reject_urdf_mimic(path)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # MuJoCo's parser error names the line
        raise UserError(f"hand model {path} does not load: {exc}") from None
    if suffix == ".urdf":
        spec.compiler.fusestatic = False
        spec.compiler.discardvisual = False
    base = spec.body(config.base_link)
    if base is None:
        raise UserError(
            f"hand config {config.name!r} does not match its model: "
            f"links not in the model: {config.base_link}"
        )
    if root in ("mocap", "free") and base.parent != spec.worldbody:
        raise UserError(f"hand {name!r}: base link {config.base_link!r} must be a child of the world body")
    if root == "free":
        base.add_freejoint(name=f"{name}_root")
    elif root == "mocap":
        base.mocap = True
    if not spec.actuators:
        for j in spec.joints:
            if j.type == mujoco.mjtJoint.mjJNT_HINGE:
                a = spec.add_actuator(name=f"act_{j.name}", target=j.name)
                a.trntype = mujoco.mjtTrn.mjTRN_JOINT
                a.set_to_position(kp=3.0, kv=0.05)
                a.ctrlrange = j.range
                a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    try:
        model = spec.compile()
    except Exception as exc:
        raise UserError(f"hand model {path} does not compile: {exc}") from None
    _reject_equality_couplings(model, path)
    config.validate(model)
    return _asset(name, spec.to_xml(), model, config, root, str(path))


def _reject_urdf_mimic(path: Path) -> None:
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise UserError(f"hand model {path} is not valid XML: {exc}") from None
    mimic = []
    for j in root.iter("joint"):
        m = j.find("mimic")
        if m is not None:
            mimic.append(f"{j.get('name')} (mimics {m.get('joint')})")
    if mimic:
        raise UserError(
            f"hand model {path} has mimic joints: {', '.join(mimic)}. Grasp synthesis needs every joint "
            "independently actuated; make these joints independent (remove <mimic>) or lock them"
        )


def _reject_equality_couplings(model: mujoco.MjModel, path: Path) -> None:
    coupled = []
    for e in range(model.neq):
        t = model.eq_type[e]
        if t == mujoco.mjtEq.mjEQ_JOINT:
            a = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.eq_obj1id[e])
            b = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.eq_obj2id[e])
            coupled.append(f"{a} = f({b})" if b else f"{a} fixed")
        elif t == mujoco.mjtEq.mjEQ_TENDON:
            coupled.append(
                f"tendon {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TENDON, model.eq_obj1id[e])}"
            )
    if coupled:
        raise UserError(
            f"hand model {path} couples joints through equality constraints (mimic joints): "
            f"{', '.join(coupled)}. "
            "Grasp synthesis needs every joint independently actuated; remove the <equality> couplings"
        )


def _asset(name, mjcf, model, config, root, source) -> HandAsset:
    h = hashlib.sha256()
    h.update(mjcf.encode())
    h.update(b"\0")
    h.update(config.to_json().encode())
    excluded = set()
    for b in range(1, model.nbody):
        p = model.body_parentid[b]
        if p > 0:
            excluded.add(frozenset((_bn(model, b), _bn(model, p))))
    for e in range(model.nexclude):
        sig = int(model.exclude_signature[e])
        excluded.add(frozenset((_bn(model, sig >> 16), _bn(model, sig & 0xFFFF))))
    return HandAsset(name, mjcf, model, config, root, h.hexdigest(), frozenset(excluded), source)


def _bn(model: mujoco.MjModel, b: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
