"""Hand–object and hand–hand collision filtering (seed-004 §2.7): an AABB broad phase, then GJK/EPA in FCL.

The broad phase is vectorised over candidates: world AABBs of every hand geom (from the batched FK and
MuJoCo's geom AABBs) against the object's convex parts and against the other hand geoms. Only the pairs
it keeps reach python-fcl, whose GJK-based narrow phase on primitives and convex parts also returns the
penetration depth. A grasp passes when no hand–object pair penetrates more than ``max_penetration`` (the
paper's ≈ 2 mm) and no two hand links that are not neighbours in the tree touch beyond ``max_self``.
"""

from __future__ import annotations

from dataclasses import dataclass

import fcl
import mujoco
import numpy as np
import trimesh

from dexray.planners.grasp.hand import GraspHand
from dexray.planners.grasp.kinematics import KinematicsResult, quat_to_mat
from dexray.planners.grasp.surface import collision_geoms


def _fcl_geometry(model: mujoco.MjModel, g: int):
    t, size = model.geom_type[g], model.geom_size[g]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_SPHERE:
        return fcl.Sphere(size[0])
    if t == G.mjGEOM_CAPSULE:
        return fcl.Capsule(size[0], 2 * size[1])
    if t == G.mjGEOM_CYLINDER:
        return fcl.Cylinder(size[0], 2 * size[1])
    if t == G.mjGEOM_BOX:
        return fcl.Box(*(2 * size[:3]))
    if t == G.mjGEOM_ELLIPSOID:
        return fcl.Ellipsoid(*size[:3])
    if t == G.mjGEOM_MESH:
        from dexray.planners.grasp.surface import geom_mesh

        mesh = geom_mesh(model, g)
        T = np.eye(4)  # geom_mesh applied the geom's pose; undo it, FCL gets the pose separately
        T[:3, :3], T[:3, 3] = quat_to_mat(model.geom_quat[g]), model.geom_pos[g]
        mesh.apply_transform(np.linalg.inv(T))
        return convex(mesh)
    raise ValueError(f"geom type {int(t)} has no FCL shape")


def convex(mesh: trimesh.Trimesh):
    hull = mesh.convex_hull
    faces = np.hstack([np.full((len(hull.faces), 1), 3), hull.faces]).ravel()
    return fcl.Convex(np.asarray(hull.vertices, float), len(hull.faces), faces)


@dataclass
class CollisionReport:
    ok: np.ndarray  # [C] passes both tests
    penetration: np.ndarray  # [C] deepest hand–object penetration (m), 0 when none
    self_penetration: np.ndarray  # [C] deepest hand–hand penetration (m)


class CollisionChecker:
    """FCL shapes of a hand and an object (its convex parts), and the batched filter between them."""

    def __init__(self, hand: GraspHand, parts: list[trimesh.Trimesh], max_penetration=0.002, max_self=0.0005):
        model, kin = hand.model, hand.kin
        self.kin = kin
        self.max_penetration, self.max_self = max_penetration, max_self
        geoms, bodies = [], []
        for i, b in enumerate(kin.body_ids):
            for g in collision_geoms(model, b):
                geoms.append(g)
                bodies.append(i)
        self.geom_body = np.array(bodies)
        self.geom_pos = model.geom_pos[geoms].copy()
        self.geom_rot = quat_to_mat(model.geom_quat[geoms])
        aabb = model.geom_aabb[geoms]  # [center(3), half sizes(3)] in the geom frame
        self.aabb_center, self.aabb_half = aabb[:, :3].copy(), aabb[:, 3:].copy()
        self.hand_objects = [fcl.CollisionObject(_fcl_geometry(model, g), fcl.Transform()) for g in geoms]
        self.part_objects = [fcl.CollisionObject(convex(p), fcl.Transform()) for p in parts]
        self.part_vertices = [np.asarray(p.convex_hull.vertices, float) for p in parts]
        # hand–hand pairs worth testing: different bodies, not parent and child, not excluded by the model
        parent = kin.parent
        index = {int(b): i for i, b in enumerate(kin.body_ids)}
        excluded = set()
        for sig in model.exclude_signature:
            a, b = index.get(int(sig >> 16)), index.get(int(sig & 0xFFFF))
            excluded |= {(a, b), (b, a)}
        pairs = []
        for a in range(len(geoms)):
            for b in range(a + 1, len(geoms)):
                ba, bb = bodies[a], bodies[b]
                if ba != bb and parent[ba] != bb and parent[bb] != ba and (ba, bb) not in excluded:
                    pairs.append((a, b))
        self.self_pairs = np.array(pairs, dtype=int).reshape(-1, 2)
        self.request = fcl.CollisionRequest(enable_contact=True, num_max_contacts=1)

    def geom_poses(self, fk: KinematicsResult) -> tuple[np.ndarray, np.ndarray]:
        R = fk.body_rot[:, self.geom_body]  # [C, G, 3, 3]
        t = fk.body_pos[:, self.geom_body] + np.einsum("cgij,gj->cgi", R, self.geom_pos)
        return t, np.einsum("cgij,gjk->cgik", R, self.geom_rot)

    def check(self, q: np.ndarray, obj_rot: np.ndarray, obj_pos: np.ndarray) -> CollisionReport:
        """q [C, nq]; the object's pose in the hand frame (rot [C, 3, 3], pos [C, 3])."""
        C = len(q)
        t, R = self.geom_poses(self.kin.forward(q))
        centers = t + np.einsum("cgij,gj->cgi", R, self.aabb_center)
        half = np.einsum("cgij,gj->cgi", np.abs(R), self.aabb_half)
        lo_h, hi_h = centers - half, centers + half
        part_lo, part_hi = [], []
        for v in self.part_vertices:
            w = np.einsum("cij,vj->cvi", obj_rot, v) + obj_pos[:, None]
            part_lo.append(w.min(1))
            part_hi.append(w.max(1))
        lo_o, hi_o = np.stack(part_lo, 1), np.stack(part_hi, 1)  # [C, P, 3]
        overlap = np.all((lo_h[:, :, None] <= hi_o[:, None]) & (lo_o[:, None] <= hi_h[:, :, None]), axis=-1)
        pen = np.zeros(C)
        hand, parts = self.hand_objects, self.part_objects
        for c, g, p in zip(*np.nonzero(overlap)):
            depth = self._depth(hand[g], t[c, g], R[c, g], parts[p], obj_pos[c], obj_rot[c])
            pen[c] = max(pen[c], depth)
        a, b = self.self_pairs[:, 0], self.self_pairs[:, 1]
        self_overlap = np.all((lo_h[:, a] <= hi_h[:, b]) & (lo_h[:, b] <= hi_h[:, a]), axis=-1)  # [C, pairs]
        self_pen = np.zeros(C)
        for c, k in zip(*np.nonzero(self_overlap)):
            ga, gb = self.self_pairs[k]
            depth = self._depth(hand[ga], t[c, ga], R[c, ga], hand[gb], t[c, gb], R[c, gb])
            self_pen[c] = max(self_pen[c], depth)
        ok = (pen <= self.max_penetration) & (self_pen <= self.max_self)
        return CollisionReport(ok, pen, self_pen)

    def _depth(self, a, ta, Ra, b, tb, Rb) -> float:
        a.setTransform(fcl.Transform(Ra, ta))
        b.setTransform(fcl.Transform(Rb, tb))
        result = fcl.CollisionResult()
        if not fcl.collide(a, b, self.request, result):
            return 0.0
        return max((c.penetration_depth for c in result.contacts), default=0.0)
