"""Finger dynamics of the G1's Dex3-1 hands: what VIRAL's finger system identification (§4.1) fits.

Per finger joint role (the seven joints of one hand; both hands share a role's values, as the two hands
are mirror images of one design) a `JointDynamics` holds the joint's armature (reflected rotor inertia),
its servo stiffness ``kp``, the joint's passive viscous damping (gearbox friction), the servo's
velocity gain ``kv`` and the joint's dry friction. SysID fits the first three, the digest's "armature,
stiffness and damping" (`FITTED`), and optionally the dry friction (`FITTED_WITH_FRICTION`); ``kv`` is
the D gain the controller commands, known on a real robot, so it is carried along but never fitted.

In a compiled MuJoCo model these are ``dof_armature``, the position actuator's ``gainprm[0] = kp`` and
``biasprm[1] = -kp``, ``dof_damping``, ``biasprm[2] = -kv`` and ``dof_frictionloss`` (dexray's hands are
built with critical ``dampratio`` servos and no joint damping, see `robot.add_position_servo`). `apply`
writes them into a model and refreshes the constants that depend on them (``mj_setConst``), so a fitted
file can be applied to the training scene after it is built.

`RIG_HAND` is the stand-in for the real hand: deliberately different from the nominal sim in the way a
high gear-ratio finger drive is (reflected inertia grows with the square of the ratio; gearbox
compliance and current limits soften the servo; the gearbox adds viscous friction the model lacks).
"""

from __future__ import annotations

import functools
import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from dexray.cluster.errors import UserError

FORMAT = "dexray-g1-hand-dynamics/1"
ROLES = ("thumb_0", "thumb_1", "thumb_2", "middle_0", "middle_1", "index_0", "index_1")
SIDES = ("left", "right")
FIELDS = ("armature", "stiffness", "damping", "servo_kv", "frictionloss")
FITTED = ("armature", "stiffness", "damping")
FITTED_WITH_FRICTION = (*FITTED, "frictionloss")


def joint_name(side: str, role: str) -> str:
    return f"{side}_hand_{role}_joint"


@dataclass(frozen=True)
class JointDynamics:
    """One finger joint: armature kg·m², stiffness (servo kp) N·m/rad, damping and servo kv N·m·s/rad,
    dry friction N·m."""

    armature: float
    stiffness: float
    damping: float
    servo_kv: float
    frictionloss: float

    def validate(self, what: str) -> None:
        vals = np.array([getattr(self, f) for f in FIELDS], dtype=float)
        if not np.all(np.isfinite(vals)) or self.armature <= 0 or self.stiffness <= 0 or min(vals) < 0:
            raise UserError(f"{what}: armature and stiffness must be > 0, the others ≥ 0, got {vals}")


@dataclass(frozen=True)
class HandDynamics:
    """`JointDynamics` per finger role (`ROLES`), shared by both hands."""

    joints: dict[str, JointDynamics]

    def __post_init__(self) -> None:
        if set(self.joints) != set(ROLES):
            raise UserError(f"hand dynamics need exactly the roles {ROLES}, got {sorted(self.joints)}")
        for role, jd in self.joints.items():
            jd.validate(f"hand dynamics of {role}")

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> HandDynamics:
        """The values built into `model` (the mean of the two hands where they differ)."""
        idx = HandIndex.of(model)
        vals = idx.read(model)  # [2, 7, 5]
        mean = vals.mean(axis=0)
        return cls({r: JointDynamics(*map(float, mean[i])) for i, r in enumerate(ROLES)})

    def scaled(self, **factors: float) -> HandDynamics:
        """Every role's fields multiplied, e.g. ``hd.scaled(armature=3.0)``."""
        return HandDynamics(
            {
                r: replace(j, **{k: getattr(j, k) * v for k, v in factors.items()})
                for r, j in self.joints.items()
            }
        )

    def array(self) -> np.ndarray:
        """[7, 5] in `ROLES` order, columns as `FIELDS`."""
        return np.array([[getattr(j, f) for f in FIELDS] for j in self._ordered()])

    @classmethod
    def from_array(cls, arr: np.ndarray) -> HandDynamics:
        arr = np.asarray(arr, dtype=float).reshape(len(ROLES), len(FIELDS))
        return cls({r: JointDynamics(*map(float, arr[i])) for i, r in enumerate(ROLES)})

    def _ordered(self) -> list[JointDynamics]:
        return [self.joints[r] for r in ROLES]

    def to_dict(self) -> dict:
        return {"format": FORMAT, "joints": {r: asdict(self.joints[r]) for r in ROLES}}

    @classmethod
    def from_dict(cls, d: dict, what: str = "hand dynamics") -> HandDynamics:
        if not isinstance(d, dict) or d.get("format") != FORMAT or not isinstance(d.get("joints"), dict):
            raise UserError(f"{what} is not a {FORMAT} file")
        try:
            joints = {r: JointDynamics(**{k: float(v) for k, v in j.items()}) for r, j in d["joints"].items()}
        except (TypeError, ValueError, AttributeError) as err:
            raise UserError(f"{what}: malformed joint entry ({err})") from None
        return cls(joints)

    def save(self, path: str | Path, extra: dict | None = None) -> Path:
        """Write JSON atomically; `extra` (e.g. fit statistics) is stored beside the values."""
        from dexray.cluster.rundir import atomic_write_text

        payload = self.to_dict() | ({"fit": extra} if extra else {})
        return atomic_write_text(path, json.dumps(payload, indent=2, default=float) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> HandDynamics:
        try:
            d = json.loads(Path(path).read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise UserError(f"cannot read hand dynamics {path}: {err}") from None
        return cls.from_dict(d, what=str(path))


@dataclass(frozen=True)
class HandIndex:
    """Model indices of the 14 finger joints as [side, role]: dof address and position actuator."""

    dof: np.ndarray  # [2, 7]
    qpos: np.ndarray  # [2, 7]
    actuator: np.ndarray  # [2, 7]

    @classmethod
    def of(cls, model: mujoco.MjModel) -> HandIndex:
        """Find the joints by canonical name (or prefixed, as `mapping` matches); each needs a position
        servo (kp > 0, bias −kp)."""
        from dexray.assets.g1.mapping import _resolve  # the one name-matching rule of the G1 mapping

        names = [model.joint(i).name for i in range(model.njnt)]
        servo = {
            int(model.actuator_trnid[a, 0]): a
            for a in range(model.nu)
            if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        }
        dof, qpos, act, missing = [], [], [], []
        for side in SIDES:
            for role in ROLES:
                name = joint_name(side, role)
                found = _resolve(names, name, {})
                j = -1 if found is None else found
                a = servo.get(j, -1)
                if j < 0 or a < 0 or not (model.actuator_gainprm[a, 0] > 0 > model.actuator_biasprm[a, 1]):
                    missing.append(name)
                    continue
                dof.append(model.jnt_dofadr[j])
                qpos.append(model.jnt_qposadr[j])
                act.append(a)
        if missing:
            raise UserError(f"model lacks finger joint(s) with position servos: {', '.join(missing)}")
        shape = (len(SIDES), len(ROLES))
        return cls(*(np.array(x, dtype=np.int64).reshape(shape) for x in (dof, qpos, act)))

    def read(self, model: mujoco.MjModel) -> np.ndarray:
        """[2, 7, 5]: the `FIELDS` of each finger joint in `model`."""
        return np.stack(
            [
                model.dof_armature[self.dof],
                model.actuator_gainprm[self.actuator, 0],
                model.dof_damping[self.dof],
                -model.actuator_biasprm[self.actuator, 2],
                model.dof_frictionloss[self.dof],
            ],
            axis=-1,
        )


def apply(model: mujoco.MjModel, params: HandDynamics, data: mujoco.MjData | None = None) -> None:
    """Write `params` into `model` (both hands) and recompute the constants depending on them.

    `mj_setConst` works in an MjData at qpos0; with `data` given it is used and its state restored
    afterwards (and forwarded), so applying to a running sim does not move it.
    """
    idx = HandIndex.of(model)
    arr = params.array()[None].repeat(len(SIDES), axis=0)  # [2, 7, 5]
    model.dof_armature[idx.dof] = arr[..., 0]
    model.actuator_gainprm[idx.actuator, 0] = arr[..., 1]
    model.actuator_biasprm[idx.actuator, 1] = -arr[..., 1]
    model.dof_damping[idx.dof] = arr[..., 2]
    model.actuator_biasprm[idx.actuator, 2] = -arr[..., 3]
    model.dof_frictionloss[idx.dof] = arr[..., 4]
    # dof_invweight0 (constraint softness) depends on the armature; mj_setConst refreshes it at qpos0
    if data is None:
        mujoco.mj_setConst(model, mujoco.MjData(model))
        return
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    mujoco.mj_setConst(model, data)
    mujoco.mj_setState(model, data, state, spec)
    mujoco.mj_forward(model, data)


@functools.cache
def nominal_hand() -> HandDynamics:
    """The values dexray's procedural G1 is built with (what the training sim uses unless told)."""
    from dexray.assets.g1.robot import build_robot_spec

    return HandDynamics.from_model(build_robot_spec().compile())


def _rig_hand() -> HandDynamics:
    """Nominal values of dexray's G1 hand, changed as a high gear-ratio drive differs (module doc)."""
    nominal = nominal_hand()
    # per role: armature ×, stiffness ×, gearbox viscous damping N·m·s/rad (the model has none)
    change = {
        "thumb_0": (3.5, 0.55, 0.10),
        "thumb_1": (3.0, 0.60, 0.12),
        "thumb_2": (2.5, 0.65, 0.08),
        "middle_0": (3.0, 0.60, 0.12),
        "middle_1": (2.5, 0.70, 0.08),
        "index_0": (3.0, 0.60, 0.12),
        "index_1": (2.5, 0.70, 0.08),
    }
    joints = {}
    for role, (fa, fk, damp) in change.items():
        j = nominal.joints[role]
        joints[role] = replace(j, armature=j.armature * fa, stiffness=j.stiffness * fk, damping=damp)
    return HandDynamics(joints)


RIG_HAND: HandDynamics = _rig_hand()


def resolve(spec: HandDynamics | str | Path) -> HandDynamics:
    """A hand from what a user names: a `HandDynamics`, "rig" (`RIG_HAND`) or a saved fit's path."""
    if isinstance(spec, HandDynamics):
        return spec
    return RIG_HAND if str(spec) == "rig" else HandDynamics.load(spec)
