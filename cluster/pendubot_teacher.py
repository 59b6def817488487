"""The energy+LQR baseline's balancing law as a BC target for TQC's actor regulariser (``tqc.bc_weight``).

Why: on the acceleration plant every θ1 with link 2 upright and still is an equilibrium, and the seed's
reward barely pays for link-1 accuracy, so TQC settles at a biased one (θ1 − τ ≈ 0.1–0.2 rad) with u ≈ 0.
The LQR has no such bias. Pulling the actor towards u = −K e only where the LQR itself would balance
(cost-to-go eᵀSe below the baseline's hand-over threshold) fixes the hold and leaves the learned swing-up
and recovery to the critic. The same holds on the C.1 torque plant (target 0, its own LQR), where plain
TQC learned a swing-up but then only wobbled about the top. The law runs in torch on replay observations,
so it costs the learner a few small tensor operations per update.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from dexray.actors.envs.pendubot_dynamics import state_from_observation

TARGETS = (-math.pi / 6, 0.0, math.pi / 6)


def _wrap(a: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


class LQRTeacher:
    """``teacher(obs [B, 7]) -> (a_T [B, 1] in [-1, 1], gate [B])`` for the pendubot's 7-D observation.

    ``controller`` is an ``EnergyLQRAccel`` or ``EnergyLQRTorque`` (planners/pendubot_control.py); its LQR
    (K, S) for each target gives a_T = clip(−K e, ±u_max) / u_max with e = x − x*(τ), and the gate is
    eᵀSe < ``gate_cost`` (default: the controller's own hand-over threshold ``rho_in``). Observations whose
    τ is not one of ``targets`` use the nearest one.

    With ``with_swing_up``, states outside the gate get the controller's own swing-up law as their target
    (gate 1 everywhere): the whole baseline, less its hysteresis, becomes the regulariser. Why: on the C.1
    torque plant TQC swung link 2 round and round and rarely reached the LQR's region at all.
    """

    def __init__(
        self, controller, targets=TARGETS, gate_cost: float | None = None, with_swing_up: bool = False
    ):
        self.controller, self.with_swing_up = controller, with_swing_up
        self.targets = torch.tensor(targets, dtype=torch.float32)
        ks, ss = zip(*(controller.lqr(t) for t in targets), strict=True)
        self.K = torch.tensor(np.stack([k[0] for k in ks]), dtype=torch.float32)  # [T, 4]
        self.S = torch.tensor(np.stack(ss), dtype=torch.float32)  # [T, 4, 4]
        self.u_max = float(controller.u_max)
        self.gate_cost = float(controller.gains.rho_in if gate_cost is None else gate_cost)

    def error(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(e [B, 4], target index [B]) from observations [sin θ1, cos θ1, sin θ2, cos θ2, θ̇1, θ̇2, τ]."""
        tau = obs[:, 6]
        idx = (tau[:, None] - self.targets[None]).abs().argmin(1)
        th1 = torch.atan2(obs[:, 0], obs[:, 1])
        th2 = torch.atan2(obs[:, 2], obs[:, 3])
        e = torch.stack([_wrap(th1 - tau), _wrap(th2 + tau), obs[:, 4], obs[:, 5]], 1)
        return e, idx

    def __call__(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        e, idx = self.error(obs)
        u = -(self.K[idx] * e).sum(1)
        cost = torch.einsum("bi,bij,bj->b", e, self.S[idx], e)
        inside = cost < self.gate_cost
        if self.with_swing_up:  # the swing-up law is numpy; a batch of 256 costs ~0.1 ms
            x = state_from_observation(obs.numpy())
            u_swing = self.controller.swing_up(x, e.double().numpy())
            u_swing = torch.as_tensor(np.nan_to_num(u_swing), dtype=u.dtype)
            u = torch.where(inside, u, u_swing)
            inside = torch.ones_like(inside)
        action = (u / self.u_max).clamp(-1.0, 1.0)[:, None]
        return action, inside.to(obs.dtype)
