"""The grasp-quality residual J of seed-004: self-balancing wrench optimisation, batched over contact sets.

FSWO (frictionless, Eq. 1):  min_α ‖Σ α_i n_i‖² + λ‖Σ α_i (p_i − c) × n_i‖²   s.t. α ≥ 0, ∃j α_j = 1
GSWO (with friction, Eq. 2): forces f_i = α_i n_i + βx_i x_i + βy_i y_i with ‖β_i‖ ≤ μ α_i.

n_i is the force direction on the object (into it: the flipped outward normal), c the object's reference
point; λ = 1/r² with r the object's size makes torques and forces commensurate. J is a residual, so a lower
J is a more stable grasp; J ≈ 0 means the contacts can balance themselves (force closure for GSWO).

"∃j α_j = 1" is solved as k problems (α_j fixed at 1, the rest projected onto α ≥ 0 or the friction cone),
keeping the best, by accelerated projected gradient in one batched pass. Every iterate is feasible, so the
returned J is an upper bound of the true minimum that converges to it. Warm starts (the previous call's
forces) make the repeated solves of the contact search cheap, as the paper does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class WrenchSolution:
    residual: np.ndarray  # [B] J, the minimum over the anchored contact j
    forces: np.ndarray  # [B, k, 3] per contact (α, βx, βy) in its contact frame, for the best j
    anchor: np.ndarray  # [B] the contact held at α = 1
    state: np.ndarray  # [B, k, k, d] every anchored problem's iterate (d = 1 or 3): the next warm start


def tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal x, y with (x, y, n) right-handed, any leading shape."""
    helper = np.where(np.abs(n[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    x = np.cross(n, helper)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    return x, np.cross(n, x)


def wrench_basis(p: np.ndarray, n: np.ndarray, center: np.ndarray, torque_weight: float) -> np.ndarray:
    """G [B, 6, k, 3]: the weighted wrench of a unit force along (n, x, y) at each contact."""
    x, y = tangent_basis(n)
    dirs = np.stack([n, x, y], axis=-1)  # [B, k, 3(xyz), 3(n,x,y)]
    arm = (p - center[:, None])[..., None]  # [B, k, 3, 1]
    torques = np.cross(arm, dirs, axis=-2) * np.sqrt(torque_weight)
    return np.moveaxis(np.concatenate([dirs, torques], axis=-2), 2, 1)  # [B, 6, k, 3]


def _project(f: np.ndarray, mu: float) -> np.ndarray:
    """Onto α ≥ 0 (μ = 0) or the second-order friction cone ‖β‖ ≤ μ α, per contact."""
    if mu == 0.0:
        return np.concatenate([np.maximum(f[..., :1], 0.0), np.zeros_like(f[..., 1:])], axis=-1)
    a, b = f[..., 0], f[..., 1:]
    nb = np.linalg.norm(b, axis=-1)
    inside = nb <= mu * a
    polar = mu * nb <= -a  # in the polar cone: project to the apex
    scale = (a + mu * nb) / (1 + mu * mu)  # the normal component of the projection onto the cone's surface
    out_a = np.where(inside, a, np.where(polar, 0.0, scale))
    ratio = np.where(inside | polar, 0.0, mu * scale / np.maximum(nb, 1e-12))
    out_b = np.where(inside[..., None], b, ratio[..., None] * b)
    return np.concatenate([out_a[..., None], out_b], axis=-1)


def solve_wrench(
    p: np.ndarray,
    n: np.ndarray,
    center: np.ndarray,
    torque_weight: float,
    mu: float = 0.0,
    iters: int = 40,
    warm: np.ndarray | None = None,
) -> WrenchSolution:
    """J for B contact sets of k contacts: p, n [B, k, 3] (n into the object), center [B, 3].

    Frictionless problems carry one variable per contact (α), frictional ones three (α, βx, βy).
    """
    B, k, _ = p.shape
    d = 3 if mu > 0 else 1
    G = wrench_basis(p, n, center, torque_weight)[..., :d].reshape(B, 6, k * d)
    H = np.matmul(np.swapaxes(G, 1, 2), G)  # [B, dk, dk]
    L = (
        np.abs(H).sum(-1).max(-1)[:, None, None] + 1e-12
    )  # Gershgorin bound on the gradient's Lipschitz constant
    anchor = np.eye(k, dtype=bool)  # problem j holds α_j = 1
    if warm is None:
        f = np.zeros((B, k, k, d))
        f[..., 0] = np.where(anchor, 1.0, 0.5)
    else:
        f = warm.copy()

    def clamp(z):
        z = _project(z, mu) if d == 3 else np.maximum(z, 0.0)
        za = z[:, anchor]  # the anchored contact: α = 1, its tangential part inside the disc of radius μ
        if d == 3:
            nb = np.linalg.norm(za[..., 1:], axis=-1, keepdims=True)
            za[..., 1:] *= np.minimum(1, mu / np.maximum(nb, 1e-12))
        za[..., 0] = 1.0
        z[:, anchor] = za
        return z

    f = clamp(f)
    y, t = f.copy(), 1.0
    for _ in range(iters):
        grad = np.matmul(y.reshape(B, k, d * k), H).reshape(B, k, k, d)
        f_next = clamp(y - grad / L[:, None])
        t_next = 0.5 * (1 + np.sqrt(1 + 4 * t * t))
        y = f_next + ((t - 1) / t_next) * (f_next - f)
        f, t = f_next, t_next
    flat = f.reshape(B, k, d * k)
    values = (np.matmul(flat, H) * flat).sum(-1)
    best = np.argmin(values, axis=1)
    rows = np.arange(B)
    forces = f[rows, best]
    if d == 1:
        forces = np.concatenate([forces, np.zeros((B, k, 2))], axis=-1)
    return WrenchSolution(values[rows, best], forces, best, f)
