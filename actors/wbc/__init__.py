"""Whole-body control of the G1: the command API the teacher acts through, and the controllers behind it.

- `command`: `WBCCommand` (base velocity, height, upper-body and finger targets) with units and limits;
- `protocol`: the `WholeBodyController` seam and the control loop `run_controlled`;
- `assisted`: the default controller (kinematic stepping gait + bounded, logged base assist);
- `learned`: a TorchScript/ONNX WBC policy behind the same protocol (`load_wbc_policy`);
- `gait`, `arm_ik`: leg IK and stepping, arm IK for scripted reaches; `rates`: throughput.
"""

from dexray.actors.wbc.assisted import AssistedWBC, AssistedWBCConfig
from dexray.actors.wbc.command import COMMAND_DIM, WBCCommand, bounds
from dexray.actors.wbc.learned import LearnedWBC, LearnedWBCSpec, load_wbc_policy
from dexray.actors.wbc.protocol import WholeBodyController, run_controlled

__all__ = [
    "COMMAND_DIM",
    "AssistedWBC",
    "AssistedWBCConfig",
    "LearnedWBC",
    "LearnedWBCSpec",
    "WBCCommand",
    "WholeBodyController",
    "bounds",
    "load_wbc_policy",
    "run_controlled",
]
