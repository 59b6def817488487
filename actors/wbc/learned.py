"""A learned WBC policy (TorchScript, or ONNX when onnxruntime is installed) behind the WBC protocol.

This is the seam through which a real whole-body controller (a HOMIE-like lower-body policy, say)
replaces the assisted default without the teacher noticing: both are `WholeBodyController`s taking the
same `WBCCommand`. The exported network sees one flat float32 observation and returns offsets for the
joints it controls; the adapter does the rest.

Observation (``OBS_LAYOUT = "dexray-wbc-obs-v1"``), concatenated in this order:

===========================  ======  =================================================================
entry                        size    meaning
===========================  ======  =================================================================
command                      35      `WBCCommand.to_vector()` (clipped to `command.bounds()`)
base angular velocity        3       pelvis frame, rad/s
projected gravity            3       unit gravity vector in the pelvis frame
body joint positions         29      q − default pose, `layout.BODY_JOINT_NAMES` order, rad
body joint velocities        29      rad/s, same order
previous action              n_out   the network's last output
===========================  ======  =================================================================

Output: ``n_out`` values; joint i of ``output_joints`` gets the target default_i + action_scale · out_i.
Body joints the network does not control follow the command (waist and arms) or the default pose
(legs); fingers always follow the command. The defaults (``output_joints`` = the 12 leg joints,
``action_scale`` 0.25, ``control_dt`` 0.02 s) can be overridden by a ``wbc.json`` stored inside the
TorchScript file (``torch.jit.save(m, path, _extra_files={"wbc.json": ...})``) or next to an ONNX file
(``<name>.wbc.json``). A learned WBC balances itself, so `reset` switches the base-assist rig off.
"""

from __future__ import annotations

import importlib.util
import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from dexray.actors.wbc.command import COMMAND_DIM, FINGER_SLICE, UPPER_SLICE, WBCCommand, bounds
from dexray.actors.wbc.protocol import servo_limits, upper_body_ctrl
from dexray.assets.g1.assist import disable_base_assist
from dexray.assets.g1.layout import BODY_JOINT_NAMES, LEG_JOINT_NAMES, N_BODY, default_vector
from dexray.assets.g1.mapping import G1JointMap
from dexray.cluster.errors import UserError

OBS_LAYOUT = "dexray-wbc-obs-v1"


@dataclass(frozen=True)
class LearnedWBCSpec:
    """How to drive an exported WBC network (see the module docstring)."""

    output_joints: tuple[str, ...] = LEG_JOINT_NAMES
    action_scale: float = 0.25
    control_dt: float = 0.02
    obs_layout: str = OBS_LAYOUT
    extra: dict = field(default_factory=dict)

    @property
    def obs_dim(self) -> int:
        return COMMAND_DIM + 6 + 2 * N_BODY + len(self.output_joints)

    @classmethod
    def from_json(cls, text: str, source: str) -> LearnedWBCSpec:
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as err:
            raise UserError(f"{source}: wbc.json is not valid JSON ({err.msg})") from None
        known = {"output_joints", "action_scale", "control_dt", "obs_layout"}
        spec = cls(
            output_joints=tuple(raw.get("output_joints", LEG_JOINT_NAMES)),
            action_scale=float(raw.get("action_scale", 0.25)),
            control_dt=float(raw.get("control_dt", 0.02)),
            obs_layout=str(raw.get("obs_layout", OBS_LAYOUT)),
            extra={k: v for k, v in raw.items() if k not in known},
        )
        if spec.obs_layout != OBS_LAYOUT:
            raise UserError(
                f"{source}: WBC observation layout {spec.obs_layout!r}, this dexray reads {OBS_LAYOUT!r}"
            )
        unknown = [j for j in spec.output_joints if j not in BODY_JOINT_NAMES]
        if unknown:
            raise UserError(f"{source}: output_joints names unknown G1 body joints: {', '.join(unknown)}")
        return spec


def wbc_observation(
    jmap: G1JointMap,
    data: mujoco.MjData,
    command_vec: np.ndarray,
    default_q: np.ndarray,
    last_action: np.ndarray,
) -> np.ndarray:
    """The `OBS_LAYOUT` observation vector (float32)."""
    body = jmap.body
    rot = data.xmat[jmap.pelvis_body].reshape(3, 3)
    ang_vel = data.qvel[jmap.base_dof_adr + 3 : jmap.base_dof_adr + 6]  # free joint: local frame
    gravity = rot.T @ np.array([0.0, 0.0, -1.0])
    q = data.qpos[jmap.qpos_adr[body]] - default_q
    qd = data.qvel[jmap.dof_adr[body]]
    return np.concatenate([command_vec, ang_vel, gravity, q, qd, last_action]).astype(np.float32)


class _TorchScriptRunner:
    def __init__(self, path: Path):
        import torch

        files = {"wbc.json": ""}
        try:
            with warnings.catch_warnings():  # torch ≥ 2.10 marks TorchScript deprecated; it still loads
                warnings.simplefilter("ignore", DeprecationWarning)
                self.module = torch.jit.load(str(path), map_location="cpu", _extra_files=files)
        except Exception as err:  # torch raises RuntimeError with a long message
            raise UserError(
                f"cannot load TorchScript WBC {path}: {str(err).strip().splitlines()[0]}"
            ) from None
        self.module.eval()
        self.meta = files["wbc.json"] or None
        self._torch = torch

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        with self._torch.inference_mode():
            out = self.module(self._torch.from_numpy(obs[None]))
        return out.detach().cpu().numpy().reshape(-1).astype(np.float64)


class _OnnxRunner:
    def __init__(self, path: Path):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        self.input = self.session.get_inputs()[0].name
        side = path.with_suffix(".wbc.json")
        self.meta = side.read_text() if side.is_file() else None

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.session.run(None, {self.input: obs[None]})[0], dtype=np.float64).reshape(-1)


class LearnedWBC:
    """`WholeBodyController` running an exported network (`runner`) with the `OBS_LAYOUT` interface."""

    def __init__(self, runner, spec: LearnedWBCSpec, source: str = "WBC policy"):
        self.runner, self.spec, self.source = runner, spec, source
        self.control_dt = spec.control_dt
        self.diagnostics: dict[str, float] = {}

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.jmap = G1JointMap.from_model(model)
        self.limits = servo_limits(self.jmap, model)
        disable_base_assist(model)
        self.default_q = default_vector(BODY_JOINT_NAMES)
        self.out_idx = self.jmap.indices(self.spec.output_joints)
        self.out_default = default_vector(self.spec.output_joints)
        self.leg_default = default_vector(LEG_JOINT_NAMES)
        self.last_action = np.zeros(len(self.spec.output_joints))
        mujoco.mj_kinematics(model, data)
        probe = self.runner(
            wbc_observation(self.jmap, data, WBCCommand().to_vector(), self.default_q, self.last_action)
        )
        if probe.shape != self.last_action.shape:
            raise UserError(
                f"{self.source}: the network returns {probe.size} values, its spec names "
                f"{len(self.spec.output_joints)} output joints"
            )

    def __call__(self, command: WBCCommand, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        vec = np.clip(command.to_vector(), *bounds())
        obs = wbc_observation(self.jmap, data, vec, self.default_q, self.last_action)
        if obs.shape != (self.spec.obs_dim,):
            raise RuntimeError(f"observation has {obs.size} entries, expected {self.spec.obs_dim}")
        action = self.runner(obs)
        self.last_action = action
        ctrl = data.ctrl.copy()
        lo, hi = self.limits
        leg = self.jmap.leg
        ctrl[self.jmap.actuator_ids[leg]] = self.leg_default
        upper_body_ctrl(self.jmap, model, data, vec[UPPER_SLICE], vec[FINGER_SLICE], ctrl, self.limits)
        targets = self.out_default + self.spec.action_scale * action
        idx = self.out_idx
        ctrl[self.jmap.actuator_ids[idx]] = np.clip(targets, lo[idx], hi[idx])
        return ctrl


def load_wbc_policy(path: str | Path) -> LearnedWBC:
    """Load a TorchScript (``.pt``, ``.ts``, ...) or ONNX (``.onnx``) WBC; mistakes are UserErrors."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"WBC policy not found: {path}")
    if path.suffix == ".onnx":
        if importlib.util.find_spec("onnxruntime") is None:
            raise UserError(f"{path}: ONNX WBC policies need onnxruntime, which is not installed")
        runner = _OnnxRunner(path)
    else:
        runner = _TorchScriptRunner(path)
    spec = LearnedWBCSpec.from_json(runner.meta, str(path)) if runner.meta else LearnedWBCSpec()
    return LearnedWBC(runner, spec, source=str(path))
