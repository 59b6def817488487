"""A DexGraspNet-style energy-optimisation baseline on the same CPU, for ``dexray bench grasp``.

DexGraspNet synthesises grasps by annealing one weighted energy over the hand pose and joints:
E = E_fc + 100·E_dis + 100·E_pen + 10·E_spen + E_joints (its ``utils/energy.py``). Its optimiser
(``utils/annealing.py``) takes RMSProp-normalised gradient steps whose size decays by 0.95 every
``stepsize_period`` steps, re-draws each contact point with probability 0.5 per step, and accepts a step
by the Metropolis rule at a temperature that starts at 18 and decays by 0.95 every ``annealing_period``
steps. This module does the same with torch autograd on a batch; the variables are the object pose in the
hand frame (6-D) and q. E_fc is the frictionless ‖Gα‖² with α = 1, E_dis pulls the chosen hand contact
points onto the object surface, E_pen pushes hand-surface samples (fingers and palm) ``pen_margin`` out of
the object, E_spen keeps non-adjacent links apart, E_joints the limits. The results pass through dexray's
own filters (contact distance, FCL hand–object ≤ 2 mm and hand–hand, GSWO stability), so both methods are
counted the same way: valid grasps per second.

What differs from DexGraspNet, stated so the ratio is read correctly:
- DexGraspNet runs 6000 steps per batch (30–35 min on a GPU); a CPU bench window allows a few hundred, so
  its schedule is compressed to ``steps`` (both periods scaled by steps/6000, the same total decay) and the
  first step is ``step_size`` rad (translation: ``translation_step`` times that, in m) rather than 0.005,
  so that the fingers can still travel to the object.
- It starts the hand 0.2–0.3 m from the object; here the object starts in the hand's canonical box (the
  same placement the Contact-Field pipeline uses), which favours the baseline.
- Its contacts are drawn from candidates on all links; here each of the ``n_contact`` contacts sits on
  its own finger's patch (as in the pipeline) and a switch re-draws it on the same finger: in a few
  hundred steps, draws that put two contacts on one finger or none on the thumb rarely recover (Allegro,
  capsule, 200 steps: median final energy 3.5 → 2.7 with this rule).
- The object's signed distance is the tangent plane of its nearest dense surface sample (exact enough on
  the bench objects, 1 mm spacing), and E_pen samples the hand (densest on the fingertip links, which the
  FCL filter found penetrating) rather than the object.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from dexray.planners.grasp.hand import GraspHand
from dexray.planners.grasp.object_surface import ObjectSurface

DEXGRASPNET_STEPS = 6000  # the published schedule's length, which the periods below are quoted for


@dataclass(frozen=True)
class BaselineParams:
    batch: int = 64
    steps: int = 300
    n_contact: int = 3  # the bench passes the pipeline's, so that both solve the same problem
    w_dis: float = 100.0
    w_pen: float = 100.0
    w_spen: float = 10.0
    w_joints: float = 1.0
    step_size: float = 0.1  # first RMSProp step, rad (DexGraspNet: 0.005 over 6000 steps) ...
    translation_step: float = 0.05  # ... times this for the translation, m: 5 mm, as DexGraspNet's first
    stepsize_period: int = 50  # quoted for 6000 steps; scaled by steps/6000
    starting_temperature: float = 18.0
    temperature_decay: float = 0.95
    annealing_period: int = 30  # quoted for 6000 steps; scaled by steps/6000
    mu: float = 0.98  # RMSProp weight of the new squared gradient (DexGraspNet's convention)
    switch_possibility: float = 0.5
    object_samples: int = 4096  # dense surface samples for the nearest-plane SDF
    pen_samples: int = 32  # per finger link ...
    pen_contact_samples: int = 256  # ... per link with a contact patch (pressed on the object) ...
    pen_static_samples: int = 128  # ... per static link (the palm)
    pen_margin: float = 0.0005  # m: E_pen keeps hand samples this far outside the surface
    spen_samples: int = 16  # per finger link, 32 per contact-patch link and static link
    spen_distance: float = 0.012  # m: samples of non-adjacent links closer than this are penalised
    contact_tol: float = 0.004  # m: the pipeline's IK reach; a contact this close to the surface touches


class TorchKinematics:
    """HandKinematics' forward pass in torch, for gradients."""

    def __init__(self, kin):
        self.kin = kin
        self.local_pos = torch.as_tensor(kin.local_pos)
        self.local_rot = torch.as_tensor(kin.local_rot)
        self.joint_pos = torch.as_tensor(kin.joint_pos)
        self.joint_axis = torch.as_tensor(kin.joint_axis)
        self.qpos0 = torch.as_tensor(kin.qpos0)
        self.skew = [_skew(self.joint_axis[k]) for k in range(kin.nq)]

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
                r = r @ _rodrigues(self.skew[k], q[:, k] - self.qpos0[k])
                x = a - r @ self.joint_pos[k]
            pos.append(x)
            rot.append(r)
        return torch.stack(pos, 1), torch.stack(rot, 1)


def _skew(axis: torch.Tensor) -> torch.Tensor:
    x, y, z = axis.tolist()
    return torch.tensor([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]], dtype=axis.dtype)


def _rodrigues(k: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    return torch.eye(3, dtype=k.dtype) + s * k + (1 - c) * (k @ k)


def _axis_angle_matrix(v: torch.Tensor) -> torch.Tensor:
    """Rotation matrices from rotation vectors [n, 3]."""
    angle = v.norm(dim=1).clamp_min(1e-9)
    axis = v / angle[:, None]
    K = torch.zeros(len(v), 3, 3, dtype=v.dtype)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    K = K - K.transpose(1, 2)
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    return torch.eye(3, dtype=v.dtype) + s * K + (1 - c) * (K @ K)


class ObjectSDF:
    """Signed distance to an object: the tangent plane of the nearest dense surface sample.

    The nearest-sample search is a k-d tree outside autograd; the plane distance is differentiable in
    the query point, which is all the energy's gradient needs.
    """

    def __init__(self, mesh: trimesh.Trimesh, n: int, seed: int = 0):
        from dexray.planners.grasp.surface import even_samples

        pts, faces = even_samples(mesh, n, seed)
        self.points = np.asarray(pts, float)
        self.normals = np.asarray(mesh.face_normals[faces], float)
        self.tree = cKDTree(self.points)
        self.points_t, self.normals_t = torch.as_tensor(self.points), torch.as_tensor(self.normals)

    def __call__(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x [..., 3] in the object frame → (signed distance [...], outward normal [..., 3])."""
        _, idx = self.tree.query(x.detach().reshape(-1, 3).numpy())
        idx = torch.as_tensor(idx).reshape(x.shape[:-1])
        n = self.normals_t[idx]
        return ((x - self.points_t[idx]) * n).sum(-1), n

    def distance(self, x: np.ndarray) -> np.ndarray:
        """Unsigned distance to the nearest sample (an upper bound of the true distance), numpy."""
        d, _ = self.tree.query(x.reshape(-1, 3))
        return d.reshape(x.shape[:-1])


def _hand_samples(hand: GraspHand, per_link: int, per_contact_link: int, per_static: int,
                  rng: np.random.Generator):  # fmt: skip
    """Surface points (body index, body-frame point) of every finger link and static link; links that
    carry contact patches get more, since they are the ones pressed against the object."""
    from dexray.planners.grasp.surface import body_mesh, sample_surface

    contact = {hand.kin.body_index(p.body) for p in hand.patches}
    finger = sorted({int(hand.kin.joint_body[j]) for j in range(hand.kin.nq)})
    static = [hand.kin.body_index(b) for b in hand.static_bodies]
    bodies, points = [np.zeros(0, int)], [np.zeros((0, 3))]
    counts = [(b, per_contact_link if b in contact else per_link) for b in finger]
    for b, n in counts + [(b, per_static) for b in static]:
        mesh = body_mesh(hand.model, hand.kin.body_ids[b])
        if mesh is None or n == 0:
            continue
        pts, _ = sample_surface(mesh, n, rng)
        bodies.append(np.full(len(pts), b))
        points.append(pts)
    return np.concatenate(bodies), np.concatenate(points)


def _groups(bodies: np.ndarray, points: np.ndarray) -> list[tuple[int, torch.Tensor]]:
    """Samples grouped by body (bodies sorted), so that posing them needs no gather over the batch:
    an indexed gather's backward (a scatter-add) dominated the step time."""
    return [(int(b), torch.as_tensor(points[bodies == b])) for b in np.unique(bodies)]


def _grouped(bpos: torch.Tensor, brot: torch.Tensor, groups) -> torch.Tensor:
    """Hand-frame positions [B, m, 3] of grouped body-frame samples."""
    return torch.cat(
        [bpos[:, b, None] + torch.einsum("bij,mj->bmi", brot[:, b], pts) for b, pts in groups], 1
    )


class EnergyModel:
    """DexGraspNet's energy terms for one hand and object, evaluated on a batch of (pose, q, contacts)."""

    def __init__(self, hand: GraspHand, mesh: trimesh.Trimesh, surface: ObjectSurface, params: BaselineParams,
                 rng: np.random.Generator):  # fmt: skip
        kin = hand.kin
        self.hand, self.params = hand, params
        self.tk = TorchKinematics(kin)
        self.sdf = ObjectSDF(mesh, params.object_samples)
        # contact candidates: every patch point of every finger (DexGraspNet: per-link candidate sets)
        self.cand_body = torch.as_tensor(
            np.concatenate([np.full(len(p.points), kin.body_index(p.body)) for p in hand.patches])
        )
        self.cand_local = torch.as_tensor(np.concatenate([p.points for p in hand.patches]))
        finger = np.concatenate([np.full(len(p.points), p.finger) for p in hand.patches])
        per = [np.flatnonzero(finger == f) for f in range(hand.n_fingers)]
        self.finger_count = torch.as_tensor([len(c) for c in per])
        self.finger_table = torch.as_tensor(np.stack([np.resize(c, max(map(len, per))) for c in per]))
        pb, pp = _hand_samples(
            hand, params.pen_samples, params.pen_contact_samples, params.pen_static_samples, rng
        )
        self.pen_groups = _groups(pb, pp)
        sb, sp = _hand_samples(
            hand, params.spen_samples, 2 * params.spen_samples, 2 * params.spen_samples, rng
        )
        self.spen_groups = _groups(sb, sp)
        parent = kin.parent
        sb = np.sort(sb)  # the order _groups puts them in
        self.apart = torch.as_tensor(  # sample pairs on different, non-adjacent links
            (sb[:, None] != sb[None]) & (parent[sb][:, None] != sb[None]) & (parent[sb][None] != sb[:, None])
        )
        self.center = torch.as_tensor(surface.center)
        self.reach = float(np.linalg.norm(self.sdf.points - surface.center, axis=1).max()) + 0.01
        self.weight = 1.0 / surface.radius**2
        self.lower, self.upper = torch.as_tensor(kin.lower), torch.as_tensor(kin.upper)

    def __call__(self, rotvec, pos, q, contact_idx) -> tuple[torch.Tensor, dict]:
        p = self.params
        B = len(q)
        R = _axis_angle_matrix(rotvec)
        bpos, brot = self.tk.forward(q)

        def world(body, local):  # hand-frame points of body-frame samples; body/local [B, m] / [B, m, 3]
            return bpos[torch.arange(B)[:, None], body] + torch.einsum(
                "bmij,bmj->bmi", brot[torch.arange(B)[:, None], body], local
            )

        def to_object(x):
            return torch.einsum("bji,bmj->bmi", R, x - pos[:, None])

        contacts = world(self.cand_body[contact_idx], self.cand_local[contact_idx])
        d, n_obj = self.sdf(to_object(contacts))
        e_dis = d.abs().sum(1)
        n_hand = -torch.einsum("bij,bkj->bki", R, n_obj)  # force directions on the object, hand frame
        arm = contacts - (pos + torch.einsum("bij,j->bi", R, self.center))[:, None]
        torque = np.sqrt(self.weight) * torch.cross(arm, n_hand, dim=-1).sum(1)
        e_fc = (n_hand.sum(1) ** 2).sum(1) + (torque**2).sum(1)
        # E_pen on the samples within reach of the object (the rest contribute nothing)
        pen = to_object(_grouped(bpos, brot, self.pen_groups))
        near = (pen - self.center).norm(dim=-1) < self.reach
        e_pen = torch.zeros(B, dtype=q.dtype)
        if near.any():
            depth, _ = self.sdf(pen[near])
            e_pen = e_pen.index_add(0, near.nonzero()[:, 0], torch.relu(p.pen_margin - depth))
        pts = _grouped(bpos, brot, self.spen_groups)
        with torch.no_grad():  # the close pairs are few: find them without autograd, then differentiate
            near32 = pts.detach().float()  # single precision is ample for a 12 mm test and twice as fast
            b, i, j = ((torch.cdist(near32, near32) < p.spen_distance) & self.apart).nonzero(as_tuple=True)
        gap = (pts[b, i] - pts[b, j]).norm(dim=-1)
        e_spen = torch.zeros(B, dtype=q.dtype).index_add(0, b, torch.relu(p.spen_distance - gap)) / 2
        e_joints = (torch.relu(q - self.upper) + torch.relu(self.lower - q)).sum(1)
        energy = e_fc + p.w_dis * e_dis + p.w_pen * e_pen + p.w_spen * e_spen + p.w_joints * e_joints
        terms = {"fc": e_fc, "dis": p.w_dis * e_dis, "pen": p.w_pen * e_pen, "spen": p.w_spen * e_spen}
        return energy, {"contacts": contacts, "normals": -n_hand, "terms": terms}


def optimise(
    hand: GraspHand, mesh: trimesh.Trimesh, surface: ObjectSurface, params: BaselineParams,
    rng: np.random.Generator, model: EnergyModel | None = None, trace: list | None = None,
) -> dict:  # fmt: skip
    """One batch of DexGraspNet's annealing; returns the final q, object poses and contacts (numpy)."""
    from dexray.planners.grasp.search import place_canonical

    torch.set_num_threads(1)
    kin, p, B = hand.kin, params, params.batch
    model = model or EnergyModel(hand, mesh, surface, params, rng)
    placement = place_canonical(hand, surface, B, rng)
    # DexGraspNet starts from an open hand with jittered joints, not from uniformly random ones
    q0 = kin.clamp(kin.clamp(np.zeros(kin.nq)) + rng.normal(0, 0.1, (B, kin.nq)) * (kin.upper - kin.lower))
    x = torch.as_tensor(np.concatenate([_to_rotvec(placement.rot), placement.pos, q0], 1))
    gen = torch.Generator().manual_seed(int(rng.integers(1 << 31)))
    # each contact on its own finger, as in the pipeline; a switch re-draws it on the same finger
    fingers = torch.as_tensor(np.argsort(rng.random((B, hand.n_fingers)), axis=1)[:, : p.n_contact])

    def draw():
        pick = (torch.rand(B, p.n_contact, generator=gen) * model.finger_count[fingers]).long()
        return model.finger_table[fingers, pick]

    contact_idx = draw()

    def evaluate(x, idx):
        x = x.detach().requires_grad_(True)
        e, aux = model(x[:, :3], x[:, 3:6], x[:, 6:], idx)
        (grad,) = torch.autograd.grad(e.sum(), x)
        return e.detach(), grad, aux

    scale = p.steps / DEXGRASPNET_STEPS
    step_period = max(1, round(p.stepsize_period * scale))
    anneal_period = max(1, round(p.annealing_period * scale))
    energy, grad, aux = evaluate(x, contact_idx)
    ema = torch.zeros(x.shape[1], dtype=x.dtype)
    unit = torch.ones(x.shape[1], dtype=x.dtype)
    unit[3:6] = p.translation_step
    for step in range(p.steps):
        s = p.step_size * p.temperature_decay ** (step // step_period)
        ema = p.mu * (grad**2).mean(0) + (1 - p.mu) * ema
        x_new = x - grad * (s * unit) / (ema.sqrt() + 1e-6)
        switch = torch.rand(B, p.n_contact, generator=gen) < p.switch_possibility
        idx_new = torch.where(switch, draw(), contact_idx)
        e_new, g_new, aux_new = evaluate(x_new, idx_new)
        t = p.starting_temperature * p.temperature_decay ** (step // anneal_period)
        accept = torch.rand(B, generator=gen) < torch.exp(((energy - e_new) / t).clamp(max=0.0))
        x = torch.where(accept[:, None], x_new, x)
        contact_idx = torch.where(accept[:, None], idx_new, contact_idx)
        energy = torch.where(accept, e_new, energy)
        grad = torch.where(accept[:, None], g_new, grad)
        kept = accept[:, None, None]
        terms = {k: torch.where(accept, aux_new["terms"][k], v) for k, v in aux["terms"].items()}
        aux = {"contacts": torch.where(kept, aux_new["contacts"], aux["contacts"]),
               "normals": torch.where(kept, aux_new["normals"], aux["normals"]), "terms": terms}  # fmt: skip
        if trace is not None:  # (median energy, acceptance rate) per step, for diagnosis
            trace.append((float(energy.median()), float(accept.double().mean())))
    with torch.no_grad():
        rot = _axis_angle_matrix(x[:, :3]).numpy()
        return {"q": x[:, 6:].numpy(), "rot": rot, "pos": x[:, 3:6].numpy(), "energy": energy.numpy(),
                "contacts": aux["contacts"].detach().numpy(), "normals": aux["normals"].detach().numpy(),
                "contact_idx": contact_idx.numpy(),
                "terms": {k: v.detach().numpy() for k, v in aux["terms"].items()}}  # fmt: skip


def _to_rotvec(rot: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(rot).as_rotvec()


def filter_results(out: dict, model: EnergyModel, checker, surface: ObjectSurface, params: BaselineParams,
                   mu: float = 0.5, threshold: float = 1e-3) -> dict:  # fmt: skip
    """dexray's filters on the baseline's final states, from q clamped to the limits (as a robot would be).

    touching: every contact within ``contact_tol`` of the surface (the pipeline's IK reach); collision:
    FCL hand–object ≤ 2 mm and hand–hand; stable: the pipeline's final GSWO check (μ, residual threshold).
    """
    from dexray.planners.grasp.wrench import solve_wrench

    kin = model.hand.kin
    q = kin.clamp(out["q"])
    fk = kin.forward(q)
    body = model.cand_body.numpy()[out["contact_idx"]]
    local = model.cand_local.numpy()[out["contact_idx"]]
    rows = np.arange(len(q))[:, None]
    contacts = fk.body_pos[rows, body] + np.einsum("bkij,bkj->bki", fk.body_rot[rows, body], local)
    c_obj = np.einsum("bji,bkj->bki", out["rot"], contacts - out["pos"][:, None])
    _, nearest = model.sdf.tree.query(c_obj.reshape(-1, 3))
    normals = np.einsum("bij,bkj->bki", out["rot"], model.sdf.normals[nearest].reshape(c_obj.shape))
    touching = (model.sdf.distance(c_obj) <= params.contact_tol).all(1)
    report = checker.check(q, out["rot"], out["pos"])
    center = np.einsum("bij,j->bi", out["rot"], surface.center) + out["pos"]
    stable = solve_wrench(contacts, -normals, center, 1 / surface.radius**2, mu=mu, iters=60)
    valid = touching & report.ok & (stable.residual <= threshold)
    return {"valid": valid, "touching": touching, "collision_ok": report.ok,
            "stable": stable.residual <= threshold, "penetration": report.penetration,
            "self_penetration": report.self_penetration}  # fmt: skip


def baseline_valid_per_s(hand, obj, params: BaselineParams, seconds: float, seed: int = 0,
                         mu: float = 0.5, threshold: float = 1e-3) -> dict:  # fmt: skip
    """Run batches for about ``seconds`` (at least one); count the results that pass dexray's filters.

    ``obj`` is a GraspObject (mesh, convex parts, surface). The setup (samples, FCL shapes) is outside the
    clock, as the pipeline's Contact Field and surface preparation are.
    """
    from dexray.planners.grasp.collision import CollisionChecker

    checker = CollisionChecker(hand, obj.parts)
    rng = np.random.default_rng(seed)
    model = EnergyModel(hand, obj.mesh, obj.surface, params, rng)
    start, valid, tried, batches = time.perf_counter(), 0, 0, 0
    stages = {"touching": 0, "collision_ok": 0, "stable": 0}
    while time.perf_counter() - start < seconds or batches == 0:
        out = optimise(hand, obj.mesh, obj.surface, params, rng, model)
        f = filter_results(out, model, checker, obj.surface, params, mu, threshold)
        valid += int(f["valid"].sum())
        for k in stages:
            stages[k] += int(f[k].sum())
        tried += params.batch
        batches += 1
    elapsed = time.perf_counter() - start
    return {"valid": valid, "candidates": tried, "seconds": elapsed, "valid_grasps_per_s": valid / elapsed,
            "batches": batches, "passed": stages}  # fmt: skip
