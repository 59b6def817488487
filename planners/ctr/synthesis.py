"""Goal-conditioned contact-configuration synthesis (the paper's Section 7) for the Allegro cube.

Given the cube's pose q_o and goal poses q_og, find hand joints q_a from which the local MPC reaches
the goals well. The cost of a candidate is the Brief Review's

    C(q_a; q_o, q_og) = Σ_goals V(q_a; q_o, q_og) − α · r(q_a; q_o)²

* V: the finite-horizon value of the local MPC, here the rolled-out cost after a short CtrTrajOpt
  (R-CTR, ``value_T`` steps, ``value_iters`` iterations) on the reduced model;
* r: the robustness regulariser, the radius of the largest ball (in wrench space, torques divided
  by the cube's half size so both parts are in N) centred on the nominal wrench and contained in the
  RA-CTR wrench set W = {Σ_i J_o,iᵀ R_i f̂_i : ‖δu‖ ≤ ρ, λ̂_i ∈ 𝒬³ ∀i} (action-only, relaxed: only the
  linearised forces' friction cones, f̂ = f̄ + D δu). W is convex, so r = min over unit directions d
  of the support h_W(d) − dᵀw̄, estimated on the signed axes and ``n_dirs`` random directions
  (one small SOCP each, one DPP problem re-parameterised by d). It is measured in the in-palm
  subspace (F_x, F_y, τ_z/L) of the yaw reorientation task: the normal force and the tilting
  torques of a cube resting on the palm are set by gravity and the palm, not by the contact
  configuration (no fingertip can lift the cube), so in full 6-D the ball is always empty;
* the reduced model (``assets.ctr_systems.allegro_reduced``): the palm, the cube and four free
  fingertip spheres with a Cartesian stiffness. The problem is nonconvex: candidates are sampled
  from each finger's reachable contact set (random joint vectors within the ranges whose fingertip
  lands near the cube's surface, carried to the contact distance) and every candidate is then mapped
  to the hand by inverse kinematics (damped least squares per finger within the joint ranges);
  candidates the hand cannot reach exactly, or whose other links would penetrate the cube, are
  dropped before they are scored, and the scored configuration is the IK result (what the hand will
  actually do), not the sample.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cvxpy as cp
import mujoco
import numpy as np

from dexray.planners.ctr.cqdc import CqdcParams, CqdcSystem
from dexray.planners.ctr.socp import SocpWeights
from dexray.planners.ctr.trajopt import CtrTrajOpt

FINGERS = ("index", "middle", "ring", "thumb")


@dataclass
class SynthesisParams:
    n_samples: int = 24
    alpha: float = 500.0  # N⁻²: α·r² spans about a tenth of V's spread over candidates (r ≈ 0.1–0.2 N)
    value_T: int = 4
    value_iters: int = 3
    trust_radius: float = 0.01  # ρ of the RA-CTR wrench set (m of fingertip command)
    n_dirs: int = 14
    ik_tol: float = 2e-3  # m
    gap: float = 0.0015  # sphere surface to cube face at the sampled contact (m)
    seed: int = 0


@dataclass
class Candidate:
    q_hand: np.ndarray  # full hand + cube configuration (allegro_hand qpos)
    q_reduced: np.ndarray  # the reduced model at the IK'd fingertip positions
    value: float
    radius: float
    cost: float
    faces: tuple  # the sample drawn from each finger's reachable pool
    ik_err: float


@dataclass
class SynthesisResult:
    best: Candidate | None
    candidates: list[Candidate] = field(default_factory=list)
    n_sampled: int = 0
    n_reachable: int = 0
    wall_s: float = 0.0


# ---- kinematics --------------------------------------------------------------------------------------
class HandKinematics:
    """Fingertip positions and damped-least-squares IK of the 16-dof hand (a private MjData)."""

    def __init__(self, hand: CqdcSystem):
        self.hand = hand
        m = hand.model
        self.data = mujoco.MjData(m)
        self.tip = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{f}_tip") for f in FINGERS]
        jid = m.dof_jntid[hand.idx_a]
        self.lo, self.hi = m.jnt_range[jid, 0].copy(), m.jnt_range[jid, 1].copy()
        self._jac = np.zeros((3, m.nv))

    def tips(self, q: np.ndarray) -> np.ndarray:
        d = self.data
        d.qpos[:] = q
        mujoco.mj_kinematics(self.hand.model, d)
        return np.array([d.geom_xpos[g] for g in self.tip])

    def ik(self, q: np.ndarray, targets: np.ndarray, iters: int = 60, damping: float = 1e-4):
        """Joints putting each fingertip centre at targets (4, 3); returns (q, max error)."""
        m, d, h = self.hand.model, self.data, self.hand
        q = np.array(q, float)
        qa = h.q_a(q).copy()
        for _ in range(iters):
            q[h.qadr_a] = qa
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            err = targets - np.array([d.geom_xpos[g] for g in self.tip])
            if np.abs(err).max() < 1e-5:
                break
            for i, g in enumerate(self.tip):
                mujoco.mj_jacGeom(m, d, self._jac, None, g)
                cols = list(range(4 * i, 4 * i + 4))
                J = self._jac[:, h.idx_a[cols]]
                step = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(3), err[i])
                qa[cols] = np.clip(qa[cols] + step, self.lo[cols], self.hi[cols])
        q[h.qadr_a] = qa
        return q, float(np.linalg.norm(targets - self.tips(q), axis=1).max())


# ---- the wrench set ---------------------------------------------------------------------------------
class WrenchRadius:
    """Inscribed-ball radius of the RA-CTR wrench set at (q, u) of a system with one free object."""

    def __init__(
        self,
        system: CqdcSystem,
        trust_radius: float,
        n_dirs: int,
        length: float,
        seed: int = 0,
        axes: tuple[int, ...] = (0, 1, 5),
    ):
        self.system, self.rho, self.length = system, trust_radius, length
        self.axes = np.asarray(axes)
        k = len(axes)
        rng = np.random.default_rng(seed)
        rand = rng.normal(size=(n_dirs, k))
        self.dirs = np.vstack([np.eye(k), -np.eye(k), rand / np.linalg.norm(rand, axis=1, keepdims=True)])
        self._problems: dict[int, tuple] = {}

    def _problem(self, nc: int):
        if nc not in self._problems:
            nu = self.system.nu
            du = cp.Variable(nu)
            c = cp.Parameter(nu)  # Gᵀd: the direction's wrench gain per δu (one parameter keeps it DPP)
            Dn, Dt1, Dt2 = cp.Parameter((nc, nu)), cp.Parameter((nc, nu)), cp.Parameter((nc, nu))
            ln, lt1, lt2 = cp.Parameter(nc), cp.Parameter(nc), cp.Parameter(nc)
            cons = [
                cp.norm(du) <= self.rho,
                cp.SOC(ln + Dn @ du, cp.vstack([lt1 + Dt1 @ du, lt2 + Dt2 @ du]), axis=0),
            ]
            prob = cp.Problem(cp.Maximize(c @ du), cons)
            self._problems[nc] = (prob, c, (Dn, Dt1, Dt2), (ln, lt1, lt2))
        return self._problems[nc]

    def __call__(self, q: np.ndarray, u: np.ndarray) -> float:
        s = self.system
        st = s.smoothed_step(q, u)
        se = s.sensitivities(st, "frozen")
        cs = st.contacts
        if cs.n == 0:
            return 0.0
        R = np.concatenate([cs.normal[:, :, None], np.transpose(cs.tangent, (0, 2, 1))], axis=2)  # (nc,3,3)
        Jo = cs.Jc[:, :, s.idx_o]  # (nc, 3, 6)
        W = np.einsum("ckn,ckj->cnj", Jo, R)  # wrench on the object per unit contact-frame force
        scale = np.array([1, 1, 1, 1 / self.length, 1 / self.length, 1 / self.length])
        G = np.einsum("cnj,cju->nu", W, se.D) * scale[:, None]
        mu = cs.mu
        lam = st.force * np.stack([mu, np.ones_like(mu), np.ones_like(mu)], 1)  # λ̃ = (μ f_n, f_t)
        D = se.D * np.stack([mu, np.ones_like(mu), np.ones_like(mu)], 1)[:, :, None]
        prob, c, Dp, lp = self._problem(cs.n)
        G = G[self.axes]
        for k in range(3):
            Dp[k].value, lp[k].value = D[:, k], lam[:, k]
        support = []
        for direction in self.dirs:
            c.value = G.T @ direction
            try:
                prob.solve(solver=cp.CLARABEL)
                support.append(prob.value if prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) else 0.0)
            except cp.error.SolverError:
                support.append(0.0)
        return float(max(0.0, min(support)))


# ---- synthesis --------------------------------------------------------------------------------------
def _yaw_rotation(q_cube_quat: np.ndarray) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q_cube_quat, float))
    return R.reshape(3, 3)


class ContactSynthesizer:
    """Samples, maps by IK, and scores contact configurations; one instance is reused for many poses."""

    def __init__(self, hand: CqdcSystem, params: SynthesisParams | None = None):
        from dexray.assets.ctr_systems import CUBE_HALF, allegro_reduced

        self.p = params or SynthesisParams()
        self.hand = hand
        self.kin = HandKinematics(hand)
        self.reduced = allegro_reduced(CqdcParams(h=hand.params.h, kappa=hand.params.kappa))
        self.half = CUBE_HALF
        r = self.reduced
        wq = np.zeros(r.nv)
        wq[r.idx_o[:3]], wq[r.idx_o[3:]] = 100.0, 10.0
        sq = np.ones(r.nv)
        sq[r.idx_o[:3]] = 10.0
        self.value_opt = CtrTrajOpt(
            r,
            T=self.p.value_T,
            weights=SocpWeights(q=wq, terminal=10.0, du=0.1),
            kind="rctr",
            radius=0.01,
            n_iter=self.p.value_iters,
            geometry="frozen",
            tr_scale_q=sq,
            max_command=0.02,
        )
        self.wrench = WrenchRadius(r, self.p.trust_radius, self.p.n_dirs, CUBE_HALF, self.p.seed)
        self.cube_qpos_hand = np.array([i for i in range(hand.nq) if i not in set(hand.qadr_a)])
        self.cube_qpos_red = np.array([i for i in range(r.nq) if i not in set(r.qadr_a)])
        self._link_geoms = None

    def _reach_pools(self, q_hand: np.ndarray, cube_pose: np.ndarray, rng, n: int = 300) -> list[np.ndarray]:
        """Per finger, targets on the cube the finger can reach: random joint vectors within the ranges,
        their fingertip centres within 6 mm of the contact distance from the cube (outside it, not
        under it), each carried along the box's distance gradient to exactly that distance."""
        from dexray.assets.ctr_systems import ALLEGRO_TIP_R

        c, R = cube_pose[:3], _yaw_rotation(cube_pose[3:7])
        want = ALLEGRO_TIP_R + self.p.gap
        kin, h = self.kin, self.hand
        pools = []
        for i in range(4):
            cols = np.arange(4 * i, 4 * i + 4)
            Q = np.tile(q_hand, (n, 1))
            Q[:, h.qadr_a[cols]] = rng.uniform(kin.lo[cols], kin.hi[cols], (n, 4))
            tips = np.array([kin.tips(qq)[i] for qq in Q])
            local = (tips - c) @ R  # cube frame
            closest = np.clip(local, -self.half, self.half)
            gap = np.linalg.norm(local - closest, axis=1)
            outside = gap > 1e-6
            normal = np.zeros_like(local)
            normal[outside] = (local - closest)[outside] / gap[outside, None]
            ok = outside & (np.abs(gap - want) < 0.006) & (normal[:, 2] > -0.5)
            ok &= np.abs(closest).max(axis=1) <= self.half  # trivially true; keeps intent explicit
            target = c + (closest[ok] + normal[ok] * want) @ R.T
            pools.append(target)
        return pools

    def _sample_targets(self, pools: list[np.ndarray], rng) -> tuple[np.ndarray, tuple] | None:
        if any(len(p) == 0 for p in pools):
            return None
        idx = tuple(int(rng.integers(len(p))) for p in pools)
        return np.array([p[k] for p, k in zip(pools, idx)]), idx

    def _links_clear(self, q_hand: np.ndarray) -> bool:
        """No finger link other than the tips penetrates the cube (the reduced model does not see them)."""
        cs = self.hand.contacts(q_hand)
        m = self.hand.model
        for key, phi in zip(cs.keys, cs.phi):
            names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in key[:2]}
            link = "cube" in names and "palm" not in names and not any(n.endswith("_tip") for n in names)
            if link and phi < 0.0:
                return False
        return True

    def reduced_config(self, q_hand: np.ndarray) -> np.ndarray:
        r = self.reduced
        q = np.zeros(r.nq)
        q[r.qadr_a] = self.kin.tips(q_hand).reshape(-1)
        q[self.cube_qpos_red] = q_hand[self.cube_qpos_hand]
        return q

    def score(self, q_red: np.ndarray, goals: list[np.ndarray]) -> tuple[float, float]:
        r = self.reduced
        value = 0.0
        U0 = np.tile(r.q_a(q_red), (self.p.value_T, 1))
        for g in goals:
            goal = q_red.copy()
            goal[self.cube_qpos_red] = g
            res = self.value_opt.solve(q_red, U0, goal)
            value += res.cost
        radius = self.wrench(q_red, r.q_a(q_red))
        return value, radius

    def synthesize(self, q_hand_start: np.ndarray, goals: list[np.ndarray]) -> SynthesisResult:
        """Best contact configuration for the cube pose of q_hand_start (7-vector) and the goal poses."""
        t0 = time.perf_counter()
        rng = np.random.default_rng(self.p.seed)
        cube = q_hand_start[self.cube_qpos_hand]
        out = SynthesisResult(None)
        pools = self._reach_pools(q_hand_start, cube, rng)
        for _ in range(self.p.n_samples):
            sample = self._sample_targets(pools, rng)
            if sample is None:
                break
            targets, faces = sample
            out.n_sampled += 1
            q_ik, err = self.kin.ik(q_hand_start, targets)
            if err > self.p.ik_tol or not self._links_clear(q_ik):
                continue
            out.n_reachable += 1
            q_red = self.reduced_config(q_ik)
            try:
                value, radius = self.score(q_red, goals)
            except RuntimeError:  # a degenerate candidate (no strictly feasible step): skip it
                continue
            cand = Candidate(q_ik, q_red, value, radius, value - self.p.alpha * radius**2, faces, err)
            out.candidates.append(cand)
            if out.best is None or cand.cost < out.best.cost:
                out.best = cand
        out.wall_s = time.perf_counter() - t0
        return out
