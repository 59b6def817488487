"""A learned WBC policy (TorchScript) replaces the default controller through the same protocol."""

import importlib.util
import json

import numpy as np
import pytest
import torch

from dexray.actors.wbc.command import COMMAND_DIM, WBCCommand
from dexray.actors.wbc.learned import OBS_LAYOUT, LearnedWBCSpec, load_wbc_policy
from dexray.actors.wbc.protocol import WholeBodyController, run_controlled
from dexray.assets.g1.assist import assist_ids
from dexray.assets.g1.layout import LEG_JOINT_NAMES, default_vector, hand_closure
from dexray.assets.g1.scene import SceneConfig, build_scene
from dexray.cluster.errors import UserError

# torch ≥ 2.10 deprecates TorchScript; the tiny test policies are still made with it on purpose
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


class ObsSizePolicy(torch.nn.Module):
    """Outputs `n` copies of 1e-3 × (observation width): the targets reveal what the network saw."""

    def __init__(self, n: int):
        super().__init__()
        self.n = n

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        width = torch.full((obs.shape[0], self.n), float(obs.shape[1]))
        return width * 1e-3 + 0.0 * obs[:, : self.n]


def _save(module, path, meta=None):
    files = {"wbc.json": json.dumps(meta)} if meta is not None else {}
    torch.jit.save(torch.jit.script(module), str(path), _extra_files=files)
    return path


@pytest.fixture()
def scene():
    return build_scene(SceneConfig(seed=0, objects=(), tables=False))


def test_a_torchscript_policy_drives_the_legs_through_the_protocol(scene, tmp_path):
    wbc = load_wbc_policy(_save(ObsSizePolicy(12), tmp_path / "wbc.pt"))
    assert isinstance(wbc, WholeBodyController)
    data = scene.make_data()
    wbc.reset(scene.model, data)
    cmd = WBCCommand().with_fingers(hand_closure("left", 0.5))
    ctrl = wbc(cmd, scene.model, data)
    obs_dim = COMMAND_DIM + 6 + 2 * 29 + 12
    assert wbc.spec.obs_dim == obs_dim == 111
    jmap = scene.jmap
    legs = ctrl[jmap.actuator_ids[jmap.leg]]
    np.testing.assert_allclose(legs, default_vector(LEG_JOINT_NAMES) + 0.25 * obs_dim * 1e-3, atol=1e-6)
    np.testing.assert_allclose(ctrl[jmap.actuator_ids[jmap.hand]], cmd.fingers)  # fingers follow the command
    ids = assist_ids(scene.model)
    assert np.all(scene.model.actuator_gainprm[ids, 0] == 0.0)  # a learned WBC balances on its own
    run_controlled(wbc, cmd, scene.model, data, 5)
    assert np.all(np.isfinite(data.qpos))


def test_the_policy_spec_comes_from_the_file(scene, tmp_path):
    waist = ["waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"]
    meta = {"output_joints": waist, "action_scale": 0.5, "control_dt": 0.04, "obs_layout": OBS_LAYOUT}
    wbc = load_wbc_policy(_save(ObsSizePolicy(3), tmp_path / "waist.pt", meta))
    assert wbc.control_dt == 0.04 and wbc.spec.output_joints == tuple(waist)
    data = scene.make_data()
    wbc.reset(scene.model, data)
    ctrl = wbc(WBCCommand(), scene.model, data)
    idx = scene.jmap.indices(tuple(waist))
    obs_dim = COMMAND_DIM + 6 + 58 + 3
    np.testing.assert_allclose(ctrl[scene.jmap.actuator_ids[idx]], 0.5 * obs_dim * 1e-3, atol=1e-6)


def test_bad_policies_are_user_errors(scene, tmp_path):
    data = scene.make_data()
    wrong = load_wbc_policy(_save(ObsSizePolicy(5), tmp_path / "five.pt"))
    with pytest.raises(UserError, match="returns 5 values"):
        wrong.reset(scene.model, data)
    with pytest.raises(UserError, match="not found"):
        load_wbc_policy(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torchscript file")
    with pytest.raises(UserError, match="cannot load TorchScript"):
        load_wbc_policy(junk)
    with pytest.raises(UserError, match="observation layout"):
        LearnedWBCSpec.from_json(json.dumps({"obs_layout": "other-v9"}), "x.pt")
    with pytest.raises(UserError, match="elbow_joint_typo"):
        LearnedWBCSpec.from_json(json.dumps({"output_joints": ["elbow_joint_typo"]}), "x.pt")


@pytest.mark.skipif(importlib.util.find_spec("onnxruntime") is not None, reason="onnxruntime is installed")
def test_onnx_without_onnxruntime_says_so(tmp_path):
    path = tmp_path / "wbc.onnx"
    path.write_bytes(b"\x08\x07")
    with pytest.raises(UserError, match="onnxruntime"):
        load_wbc_policy(path)
