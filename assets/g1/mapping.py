"""Joint mapping: find the G1's 43 canonical joints, their servos and key bodies in any compiled model.

Everything downstream (the WBC, envs, demos) indexes the robot through a `G1JointMap`, never through raw
model indices, so dexray's procedural G1 and a user-supplied G1 MJCF (for example MuJoCo Menagerie's
``g1_with_hands.xml``) are driven by the same code. A model joint matches a canonical name when its name
equals it, equals it without the ``_joint`` suffix, or ends with it after a separator (``/``, ``:``,
``-``), so prefixes added by ``MjSpec.attach`` are fine; `aliases` maps further names explicitly.
A model lacking joints or servos the mapping needs is a user mistake: the error names every one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

from dexray.assets.g1.layout import (
    BODY_JOINT_NAMES,
    HAND_JOINT_NAMES,
    JOINT_NAMES,
    LEG_JOINT_NAMES,
    UPPER_BODY_JOINT_NAMES,
)
from dexray.cluster.errors import UserError

_SEPARATORS = ("/", ":", "-")
_FOOT_BODIES = ("left_ankle_roll_link", "right_ankle_roll_link")
_PALM_BODIES = ("left_wrist_yaw_link", "right_wrist_yaw_link")
_TORSO_BODY = "torso_link"


def _candidates(canonical: str) -> tuple[str, ...]:
    short = canonical.removesuffix("_joint")
    return (canonical, short) if short != canonical else (canonical,)


def _resolve(names: list[str], canonical: str, aliases: Mapping[str, str]) -> int | None:
    """Index of the model name matching `canonical`, or None; several matches are ambiguous."""
    if canonical in aliases:
        alias = aliases[canonical]
        return names.index(alias) if alias in names else None
    for cand in _candidates(canonical):
        if cand in names:
            return names.index(cand)
    hits = [
        i
        for i, n in enumerate(names)
        for cand in _candidates(canonical)
        if n.endswith(tuple(s + cand for s in _SEPARATORS))
    ]
    if len(set(hits)) > 1:
        raise UserError(
            f"G1 joint {canonical!r} matches several joints: {sorted(names[i] for i in set(hits))}"
        )
    return hits[0] if hits else None


def _body_by_suffix(model: mujoco.MjModel, canonical: str) -> int:
    names = [model.body(i).name for i in range(model.nbody)]
    idx = _resolve(names, canonical, {})
    return -1 if idx is None else idx


@dataclass(frozen=True)
class G1JointMap:
    """Model indices of the canonical G1 joints (in `layout.JOINT_NAMES` order) and of key bodies."""

    names: tuple[str, ...]
    joint_ids: np.ndarray
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuator_ids: np.ndarray
    base_joint: int
    base_qpos_adr: int
    base_dof_adr: int
    pelvis_body: int
    torso_body: int
    foot_bodies: tuple[int, int]
    palm_bodies: tuple[int, int]
    foot_sites: tuple[int, ...]

    @classmethod
    def from_model(cls, model: mujoco.MjModel, aliases: Mapping[str, str] | None = None, what: str = "model"):
        """Map `model`; raise `UserError` naming every canonical joint or servo it lacks."""
        aliases = dict(aliases or {})
        jnames = [model.joint(i).name for i in range(model.njnt)]
        joint_ids, missing = [], []
        for c in JOINT_NAMES:
            idx = _resolve(jnames, c, aliases)
            if idx is None or model.jnt_type[idx] != mujoco.mjtJoint.mjJNT_HINGE:
                missing.append(c)
            joint_ids.append(-1 if idx is None else idx)
        if missing:
            raise UserError(
                f"{what} lacks {len(missing)} G1 joint(s) the mapping needs: {', '.join(missing)}"
            )
        joint_ids = np.array(joint_ids)
        free = np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
        if free.size == 0:
            raise UserError(f"{what} has no free joint: the G1 pelvis must float")
        base = int(free[np.argmin(model.jnt_bodyid[free])])
        act_of_joint = {}
        for a in range(model.nu):
            if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
                act_of_joint.setdefault(int(model.actuator_trnid[a, 0]), a)
        no_servo = [c for c, j in zip(JOINT_NAMES, joint_ids) if j not in act_of_joint]
        if no_servo:
            raise UserError(f"{what} lacks actuators for G1 joint(s): {', '.join(no_servo)}")
        actuator_ids = np.array([act_of_joint[j] for j in joint_ids])
        not_position = [
            c
            for c, a in zip(JOINT_NAMES, actuator_ids)
            if not (model.actuator_biasprm[a, 1] < 0 and model.actuator_gainprm[a, 0] > 0)
        ]
        if not_position:
            raise UserError(
                f"{what}: the WBC drives position servos; these G1 joints have other actuators: "
                + ", ".join(not_position)
            )
        torso = _body_by_suffix(model, _TORSO_BODY)
        feet = tuple(_body_by_suffix(model, b) for b in _FOOT_BODIES)
        palms = tuple(_body_by_suffix(model, b) for b in _PALM_BODIES)
        lacking = [
            n for n, b in zip((_TORSO_BODY,) + _FOOT_BODIES + _PALM_BODIES, (torso,) + feet + palms) if b < 0
        ]
        if lacking:
            raise UserError(f"{what} lacks G1 bodies the mapping needs: {', '.join(lacking)}")
        snames = [model.site(i).name for i in range(model.nsite)]
        foot_sites = tuple(_resolve(snames, f"{s}_foot", {}) for s in ("left", "right"))
        foot_sites = tuple(s for s in foot_sites if s is not None)
        return cls(
            names=JOINT_NAMES,
            joint_ids=joint_ids,
            qpos_adr=model.jnt_qposadr[joint_ids].copy(),
            dof_adr=model.jnt_dofadr[joint_ids].copy(),
            actuator_ids=actuator_ids,
            base_joint=base,
            base_qpos_adr=int(model.jnt_qposadr[base]),
            base_dof_adr=int(model.jnt_dofadr[base]),
            pelvis_body=int(model.jnt_bodyid[base]),
            torso_body=torso,
            foot_bodies=feet,
            palm_bodies=palms,
            foot_sites=foot_sites,
        )

    def indices(self, names: tuple[str, ...]) -> np.ndarray:
        """Positions of `names` within the canonical order (to slice qpos_adr, actuator_ids, ...)."""
        pos = {n: i for i, n in enumerate(self.names)}
        return np.array([pos[n] for n in names])

    @cached_property
    def leg(self) -> np.ndarray:
        return self.indices(LEG_JOINT_NAMES)

    @cached_property
    def upper(self) -> np.ndarray:
        return self.indices(UPPER_BODY_JOINT_NAMES)

    @cached_property
    def hand(self) -> np.ndarray:
        return self.indices(HAND_JOINT_NAMES)

    @cached_property
    def body(self) -> np.ndarray:
        return self.indices(BODY_JOINT_NAMES)


def load_user_g1(path: str | Path, aliases: Mapping[str, str] | None = None) -> mujoco.MjSpec:
    """Load a user G1 MJCF as a spec and check it maps; bad path, bad XML or missing joints → UserError.

    The spec can be passed to `dexray.assets.g1.scene.build_scene(robot=...)`. Mesh and texture paths
    resolve relative to the file, as MuJoCo does.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"G1 MJCF not found: {path}")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        model = spec.compile()
    except Exception as err:  # MuJoCo raises ValueError with its parser message
        raise UserError(f"cannot load G1 MJCF {path}: {str(err).strip().splitlines()[0]}") from None
    G1JointMap.from_model(model, aliases, what=f"G1 MJCF {path}")
    return spec
