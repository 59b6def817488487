"""One synthesis pass: placements → contact domains → contact search → IK → filters, for a batch.

``GraspSynthesizer(hand, field, object).run(seed)`` returns the grasps that passed every filter, with
per-stage counts and timings, so a worker can call it repeatedly (multi-pass) and a benchmark can show
where the time goes. Nothing here loops over candidates in Python except the FCL narrow phase, which
sees only the pairs the vectorised broad phase keeps.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from dexray.cluster.errors import UserError
from dexray.planners.grasp.collision import CollisionChecker
from dexray.planners.grasp.contact_field import ContactField
from dexray.planners.grasp.hand import GraspHand
from dexray.planners.grasp.ik import IKParams, Obstacle, initial_configuration, solve_ik
from dexray.planners.grasp.object_surface import ObjectSurface
from dexray.planners.grasp.search import (
    SearchParams,
    contact_domains,
    place_canonical,
    place_exhaustive,
    place_on_static,
    search_contacts,
)
from dexray.planners.grasp.wrench import solve_wrench

PLACEMENTS = ("canonical", "exhaustive", "static")


@dataclass(frozen=True)
class SynthesisParams:
    batch: int = 256  # object placements per pass (the paper's outer batch)
    placement: str = "canonical"
    search: SearchParams = field(default_factory=SearchParams)
    ik: IKParams = field(default_factory=IKParams)
    residual_threshold: float = 0.05  # J accepted after the search (FSWO); the final GSWO check decides
    max_position_error: float = 0.004  # m: IK must bring every contact this close
    standoff: float = 0.002  # m: IK aims contacts this far outside the surface
    min_normal_cos: float = 0.7
    stability_mu: float = 0.5  # the final stability check is GSWO with this friction ...
    stability_threshold: float = 1e-3  # ... and this residual
    max_penetration: float = 0.002  # m, the paper's ≈ 2 mm
    max_self_penetration: float = 0.0005


@dataclass
class GraspBatch:
    """Valid grasps of one pass: the object pose in the hand frame and q, with what made them valid."""

    q: np.ndarray  # [V, nq]
    object_pos: np.ndarray  # [V, 3]
    object_quat: np.ndarray  # [V, 4] (w, x, y, z)
    fingers: np.ndarray  # [V, k]
    contact_points: np.ndarray  # [V, k, 3] hand frame, on the object surface
    contact_normals: np.ndarray  # [V, k, 3] the object's outward normals there
    residual: np.ndarray  # [V] the final GSWO residual
    penetration: np.ndarray  # [V] m
    self_penetration: np.ndarray  # [V] m
    position_error: np.ndarray  # [V] max over contacts, m
    contact_body: np.ndarray  # [V, k] hand body (kinematics index) of each contact
    contact_local: np.ndarray  # [V, k, 3] the hand contact point in that body's frame

    def __len__(self) -> int:
        return len(self.q)

    @classmethod
    def concatenate(cls, batches: list[GraspBatch]) -> GraspBatch:
        return cls(**{k: np.concatenate([getattr(b, k) for b in batches]) for k in cls.__dataclass_fields__})


@dataclass
class PassStats:
    candidates: int
    counts: dict[str, int]  # survivors after each stage
    seconds: dict[str, float]  # time per stage


class GraspSynthesizer:
    def __init__(
        self,
        hand: GraspHand,
        field: ContactField,
        surface: ObjectSurface,
        parts: list[trimesh.Trimesh],
        params: SynthesisParams = SynthesisParams(),
    ):
        if params.placement not in PLACEMENTS:
            raise UserError(f"unknown placement mode {params.placement!r}; choose from {list(PLACEMENTS)}")
        if params.placement == "static" and not hand.static_bodies:
            raise UserError(f"hand {hand.name!r} declares no static links for the 'static' placement")
        if params.search.n_contact > hand.n_fingers:
            raise UserError(
                f"n_contact {params.search.n_contact} exceeds the {hand.n_fingers} fingers of {hand.name}"
            )
        self.hand, self.field, self.surface, self.params = hand, field, surface, params
        self.collision = CollisionChecker(hand, parts, params.max_penetration, params.max_self_penetration)

    def _place(self, rng):
        p = self.params
        if p.placement == "canonical":
            return place_canonical(self.hand, self.surface, p.batch, rng)
        if p.placement == "exhaustive":
            return place_exhaustive(self.field, self.surface, p.batch, rng)
        return place_on_static(self.hand, self.surface, p.batch, rng)

    def run(self, seed: int) -> tuple[GraspBatch, PassStats]:
        p, hand = self.params, self.hand
        rng = np.random.default_rng(seed)
        clock, counts, seconds = time.perf_counter(), {}, {}

        def lap(stage: str, survivors: int) -> None:
            nonlocal clock
            now = time.perf_counter()
            seconds[stage], counts[stage], clock = now - clock, int(survivors), now

        placement = self._place(rng)
        lap("placement", p.batch)
        domains = contact_domains(self.field, self.surface, placement, p.search.cos_hit)
        lap("domains", p.batch)
        sets = search_contacts(domains, placement, self.surface, p.search, rng)
        good = sets.residual <= p.residual_threshold
        lap("contact_search", good.sum())

        keep_idx = np.flatnonzero(sets.keep)[good]
        fingers, samples = sets.fingers[good], sets.samples[good]
        rows = np.arange(len(keep_idx))[:, None]
        target_p = domains.points[keep_idx][rows, samples]
        target_n = domains.normals[keep_idx][rows, samples]
        field_samples = domains.hits[keep_idx][rows, samples, fingers]
        center = (
            np.einsum("cij,j->ci", placement.rot[keep_idx], self.surface.center) + placement.pos[keep_idx]
        )
        q0, body, local_p, local_n = initial_configuration(
            hand, self.field, fingers, field_samples, rng, center
        )
        obstacle = None
        if p.ik.repulsion > 0:
            obstacle = Obstacle(self.surface.points, self.surface.normals, placement.rot[keep_idx],
                                placement.pos[keep_idx])  # fmt: skip
        # aim each contact a little outside the surface: IK errors then leave gaps (the validation's squeeze
        # closes them) instead of penetrations
        aim = target_p + p.standoff * target_n
        ik = solve_ik(hand, q0, body, local_p, local_n, aim, target_n, p.ik, obstacle)
        ik.position_error = np.linalg.norm(ik.hand_points - target_p, axis=-1)
        reached = (ik.position_error.max(1) <= p.max_position_error) & (
            ik.normal_cos.min(1) >= p.min_normal_cos
        )
        lap("kinematics", reached.sum())

        sel = np.flatnonzero(reached)
        rot, pos = placement.rot[keep_idx[sel]], placement.pos[keep_idx[sel]]
        report = self.collision.check(ik.q[sel], rot, pos)
        lap("collision", report.ok.sum())

        sel2 = sel[report.ok]
        center = (
            np.einsum("cij,j->ci", placement.rot[keep_idx[sel2]], self.surface.center)
            + placement.pos[keep_idx[sel2]]
        )
        stable = solve_wrench(target_p[sel2], -target_n[sel2], center, 1.0 / self.surface.radius**2,
                              p.stability_mu, iters=60)  # fmt: skip
        ok = stable.residual <= p.stability_threshold
        lap("stability", ok.sum())

        final = sel2[ok]
        in_report = np.flatnonzero(report.ok)[ok]
        batch = GraspBatch(
            q=ik.q[final],
            object_pos=placement.pos[keep_idx[final]],
            object_quat=Rotation.from_matrix(placement.rot[keep_idx[final]]).as_quat(scalar_first=True)
            if len(final)
            else np.zeros((0, 4)),
            fingers=fingers[final],
            contact_points=target_p[final],
            contact_normals=target_n[final],
            residual=stable.residual[ok],
            penetration=report.penetration[in_report],
            self_penetration=report.self_penetration[in_report],
            position_error=ik.position_error[final].max(1),
            contact_body=ik.body[final],
            contact_local=ik.local_points[final],
        )
        return batch, PassStats(p.batch, counts, seconds)
