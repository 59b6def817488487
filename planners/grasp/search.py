"""Object placement, contact domains and the blockwise zeroth-order contact search (seed-004 §2.2–2.4).

All three work on a batch of B candidates at once. A candidate is an object pose in the hand frame; its
contact domains are, per finger, the object surface samples that finger's Contact Field can touch with
opposing normals; the search then picks one contact per chosen finger and improves them one block at a
time (Algorithm 2): propose the neighbouring surface samples of contact i that stay in its domain, score
every proposal by the wrench residual J (warm-started), keep the best.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from dexray.planners.grasp.contact_field import ContactField
from dexray.planners.grasp.hand import GraspHand
from dexray.planners.grasp.object_surface import ObjectSurface
from dexray.planners.grasp.wrench import solve_wrench


@dataclass(frozen=True)
class SearchParams:
    n_contact: int = 3  # fingers that take a contact
    cos_hit: float = 0.8  # θ_hit: −ñᵀn ≥ cos_hit for a domain hit
    min_domain: int = 3  # samples a finger's domain needs to take part
    outer: int = 2  # n_o
    inner: int = 1  # k: proposal rounds per block
    mu: float = 0.0  # 0: FSWO (the paper's default objective); > 0: GSWO with this friction
    # dexray's addition: contacts of different fingers at least this far apart (m), a cheap pre-filter
    # for the fingertip–fingertip collisions that otherwise dominate the hand–hand rejections
    min_separation: float = 0.02
    finger_draws: int = 8  # finger sets tried per placement; the best-scoring start is searched
    wrench_iters: int = 15  # warm-started from the previous block's forces


@dataclass
class Placement:
    rot: np.ndarray  # [B, 3, 3] object → hand
    pos: np.ndarray  # [B, 3]
    mode: str


def place_canonical(
    hand: GraspHand, surface: ObjectSurface, n: int, rng: np.random.Generator, gap: float = 0.003
) -> Placement:
    """Uniformly random orientation, the object's centre uniformly in the canonical box above the palm,
    then moved out along the palm normal where needed so that it clears the static links by ``gap``."""
    rot = Rotation.random(n, random_state=rng).as_matrix()
    lo, hi = hand.canonical_box
    pos = rng.uniform(lo, hi, (n, 3)) - rot @ surface.center
    front = static_front(hand)
    if np.isfinite(front):
        lowest = np.einsum("bij,sj,i->bs", rot, surface.points, hand.approach).min(1) + pos @ hand.approach
        pos += np.maximum(front + gap - lowest, 0.0)[:, None] * hand.approach
    return Placement(rot, pos, "canonical")


def static_front(hand: GraspHand) -> float:
    """How far the static links reach along the approach direction (−inf without static links)."""
    from dexray.planners.grasp.surface import body_mesh

    fk = hand.kin.forward(np.zeros(hand.kin.nq))
    front = -np.inf
    for body in hand.static_bodies:
        i = hand.kin.body_index(body)
        mesh = body_mesh(hand.model, hand.kin.body_ids[i])
        if mesh is not None:
            world = mesh.vertices @ fk.body_rot[0, i].T + fk.body_pos[0, i]
            front = max(front, float((world @ hand.approach).max()))
    return front


def place_exhaustive(
    field: ContactField, surface: ObjectSurface, n: int, rng: np.random.Generator
) -> Placement:
    """A random Contact Field sample meets a random object sample, normals opposed, random spin about them."""
    finger = rng.integers(0, field.n_fingers, n)
    pos_h, nrm_h = np.zeros((n, 3)), np.zeros((n, 3))
    for f in range(field.n_fingers):
        sel = np.flatnonzero(finger == f)
        idx = rng.integers(0, len(field.tables[f]["pos"]), len(sel))
        pos_h[sel], nrm_h[sel] = field.tables[f]["pos"][idx], field.tables[f]["normal"][idx]
    s = rng.integers(0, len(surface.points), n)
    rot = _align(surface.normals[s], -nrm_h, rng)
    return Placement(rot, pos_h - np.einsum("bij,bj->bi", rot, surface.points[s]), "exhaustive")


def place_on_static(
    hand: GraspHand, surface: ObjectSurface, n: int, rng: np.random.Generator, gap: float = 0.001
) -> Placement:
    """Power grasps: a random object sample rests on a random outward point of a static link (the palm)."""
    from dexray.planners.grasp.surface import body_mesh, sample_surface

    fk = hand.kin.forward(np.zeros(hand.kin.nq))  # static links do not move with q
    pts, nrm = [], []
    for body in hand.static_bodies:
        i = hand.kin.body_index(body)
        mesh = body_mesh(hand.model, hand.kin.body_ids[i])
        if mesh is not None:
            p, q = sample_surface(mesh, 256, rng)
            pts.append(p @ fk.body_rot[0, i].T + fk.body_pos[0, i])
            nrm.append(q @ fk.body_rot[0, i].T)
    pts, nrm = np.concatenate(pts), np.concatenate(nrm)
    pick = rng.integers(0, len(pts), n)
    s = rng.integers(0, len(surface.points), n)
    rot = _align(surface.normals[s], -nrm[pick], rng)
    pos = pts[pick] + gap * nrm[pick] - np.einsum("bij,bj->bi", rot, surface.points[s])
    return Placement(rot, pos, "static")


def _align(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rotations taking unit vectors a → b [n, 3], with a uniformly random spin about b."""
    n = len(a)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis, axis=1), (a * b).sum(1)
    axis = np.where(s[:, None] > 1e-9, axis / np.maximum(s, 1e-12)[:, None], _perpendicular(a))
    base = Rotation.from_rotvec(axis * np.arctan2(s, c)[:, None])
    spin = Rotation.from_rotvec(b * rng.uniform(0, 2 * np.pi, (n, 1)))
    return (spin * base).as_matrix()


def _perpendicular(a: np.ndarray) -> np.ndarray:
    helper = np.where(np.abs(a[:, :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    v = np.cross(a, helper)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@dataclass
class Domains:
    points: np.ndarray  # [B, S, 3] object samples in the hand frame
    normals: np.ndarray  # [B, S, 3] outward, hand frame
    hits: np.ndarray  # [B, S, F] Contact Field sample index, −1 outside the finger's domain


def contact_domains(
    field: ContactField, surface: ObjectSurface, placement: Placement, cos_hit: float
) -> Domains:
    P = np.einsum("bij,sj->bsi", placement.rot, surface.points) + placement.pos[:, None]
    N = np.einsum("bij,sj->bsi", placement.rot, surface.normals)
    B, S, _ = P.shape
    hits = np.stack(
        [
            field.lookup(f, P.reshape(-1, 3), N.reshape(-1, 3), cos_hit).reshape(B, S)
            for f in range(field.n_fingers)
        ],
        axis=-1,
    )
    return Domains(P, N, hits)


@dataclass
class ContactSets:
    keep: np.ndarray  # [B] candidates that had enough domains (the arrays below are for these)
    fingers: np.ndarray  # [C, k]
    samples: np.ndarray  # [C, k] object surface sample per contact
    residual: np.ndarray  # [C] J
    forces: np.ndarray  # [C, k, 3]


def choose_fingers(domains: Domains, params: SearchParams, rng: np.random.Generator, draws: int = 1):
    """``draws`` random sets of ``n_contact`` fingers with big enough domains per candidate (dropped if
    none): [C, draws, k]."""
    size = (domains.hits >= 0).sum(1)  # [B, F]
    ok = size >= params.min_domain
    keep = ok.sum(1) >= params.n_contact
    scores = np.where(ok[keep][:, None], rng.random((int(keep.sum()), draws, ok.shape[1])), -1.0)
    fingers = np.argsort(-scores, axis=-1)[..., : params.n_contact]
    return keep, np.sort(fingers, axis=-1)


def search_contacts(
    domains: Domains,
    placement: Placement,
    surface: ObjectSurface,
    params: SearchParams,
    rng: np.random.Generator,
) -> ContactSets:
    keep, draws = choose_fingers(domains, params, rng, params.finger_draws)
    P, N = domains.points[keep], domains.normals[keep]
    C, D, k = draws.shape
    center = np.einsum("cij,j->ci", placement.rot[keep], surface.center) + placement.pos[keep]
    weight = 1.0 / surface.radius**2  # λ: torques over the object's size weigh like forces
    # the finger set: of D random sets, each with random contacts in its domains, the one scoring best
    hits = domains.hits[keep]
    in_domain = np.take_along_axis(hits[:, None], draws[:, :, None, :], axis=3) >= 0  # [C, D, S, k]
    starts = np.argmax(np.where(in_domain, rng.random(in_domain.shape), -1.0), axis=2)  # [C, D, k]
    rows_d = np.repeat(np.arange(C), D)[:, None]
    flat = starts.reshape(-1, k)
    first = solve_wrench(P[rows_d, flat], -N[rows_d, flat], np.repeat(center, D, axis=0), weight, params.mu,
                         params.wrench_iters)  # fmt: skip
    pick = np.argmin(first.residual.reshape(C, D), axis=1)
    fingers, samples = draws[np.arange(C), pick], starts[np.arange(C), pick]
    in_domain = in_domain[np.arange(C), pick]  # [C, S, k]

    def solve(rows, idx, warm):
        # forces push into the object: along the flipped outward normal
        return solve_wrench(P[rows, idx], -N[rows, idx], center[rows[:, 0]], weight, params.mu,
                            params.wrench_iters, warm)  # fmt: skip

    def crowded(idx):  # [N, k] sample indices → contacts closer than the fingers' separation
        pts = surface.points[idx]
        d = np.linalg.norm(pts[:, :, None] - pts[:, None], axis=-1) + np.eye(k) * 1e9
        return d.min(axis=(1, 2)) < params.min_separation

    best = solve(np.arange(C)[:, None], samples, None)
    best.residual[crowded(samples)] = np.inf
    K = surface.neighbours.shape[1]
    rows = np.repeat(np.arange(C), K)[:, None]
    for _ in range(params.outer):
        for i in range(k):
            for _ in range(params.inner):
                cand = surface.neighbours[samples[:, i]]  # [C, K]: perturb, then project onto the surface
                valid = np.take_along_axis(in_domain[:, :, i], cand, axis=1)  # ... and stay in the domain
                props = np.repeat(samples[:, None], K, axis=1)
                props[:, :, i] = cand
                sol = solve(rows, props.reshape(-1, k), np.repeat(best.state, K, axis=0))
                ok = valid & ~crowded(props.reshape(-1, k)).reshape(C, K)
                value = np.where(ok, sol.residual.reshape(C, K), np.inf)
                j = np.argmin(value, axis=1)
                better = value[np.arange(C), j] < best.residual
                samples[better, i] = cand[better, j[better]]
                pick = (np.arange(C) * K + j)[better]
                best.residual[better] = sol.residual[pick]
                best.forces[better] = sol.forces[pick]
                best.state[better] = sol.state[pick]
    return ContactSets(keep, fingers, samples, best.residual, best.forces)
