"""Stage-based rewards of `dexray/G1PlacePick-v0`: the digest's forms with consistent signs.

Each stage pays a shaped term in [0, 1] (a kernel of what the stage is about), weighted per stage, plus
a bonus when a stage ends, a larger one when a cycle completes, a penalty when the episode fails, and a
small cost on action magnitude (with delta actions that is the rate of change of the command); the
total is multiplied by `scale`:

=========  ==================================================================================  =========
stage      shaped term                                                                          digest
=========  ==================================================================================  =========
walk       ½·exp(−4(d_obj − d₀)²) + ½·exp(−‖p − p_stand‖/0.25 − |ψ − ψ_stand|)                r_walk
preplace   exp(−10‖p_obj − p_preplace‖)                                                          —
place      exp(−10 d_obj,target) − w_f·tanh(f_hand,obj/20)·[d_obj,target < 3 cm]                r_place
grasp      ⅓·exp(−‖p − p_stand‖/0.25) + ⅓·exp(−10 d_palm,obj) + ⅙·tanh(f_grasp/10) + ⅙·lift       r_grasp
turn       exp(−|ψ − ψ_target|)·[object held]                                                    r_turn
=========  ==================================================================================  =========

Sign choices (the blog's forms are schematic): distances enter as decaying kernels so that every
shaped term rises towards the stage's goal (the blog's "+ d_hand_object" would reward moving away);
the placing finger-force term is a penalty, but only once the object is on its target, so it asks the
hand to let go there and not earlier; |ψ − ψ_target| is a cost turned into the kernel exp(−|·|) to keep
all stage terms on one scale. d₀ = 0.45 m in the blog's walk kernel is replaced by the distance from
the stand pose to the spot in this scene (0.36 m, `walk_distance`). Lift is (z − z_rest)/lift_height
clipped to [0, 1] (Dig's r_grasp-z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dexray.actors.envs.g1_task import GRASP, PLACE, PREPLACE, TURN, WALK


@dataclass(frozen=True)
class RewardConfig:
    stage_weights: tuple[float, float, float, float, float] = (1.0, 1.0, 1.0, 1.0, 1.0)
    walk_distance: float = 0.36  # m, d₀ of the walk kernel
    place_force_weight: float = 0.5
    stage_bonus: float = 2.0
    cycle_bonus: float = 10.0
    failure_penalty: float = 10.0
    action_cost: float = 0.01  # × mean squared normalised action
    scale: float = 1.0  # multiplies the total (the teacher run uses 0.05 so values stay O(10) at γ = 0.998)


@dataclass
class StageMeasure:
    """What the shaped terms read, all in world metres/radians/newtons (filled by the env)."""

    pelvis_xy: np.ndarray
    yaw: float
    stand_xy: np.ndarray
    stand_yaw: float
    target_xy: np.ndarray  # the spot the walk heads for
    held_pos: np.ndarray | None  # centre of the object in the hand (None: empty hand)
    preplace: np.ndarray | None
    place_target: np.ndarray | None
    hand_force_held: float  # right hand on the held object (N)
    grasp_obj: np.ndarray | None  # centre of the object to pick up
    palm: np.ndarray  # right palm site
    grasp_force: float  # right hand on the object to pick up (N)
    lift: float  # (z − z_rest) / lift_height of the object to pick up
    turn_yaw: float
    holding: bool


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def shaped(stage: int, m: StageMeasure, cfg: RewardConfig) -> float:
    """The shaped term of `stage` in [−w_f, 1]."""
    stand = math.exp(-float(np.linalg.norm(m.pelvis_xy - m.stand_xy)) / 0.25)
    if stage == WALK:
        d = float(np.linalg.norm(m.pelvis_xy - m.target_xy))
        heading = abs(_wrap(m.yaw - m.stand_yaw))
        return 0.5 * math.exp(-4.0 * (d - cfg.walk_distance) ** 2) + 0.5 * stand * math.exp(-heading)
    if stage == PREPLACE:
        if m.held_pos is None or m.preplace is None:
            return 0.0
        return math.exp(-10.0 * float(np.linalg.norm(m.held_pos - m.preplace)))
    if stage == PLACE:
        if m.held_pos is None or m.place_target is None:
            return 0.0
        d = float(np.linalg.norm(m.held_pos - m.place_target))
        penalty = cfg.place_force_weight * math.tanh(m.hand_force_held / 20.0) if d < 0.03 else 0.0
        return math.exp(-10.0 * d) - penalty
    if stage == GRASP:
        if m.grasp_obj is None:
            return 0.0
        reach = math.exp(-10.0 * float(np.linalg.norm(m.palm - m.grasp_obj)))
        lift = float(np.clip(m.lift, 0.0, 1.0))
        return stand / 3 + reach / 3 + math.tanh(m.grasp_force / 10.0) / 6 + lift / 6
    if stage == TURN:
        return math.exp(-abs(_wrap(m.yaw - m.turn_yaw))) if m.holding else 0.0
    raise ValueError(stage)


def step_reward(
    stage: int,
    m: StageMeasure,
    cfg: RewardConfig,
    advanced: int,
    cycle_done: bool,
    failed: bool,
    action: np.ndarray,
) -> tuple[float, dict[str, float]]:
    """Total reward of one step and its parts (for logging)."""
    parts = {
        "shaped": cfg.stage_weights[stage] * shaped(stage, m, cfg),
        "stage_bonus": cfg.stage_bonus * advanced,
        "cycle_bonus": cfg.cycle_bonus * float(cycle_done),
        "failure": -cfg.failure_penalty * float(failed),
        "action": -cfg.action_cost * float(np.mean(np.square(action))),
    }
    return cfg.scale * float(sum(parts.values())), parts


__all__ = [
    "RewardConfig",
    "StageMeasure",
    "shaped",
    "step_reward",
    "WALK",
    "PREPLACE",
    "PLACE",
    "GRASP",
    "TURN",
]
