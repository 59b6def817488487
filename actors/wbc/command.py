"""The WBC command: what a teacher or student policy sets instead of motor targets (VIRAL's "WBC as API").

A `WBCCommand` holds the base velocity in the robot's heading frame, the pelvis height, joint targets for
the upper body (waist and both arms) and for the fingers. `to_vector` / `from_vector` give the flat
layout that delta actions accumulate into; `bounds()` gives its per-entry limits, and every controller
clips commands to them, so a policy can never ask for more than the limits below.

Vector layout (35 entries, `COMMAND_DIM`):

=====  ==========================  =====  ===========================================
index  entry                       unit   limits
=====  ==========================  =====  ===========================================
0      vx, forward                 m/s    [-0.4, 0.7]
1      vy, to the left             m/s    [-0.3, 0.3]
2      yaw rate, counter-clockwise rad/s  [-1.0, 1.0]
3      pelvis height above floor   m      [0.60, 0.75], default 0.74
4–20   waist (3) and arms (2×7)    rad    joint ranges, in `layout.UPPER_BODY_JOINT_NAMES` order
21–34  fingers (2×7)               rad    joint ranges, in `layout.HAND_JOINT_NAMES` order
=====  ==========================  =====  ===========================================
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from dexray.assets.g1.layout import (
    HAND_JOINT_NAMES,
    HAND_JOINTS,
    N_HAND,
    N_UPPER,
    UPPER_BODY_JOINT_NAMES,
    UPPER_BODY_JOINTS,
    default_vector,
    limits,
)

VX_RANGE = (-0.4, 0.7)
VY_RANGE = (-0.3, 0.3)
YAW_RATE_RANGE = (-1.0, 1.0)
HEIGHT_RANGE = (0.60, 0.75)
DEFAULT_HEIGHT = 0.74
COMMAND_DIM = 4 + N_UPPER + N_HAND
BASE_SLICE, UPPER_SLICE, FINGER_SLICE = slice(0, 4), slice(4, 4 + N_UPPER), slice(4 + N_UPPER, COMMAND_DIM)


def _default_upper() -> np.ndarray:
    return default_vector(UPPER_BODY_JOINT_NAMES)


def _default_fingers() -> np.ndarray:
    return default_vector(HAND_JOINT_NAMES)


@dataclass
class WBCCommand:
    """One command for the whole-body controller (units and limits in the module docstring)."""

    vx: float = 0.0
    vy: float = 0.0
    yaw_rate: float = 0.0
    height: float = DEFAULT_HEIGHT
    upper_body: np.ndarray = field(default_factory=_default_upper)
    fingers: np.ndarray = field(default_factory=_default_fingers)

    def to_vector(self) -> np.ndarray:
        return np.concatenate(
            [
                [self.vx, self.vy, self.yaw_rate, self.height],
                np.asarray(self.upper_body),
                np.asarray(self.fingers),
            ]
        ).astype(np.float64)

    @classmethod
    def from_vector(cls, vec) -> WBCCommand:
        v = np.asarray(vec, dtype=np.float64)
        if v.shape != (COMMAND_DIM,):
            raise ValueError(f"a WBC command vector has {COMMAND_DIM} entries, got shape {v.shape}")
        return cls(
            float(v[0]), float(v[1]), float(v[2]), float(v[3]), v[UPPER_SLICE].copy(), v[FINGER_SLICE].copy()
        )

    def clipped(self) -> WBCCommand:
        lo, hi = bounds()
        return WBCCommand.from_vector(np.clip(self.to_vector(), lo, hi))

    def with_fingers(self, targets: dict[str, float]) -> WBCCommand:
        """A copy with the named finger joints set (names from `layout.HAND_JOINT_NAMES`)."""
        f = np.array(self.fingers, dtype=np.float64)
        for name, value in targets.items():
            f[HAND_JOINT_NAMES.index(name)] = value
        return WBCCommand(self.vx, self.vy, self.yaw_rate, self.height, np.array(self.upper_body), f)

    def with_upper(self, targets: dict[str, float]) -> WBCCommand:
        """A copy with the named upper-body joints set (names from `layout.UPPER_BODY_JOINT_NAMES`)."""
        u = np.array(self.upper_body, dtype=np.float64)
        for name, value in targets.items():
            u[UPPER_BODY_JOINT_NAMES.index(name)] = value
        return WBCCommand(self.vx, self.vy, self.yaw_rate, self.height, u, np.array(self.fingers))


@functools.cache
def _bounds() -> tuple[np.ndarray, np.ndarray]:
    up_lo, up_hi = limits(UPPER_BODY_JOINTS)
    f_lo, f_hi = limits(HAND_JOINTS)
    lo = np.concatenate([[VX_RANGE[0], VY_RANGE[0], YAW_RATE_RANGE[0], HEIGHT_RANGE[0]], up_lo, f_lo])
    hi = np.concatenate([[VX_RANGE[1], VY_RANGE[1], YAW_RATE_RANGE[1], HEIGHT_RANGE[1]], up_hi, f_hi])
    lo.flags.writeable = hi.flags.writeable = False
    return lo, hi


def bounds() -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the command vector (read-only arrays)."""
    return _bounds()
