"""A DexGraspNet-style energy-optimisation baseline on the same CPU, for ``dexray bench grasp``.

DexGraspNet synthesises grasps by descending one weighted energy over the hand pose and joints:
E = E_fc + w_dis·E_dis + w_pen·E_pen + w_spen·E_spen + E_joints (its ``utils/energy.py``), from random
initialisations with random contact-point choices. This module does the same with torch autograd on a
batch: the object pose in the hand frame (6-D) and q are the variables; E_fc is the frictionless
‖Gα‖ residual with α = 1 (DexGraspNet's form), E_dis pulls the chosen hand contact points onto the object
surface, E_pen pushes hand surface samples out of the object, E_spen keeps finger links apart, and E_joints
the limits. The results pass through dexray's own filters (contact distance, FCL collision, GSWO stability),
so both methods are counted the same way: valid grasps per second.

Simplifications (stated so the ratio is read correctly): the object's signed distance uses its nearest
surface sample's tangent plane, Adam replaces DexGraspNet's annealed Langevin steps, and the contact points
are re-drawn only at initialisation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from dexray.planners.grasp.hand import GraspHand
from dexray.planners.grasp.object_surface import ObjectSurface


@dataclass(frozen=True)
class BaselineParams:
    batch: int = 64
    steps: int = 150
    object_samples: int = 256  # of the surface, for the nearest-sample SDF
    hand_samples: int = 192  # finger-surface points for E_pen and E_spen
    lr: float = 0.005
    n_contact: int = 3
    w_dis: float = 100.0
    w_pen: float = 300.0
    w_spen: float = 10.0
    contact_tol: float = 0.004  # m: a contact point this close to the surface counts as touching


class TorchKinematics:
    """HandKinematics' forward pass in torch, for gradients."""

    def __init__(self, kin):
        self.kin = kin
        self.local_pos = torch.as_tensor(kin.local_pos)
        self.local_rot = torch.as_tensor(kin.local_rot)
        self.joint_pos = torch.as_tensor(kin.joint_pos)
        self.joint_axis = torch.as_tensor(kin.joint_axis)
        self.qpos0 = torch.as_tensor(kin.qpos0)

    def forward(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n = q.shape[0]
        pos = [torch.zeros(n, 3, dtype=q.dtype)]
        rot = [torch.eye(3, dtype=q.dtype).expand(n, 3, 3)]
        for i in range(1, len(self.kin.body_ids)):
            p = self.kin.parent[i]
            x = pos[p] + rot[p] @ self.local_pos[i]
            r = rot[p] @ self.local_rot[i]
            for k in self.kin._body_joints[i]:
                a = x + r @ self.joint_pos[k]
                r = r @ _rodrigues(self.joint_axis[k], q[:, k] - self.qpos0[k])
                x = a - r @ self.joint_pos[k]
            pos.append(x)
            rot.append(r)
        return torch.stack(pos, 1), torch.stack(rot, 1)


def _rodrigues(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    k = torch.zeros(3, 3, dtype=axis.dtype)
    k[0, 1], k[0, 2], k[1, 0], k[1, 2], k[2, 0], k[2, 1] = (
        -axis[2],
        axis[1],
        axis[2],
        -axis[0],
        -axis[1],
        axis[0],
    )
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    return torch.eye(3, dtype=axis.dtype) + s * k + (1 - c) * (k @ k)


def _axis_angle_matrix(v: torch.Tensor) -> torch.Tensor:
    """Rotation matrices from rotation vectors [n, 3]."""
    angle = v.norm(dim=1).clamp_min(1e-9)
    axis = v / angle[:, None]
    K = torch.zeros(len(v), 3, 3, dtype=v.dtype)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    K = K - K.transpose(1, 2)
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    return torch.eye(3, dtype=v.dtype) + s * K + (1 - c) * (K @ K)


def optimise(
    hand: GraspHand, surface: ObjectSurface, params: BaselineParams, rng: np.random.Generator
) -> dict:
    """One batch of energy descent; returns the final q, object poses and chosen contacts (numpy)."""
    from dexray.planners.grasp.search import place_canonical

    torch.set_num_threads(1)
    kin = hand.kin
    tk = TorchKinematics(kin)
    B = params.batch
    placement = place_canonical(hand, surface, B, rng)
    rotvec = torch.as_tensor(_to_rotvec(placement.rot)).requires_grad_(True)
    pos = torch.as_tensor(placement.pos).requires_grad_(True)
    # DexGraspNet starts from an open hand with jittered joints, not from uniformly random ones
    rest = kin.clamp(np.zeros(kin.nq))
    q0 = kin.clamp(rest + rng.normal(0, 0.2, (B, kin.nq)) * (kin.upper - kin.lower))
    q = torch.as_tensor(q0).requires_grad_(True)
    # random contact points on the patches (DexGraspNet draws them from per-link candidate sets)
    fingers = np.argsort(rng.random((B, hand.n_fingers)), axis=1)[:, : params.n_contact]
    body = np.zeros((B, params.n_contact), int)
    local = np.zeros((B, params.n_contact, 3))
    for f in range(hand.n_fingers):
        patches = [p for p in hand.patches if p.finger == f]
        rows, cols = np.nonzero(fingers == f)
        for r, c in zip(rows, cols):
            p = patches[rng.integers(len(patches))]
            body[r, c] = kin.body_index(p.body)
            local[r, c] = p.points[rng.integers(len(p.points))]
    body_t, local_t = torch.as_tensor(body), torch.as_tensor(local)
    pick = rng.choice(
        len(hand.surface_points), min(params.hand_samples, len(hand.surface_points)), replace=False
    )
    sb, sp = torch.as_tensor(hand.surface_bodies[pick]), torch.as_tensor(hand.surface_points[pick])
    sub = rng.choice(len(surface.points), min(params.object_samples, len(surface.points)), replace=False)
    obj_pts, obj_nrm = torch.as_tensor(surface.points[sub]), torch.as_tensor(surface.normals[sub])
    center = torch.as_tensor(surface.center)
    lower, upper = torch.as_tensor(kin.lower), torch.as_tensor(kin.upper)
    weight = 1.0 / surface.radius**2
    opt = torch.optim.Adam([rotvec, pos, q], lr=params.lr)
    rows = torch.arange(B)[:, None]
    b = hand.surface_bodies[
        pick
    ]  # finger-link sample pairs that may not touch: different, non-adjacent links
    apart = torch.as_tensor(
        (b[:, None] != b[None]) & (kin.parent[b][:, None] != b[None]) & (kin.parent[b][None] != b[:, None])
    )
    for _ in range(params.steps):
        R = _axis_angle_matrix(rotvec)
        bpos, brot = tk.forward(q)
        contacts = bpos[rows, body_t] + torch.einsum("bkij,bkj->bki", brot[rows, body_t], local_t)
        # into the object frame, nearest surface sample: its tangent plane is the local SDF
        c_obj = torch.einsum("bji,bkj->bki", R, contacts - pos[:, None])
        with torch.no_grad():
            idx = torch.cdist(c_obj, obj_pts).argmin(-1)
        sdf = ((c_obj - obj_pts[idx]) * obj_nrm[idx]).sum(-1)
        e_dis = sdf.abs().sum(1)
        n_hand = -torch.einsum("bij,bkj->bki", R, obj_nrm[idx])  # force directions, hand frame
        arm = contacts - (pos + torch.einsum("bij,j->bi", R, center))[:, None]
        wrench = torch.cat([n_hand.sum(1), np.sqrt(weight) * torch.cross(arm, n_hand, dim=-1).sum(1)], -1)
        e_fc = (wrench**2).sum(1)
        pts = bpos[:, sb] + torch.einsum("bmij,mj->bmi", brot[:, sb], sp)
        p_obj = torch.einsum("bji,bmj->bmi", R, pts - pos[:, None])
        with torch.no_grad():
            j = torch.cdist(p_obj, obj_pts).argmin(-1)
        depth = ((obj_pts[j] - p_obj) * obj_nrm[j]).sum(-1)
        e_pen = torch.relu(depth).sum(1)
        e_spen = (torch.relu(0.015 - torch.cdist(pts, pts)) * apart).sum((1, 2))
        e_joint = (torch.relu(q - upper) + torch.relu(lower - q)).sum(1)
        energy = e_fc + params.w_dis * e_dis + params.w_pen * e_pen + params.w_spen * e_spen + 10 * e_joint
        opt.zero_grad()
        energy.sum().backward()
        opt.step()
    with torch.no_grad():
        R = _axis_angle_matrix(rotvec).numpy()
        qn = kin.clamp(q.numpy())
        sdf_abs = sdf.abs().numpy()
        return {"q": qn, "rot": R, "pos": pos.numpy(), "contacts": contacts.numpy(), "sdf": sdf_abs,
                "normals": -n_hand.numpy()}  # fmt: skip


def _static_samples(hand: GraspHand, rng: np.random.Generator, n: int = 48):
    """Surface points of the static links (the palm), which E_pen must keep out of the object too."""
    from dexray.planners.grasp.surface import body_mesh, sample_surface

    bodies, points = [np.zeros(0, int)], [np.zeros((0, 3))]
    for name in hand.static_bodies:
        i = hand.kin.body_index(name)
        mesh = body_mesh(hand.model, hand.kin.body_ids[i])
        if mesh is not None:
            pts, _ = sample_surface(mesh, n, rng)
            bodies.append(np.full(len(pts), i))
            points.append(pts)
    return np.concatenate(bodies), np.concatenate(points)


def _to_rotvec(rot: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(rot).as_rotvec()


def baseline_valid_per_s(hand, surface, parts, params: BaselineParams, seconds: float, seed: int = 0) -> dict:
    """Run batches for about ``seconds``; count the results that pass dexray's filters."""
    from dexray.planners.grasp.collision import CollisionChecker
    from dexray.planners.grasp.wrench import solve_wrench

    checker = CollisionChecker(hand, parts)
    rng = np.random.default_rng(seed)
    start, valid, tried, batches = time.perf_counter(), 0, 0, 0
    while time.perf_counter() - start < seconds or batches == 0:
        out = optimise(hand, surface, params, rng)
        touching = (out["sdf"] <= params.contact_tol).all(1)
        report = checker.check(out["q"], out["rot"], out["pos"])
        center = np.einsum("bij,j->bi", out["rot"], surface.center) + out["pos"]
        stable = solve_wrench(
            out["contacts"], -out["normals"], center, 1 / surface.radius**2, mu=0.5, iters=60
        )
        valid += int((touching & report.ok & (stable.residual <= 1e-3)).sum())
        tried += params.batch
        batches += 1
    elapsed = time.perf_counter() - start
    return {"valid": valid, "candidates": tried, "seconds": elapsed, "valid_grasps_per_s": valid / elapsed}
