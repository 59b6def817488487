"""Kinematics optimisation (seed-004 §2.6): realise chosen object contacts with the hand, batched.

Coarse stage (the paper's Eq. 7): for every contact, move the hand point p̃ onto the object point p and
the offset point p̃ + βñ onto p − βn (n the object's outward normal), so the finger surface touches p with
its normal opposing n; all contacts are stacked into one damped least-squares step per candidate,
Δq = (JᵀJ + λI)⁻¹ Jᵀe, clamped to the joint limits. Finetuning: re-project each target onto the contact
link's sampled surface (the closest point whose normal still opposes n), then repeat the DLS steps.

The initial q comes from the Contact Field: each contact's sample stores the configuration that put its
patch there, and the finger's joints are copied from it; fingers without a contact take random values
(as in the paper), and the filter removes the ones that collide.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexray.planners.grasp.contact_field import ContactField
from dexray.planners.grasp.hand import GraspHand


@dataclass(frozen=True)
class IKParams:
    beta: float = 0.01  # m: the normal offset of the second matched point
    damping: float = 1e-4  # λ (m²)
    coarse_iters: int = 12
    finetune_rounds: int = 2
    finetune_iters: int = 4
    max_step: float = 0.3  # rad per joint per iteration
    # finetuning also pushes hand surface points that sink into the object back out (a deviation from
    # the paper, whose local IK only matches contacts: on a CPU, yield per pass is what throughput is)
    repulsion: float = 0.0  # row weight relative to the contact rows; 0 (default) turns it off
    clearance: float = 0.0005  # m


@dataclass
class IKResult:
    q: np.ndarray  # [C, nq]
    hand_points: np.ndarray  # [C, k, 3] achieved contact points, hand frame
    hand_normals: np.ndarray  # [C, k, 3]
    position_error: np.ndarray  # [C, k] |p̃ − p| (m)
    normal_cos: np.ndarray  # [C, k] −ñᵀn
    body: np.ndarray  # [C, k] the kinematics' body index of each hand contact
    local_points: np.ndarray  # [C, k, 3] the hand contact in its body's frame


def initial_configuration(
    hand: GraspHand,
    field: ContactField,
    fingers: np.ndarray,
    field_samples: np.ndarray,
    rng: np.random.Generator,
    object_center: np.ndarray | None = None,
    tries: int = 16,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """q seeds and the hand contacts (body index, local point, local normal) from the field samples.

    Fingers without a contact take random configurations, as in the paper; given ``object_center``
    [C, 3], each takes the open rest pose or, where that passes through the object, the one of ``tries``
    random field configurations that keeps its links farthest from it (a deviation: purely random unused
    fingers mostly end up inside the object or in their neighbours).
    """
    kin = hand.kin
    C, k = fingers.shape
    q = rng.uniform(kin.lower, kin.upper, (C, kin.nq))
    if object_center is not None:
        # the open rest pose first (open fingers do not collide with each other), then random ones
        options = np.concatenate(
            [kin.clamp(np.zeros((1, kin.nq))), field.configs[rng.integers(0, len(field.configs), tries)]]
        )
        fk = kin.forward(options)  # [1 + tries, nbody, 3]
        for f in range(hand.n_fingers):
            joints = hand.finger_joints[f]
            links = np.unique(kin.joint_body[joints])
            dist = np.linalg.norm(fk.body_pos[None, :, links] - object_center[:, None, None], axis=-1).min(-1)
            dist[:, 0] += 0.02  # prefer the open pose unless it comes 2 cm closer to the object
            q[:, joints] = options[np.argmax(dist, axis=1)][:, joints]
    body = np.zeros((C, k), dtype=int)
    local_p, local_n = np.zeros((C, k, 3)), np.zeros((C, k, 3))
    for f in range(hand.n_fingers):
        rows, cols = np.nonzero(fingers == f)
        if not len(rows):
            continue
        s = field.sample(f, field_samples[rows, cols])
        joints = hand.finger_joints[f]
        q[rows[:, None], joints[None]] = field.configs[s["config"]][:, joints]
        for pid in np.unique(s["patch"]):
            sel = s["patch"] == pid
            patch = hand.patches[pid]
            body[rows[sel], cols[sel]] = kin.body_index(patch.body)
            local_p[rows[sel], cols[sel]] = patch.points[s["point"][sel]]
            local_n[rows[sel], cols[sel]] = patch.normals[s["point"][sel]]
    return q, body, local_p, local_n


@dataclass
class Obstacle:
    """The object for the repulsion term: its surface samples (object frame) and pose per candidate."""

    points: np.ndarray  # [S, 3]
    normals: np.ndarray  # [S, 3] outward
    rot: np.ndarray  # [C, 3, 3] object → hand
    pos: np.ndarray  # [C, 3]

    def __post_init__(self):
        from scipy.spatial import cKDTree

        self.tree = cKDTree(self.points)

    def depth(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Penetration (> 0 inside) of hand-frame points x [C, m, 3] below the nearest sample's tangent
        plane, and that sample's normal in the hand frame."""
        local = np.einsum("cji,cmj->cmi", self.rot, x - self.pos[:, None])  # Rᵀ(x − t)
        _, nearest = self.tree.query(local.reshape(-1, 3))
        nearest = nearest.reshape(local.shape[:2])
        s, n = self.points[nearest], self.normals[nearest]
        depth = np.einsum("cmi,cmi->cm", s - local, n)
        return depth, np.einsum("cij,cmj->cmi", self.rot, n)


def _dls_steps(
    hand, q, body, local_p, local_n, target_p, target_n, params: IKParams, iters: int, obstacle=None
):
    """Damped least squares on the stacked two-point contact rows; with ``obstacle``, also rows that push
    the hand's surface samples that sink into the object back out to ``params.clearance``."""
    kin = hand.kin
    C, k = body.shape
    eye = params.damping * np.eye(kin.nq)
    if obstacle is not None:
        sb, sp = hand.surface_bodies, hand.surface_points
        sb_c = np.broadcast_to(sb, (C, len(sb)))
        sp_c = np.broadcast_to(sp, (C, *sp.shape))
    for _ in range(iters):
        fk = kin.forward(q)
        p = kin.points(fk, body, local_p)
        n = kin.vectors(fk, body, local_n)
        off = p + params.beta * n
        err = np.concatenate([target_p - p, (target_p - params.beta * target_n) - off], axis=1)  # [C, 2k, 3]
        J = kin.point_jacobian(fk, np.concatenate([body, body], 1), np.concatenate([p, off], 1))
        J = J.reshape(C, 6 * k, kin.nq)
        e = err.reshape(C, 6 * k)
        if obstacle is not None:
            x = kin.points(fk, sb_c, sp_c)
            depth, normal = obstacle.depth(x)
            push = np.maximum(depth + params.clearance, 0.0) * params.repulsion  # [C, m]
            Jx = kin.point_jacobian(fk, sb_c, x)  # [C, m, 3, nq]
            rows = np.einsum("cmi,cmij->cmj", normal, Jx) * params.repulsion * (push > 0)[..., None]
            J = np.concatenate([J, rows], axis=1)
            e = np.concatenate([e, push], axis=1)
        H = np.einsum("cri,crj->cij", J, J) + eye
        dq = np.linalg.solve(H, np.einsum("cri,cr->ci", J, e)[..., None])[..., 0]
        q = kin.clamp(q + np.clip(dq, -params.max_step, params.max_step))
    return q


def _reproject(hand: GraspHand, q, body, target_p, target_n, local_p, local_n, align_weight=0.05):
    """For each contact, the sampled point of its link that best fits the target: near it, and with a
    normal opposing the object's (score |p̃ − p| + w·(1 + ñᵀn); only −ñᵀn > 0.5). On a rounded fingertip
    the point whose normal opposes n is the one that touches tangentially, so matching it removes the
    penetration a misaligned normal causes (≈ r(1 − cos θ))."""
    kin = hand.kin
    fk = kin.forward(q)
    for b in np.unique(body):
        pts = np.concatenate([p.points for p in hand.patches if kin.body_index(p.body) == b])
        nrm = np.concatenate([p.normals for p in hand.patches if kin.body_index(p.body) == b])
        rows, cols = np.nonzero(body == b)
        R, t = fk.body_rot[rows, b], fk.body_pos[rows, b]
        world = np.einsum("cij,mj->cmi", R, pts) + t[:, None]
        wn = np.einsum("cij,mj->cmi", R, nrm)
        cos = -np.einsum("cmi,ci->cm", wn, target_n[rows, cols])
        dist = np.linalg.norm(world - target_p[rows, cols][:, None], axis=-1) + align_weight * (1 - cos)
        dist = np.where(cos > 0.5, dist, np.inf)
        best = np.argmin(dist, axis=1)
        ok = np.isfinite(dist[np.arange(len(rows)), best])
        local_p[rows[ok], cols[ok]] = pts[best[ok]]
        local_n[rows[ok], cols[ok]] = nrm[best[ok]]
    return local_p, local_n


def solve_ik(
    hand, q0, body, local_p, local_n, target_p, target_n, params: IKParams = IKParams(), obstacle=None
) -> IKResult:
    q = _dls_steps(hand, q0, body, local_p, local_n, target_p, target_n, params, params.coarse_iters)
    for _ in range(params.finetune_rounds):
        local_p, local_n = _reproject(hand, q, body, target_p, target_n, local_p.copy(), local_n.copy())
        q = _dls_steps(
            hand, q, body, local_p, local_n, target_p, target_n, params, params.finetune_iters, obstacle
        )
    fk = hand.kin.forward(q)
    p = hand.kin.points(fk, body, local_p)
    n = hand.kin.vectors(fk, body, local_n)
    return IKResult(
        q=q,
        hand_points=p,
        hand_normals=n,
        position_error=np.linalg.norm(p - target_p, axis=-1),
        normal_cos=-(n * target_n).sum(-1),
        body=body,
        local_points=local_p,
    )
