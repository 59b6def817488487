"""The convex quasi-dynamic contact step (CQDC), exact and log-barrier smoothed, with its sensitivities.

One step from configuration q under the position command u (robot joints driven by a stiffness
controller with gains Kp) solves, in velocity form (δq = h·v),

    min_v  ½ vᵀQv − τ_hᵀv     s.t.  w_i = J_i v + e_i ∈ 𝒬³   (Lorentz cone), every contact i

    Q   = blkdiag(M̃_o, h²·diag(Kp))                       (object block, robot block)
    τ_h = [h·τ_ext,o ;  h·Kp∘(u − q_a)]                  (robot gravity is compensated)
    J_i = [n̂ᵀJc/μ ; t̂₁ᵀJc ; t̂₂ᵀJc],   e_i = [φ_i/(μh), 0, 0]

with φ_i the signed distance, n̂ the contact normal, t̂₁, t̂₂ the tangents and Jc the 3×nv Jacobian of
the contact points' relative velocity, all from MuJoCo (``mj_collision`` with geom/pair margins so
that near contacts are reported, ``mj_jac`` at the two witness points). Multiplying the cone by μh
gives Anitescu's relaxation φ_i + h·n̂ᵀJc v ≥ μ‖h·T̂ᵀJc v‖. M̃_o is the object block of MuJoCo's mass
matrix scaled as in the reference simulator: M_o·(min Kp·h²)/(max diag M_o)/mass_scale.

The contact impulses are the duals λ_i ∈ 𝒬³ of the cones (Qv − τ_h = Σ J_iᵀλ_i); the contact force
in the contact frame is f_i = (f_n, f_t1, f_t2) = (λ_i0/(μh), λ_i1/h, λ_i2/h), so ‖f_t‖ ≤ μ f_n.
Note λ_i/h = (μ f_n, f_t) is the force with its normal part scaled by μ, a member of the standard
second-order cone; the trust-region SOCPs use that form.

* ``exact_step`` solves the SOCP with Clarabel (its own API).
* ``smoothed_step`` solves the log-barrier relaxation f_κ,

      min_v  κ·(½vᵀQv − τ_hᵀv) − Σ_i log(w_i0² − w_i1² − w_i2²),

  by damped Newton with backtracking. κ multiplies the cost: κ → ∞ recovers the exact step, small κ
  smooths more (forces at a distance: a lone contact at gap φ₊ pushes with f_n = 2/(κ φ₊)). The
  smoothed duals are λ_κ,i = 2 w̄_i/(κ d_i), w̄ = (w0, −w1, −w2), d = w0² − ‖w_1:2‖² (so λᵀw = 2/κ).
* ``sensitivities`` applies the implicit function theorem to the smoothed optimality condition
  G(v; q, u) = κ(Qv − τ_h) − Σ J_iᵀ ψ(w_i) = 0, ψ = ∇log d, whose Jacobian ∂G/∂v is the Newton
  Hessian H = κQ + Σ J_iᵀ D_i J_i (D_i = −∇²log d). dv = −H⁻¹ ∂G/∂θ dθ, one Cholesky factor for all
  right-hand sides, then A = ∂q₊/∂q, B = ∂q₊/∂u, C_i = ∂f_i/∂q, D_i = ∂f_i/∂u.

The q-dependence of the contact geometry in A and C (``geometry=``):

* ``"full"`` (default): ∂G/∂q contains the stiffness term, the signed distances φ_i(q), the
  contact Jacobians J_i(q) (normal and tangent rotation, witness-point motion, link Jacobians) and
  the object's generalised gravity τ_ext(q). The derivatives of J_i, e_i and τ_ext come from central
  differences of MuJoCo's own collision/Jacobian evaluation at q ± ε (MuJoCo has no autodiff; this is
  what the reference code gets from Drake's AutoDiff of J). Contacts are matched across the
  perturbed evaluations by (geom1, geom2, index within the pair) with the tangent reference axis
  held fixed. The step is *not* differenced: the solver runs once.
* ``"frozen"``: J_i held at its value at q, only φ_i varies, with the exact gradient ∂φ_i/∂q = n̂ᵀJc
  (no extra collision calls). It is the exact derivative of the step with its contact geometry
  linearised at the nominal q, and differs from the true derivative by the curvature terms.

Both are tested against finite differences of the step itself in tests/test_ctr_cqdc.py.

Configurations are MuJoCo qpos vectors (quaternions for free bodies); every derivative with respect
to q, and A's rows, are in MuJoCo's tangent coordinates (mj_integratePos / mj_differentiatePos: world
linear and body-frame angular velocity for free joints), so A is nv×nv. For planar systems (slide and
hinge joints only) tangent coordinates are the coordinates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import clarabel
import mujoco
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

_SIGN = np.array([1.0, -1.0, -1.0])
_FREE, _BALL = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)


@dataclass
class CqdcParams:
    """Step parameters. Defaults follow the reference planar-pushing set-up (h = 0.1, mass scale 5)."""

    h: float = 0.1
    kappa: float = 100.0
    mass_scale: float | None = 5.0  # None: the object's true mass matrix
    newton_tol: float = 1e-11  # on the Newton decrement λ²/2 (scale-free: the objective is self-concordant)
    newton_max_iter: int = 100
    geometry_eps: float = 1e-6  # central-difference step for ∂J/∂q, ∂e/∂q, ∂τ_ext/∂q ("full" geometry)
    clarabel_tol: float = 1e-10


@dataclass
class ContactSet:
    """Contact geometry at one configuration, in the order MuJoCo reports it."""

    phi: np.ndarray  # (nc,) signed distances
    normal: np.ndarray  # (nc, 3) n̂, from geom1 to geom2 (world frame)
    tangent: np.ndarray  # (nc, 2, 3) t̂₁, t̂₂
    Jc: np.ndarray  # (nc, 3, nv) relative velocity of the witness points (body2's minus body1's)
    mu: np.ndarray  # (nc,)
    keys: list[tuple[int, int, int]]  # (geom1, geom2, index within the pair)
    ref_axis: np.ndarray  # (nc, 3) axis used to build the tangents (held fixed for perturbed copies)
    pos: np.ndarray  # (nc, 3) contact midpoints
    tau_ext: np.ndarray  # (nv,) generalised external force on the object dofs (gravity), zero on the robot

    @property
    def n(self) -> int:
        return len(self.phi)

    def cone_jacobian(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(J (nc,3,nv), e (nc,3)) of the velocity-form cones J_i v + e_i ∈ 𝒬³."""
        nc, nv = self.n, self.Jc.shape[2]
        J = np.empty((nc, 3, nv))
        J[:, 0] = np.einsum("ck,ckn->cn", self.normal, self.Jc) / self.mu[:, None]
        J[:, 1:] = np.einsum("cjk,ckn->cjn", self.tangent, self.Jc)
        e = np.zeros((nc, 3))
        e[:, 0] = self.phi / (self.mu * h)
        return J, e

    def normal_jacobian(self) -> np.ndarray:
        """(nc, nv): n̂ᵀJc = ∂φ/∂q in tangent coordinates."""
        return np.einsum("ck,ckn->cn", self.normal, self.Jc)

    def tangent_jacobian(self) -> np.ndarray:
        """(nc, 2, nv): T̂ᵀJc."""
        return np.einsum("cjk,ckn->cjn", self.tangent, self.Jc)


@dataclass
class StepResult:
    """One CQDC step. ``force`` is (f_n, f_t1, f_t2) per contact in its contact frame (N)."""

    q: np.ndarray
    u: np.ndarray
    q_next: np.ndarray
    v: np.ndarray
    lam: np.ndarray  # (nc, 3) cone duals (impulses in J_i's scaling)
    force: np.ndarray  # (nc, 3)
    contacts: ContactSet
    tau_h: np.ndarray
    kappa: float | None = None  # None: exact step
    newton_iters: int = 0
    # smoothed-step internals reused by the sensitivities
    J: np.ndarray | None = None
    e: np.ndarray | None = None
    H_chol: tuple | None = None
    Dw: np.ndarray | None = None  # (nc, 3, 3) −∇²log d at the solution
    psi: np.ndarray | None = None  # (nc, 3) ∇log d at the solution


@dataclass
class Sensitivities:
    """A = ∂q₊/∂q (nv×nv, tangent), B = ∂q₊/∂u (nv×nu), C = ∂f/∂q (nc,3,nv), D = ∂f/∂u (nc,3,nu)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    geometry: str
    n_unmatched: int = 0  # contacts absent at a perturbed configuration (their geometry term is dropped)
    dv_dq: np.ndarray | None = field(default=None, repr=False)
    dv_du: np.ndarray | None = field(default=None, repr=False)


def _full_mass_matrix(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    M = np.zeros((m.nv, m.nv))
    try:  # MuJoCo ≥ 3.4: mj_fullM(m, d, dst)
        mujoco.mj_fullM(m, d, M)
    except TypeError:  # earlier: mj_fullM(m, dst, qM)
        mujoco.mj_fullM(m, M, d.qM)
    return M


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a × b for (n, 3) arrays (np.cross's generality costs ~10× on these tiny arrays)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _smooth_tangents(n: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """t̂₁ = ref×n̂/‖·‖, t̂₂ = n̂×t̂₁ (smooth in n̂ while ref is held fixed)."""
    t1 = _cross(ref, n)
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = _cross(n, t1)
    return np.stack([t1, t2], axis=1)


class CqdcSystem:
    """A MuJoCo model split into object (unactuated) and robot (actuated, stiffness-controlled) dofs.

    ``robot_joints``: names of the robot's hinge/slide joints, in the order of u. Every other dof is
    an object dof. ``planar_axis``: for planar systems the plane normal (tangent t̂₂ is then that axis
    and t̂₁ lies in the plane); None picks, per contact, the world axis least aligned with n̂.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        robot_joints: Sequence[str],
        kp: Sequence[float] | np.ndarray,
        params: CqdcParams | None = None,
        planar_axis: Sequence[float] | None = None,
        name: str = "system",
    ):
        self.model = model
        self.data = mujoco.MjData(model)
        self.params = params or CqdcParams()
        self.name = name
        self.nq, self.nv = model.nq, model.nv
        jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot_joints]
        if min(jids) < 0:
            raise ValueError(f"unknown robot joint in {robot_joints}")
        for j in jids:
            if int(model.jnt_type[j]) not in (_HINGE, _SLIDE):
                raise ValueError("robot joints must be hinge or slide joints")
        self.idx_a = np.array([model.jnt_dofadr[j] for j in jids])  # robot dofs (order of u)
        self.qadr_a = np.array([model.jnt_qposadr[j] for j in jids])
        self.idx_o = np.array([i for i in range(self.nv) if i not in set(self.idx_a)], dtype=int)
        self.nu = len(self.idx_a)
        self.kp = np.broadcast_to(np.asarray(kp, dtype=float), (self.nu,)).copy()
        self.planar_axis = None if planar_axis is None else np.asarray(planar_axis, float)
        self._jacp = np.zeros((3, self.nv))
        # The object's mass matrix (q-independent for the systems here: free bodies and planar
        # slide-slide-hinge chains whose hinge passes through the centre of mass).
        mujoco.mj_forward(model, self.data)
        self.mass_matrix = _full_mass_matrix(model, self.data)
        self.Q = self._cost_matrix()

    # ---- configuration helpers -------------------------------------------------------------------
    def q_a(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q)[self.qadr_a]

    def integrate(self, q: np.ndarray, dq: np.ndarray, scale: float = 1.0) -> np.ndarray:
        out = np.array(q, dtype=float)
        mujoco.mj_integratePos(self.model, out, np.asarray(dq, dtype=float), scale)
        return out

    def difference(self, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
        """Tangent vector δ at q1 with integrate(q1, δ) = q2."""
        out = np.zeros(self.nv)
        mujoco.mj_differentiatePos(self.model, out, 1.0, np.asarray(q1, float), np.asarray(q2, float))
        return out

    def integrate_jacobians(self, q: np.ndarray, v: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(Jq, Jv): δq₊ = Jq δq + Jv δv for q₊ = integrate(q, v, h), all in tangent coordinates."""
        m = self.model
        Jq, Jv = np.eye(self.nv), h * np.eye(self.nv)
        for j in range(m.njnt):
            t, a = int(m.jnt_type[j]), m.jnt_dofadr[j]
            if t in (_FREE, _BALL):
                r = a + 3 if t == _FREE else a
                Dq, Dv, Ds = np.zeros(9), np.zeros(9), np.zeros(3)
                mujoco.mjd_quatIntegrate(np.ascontiguousarray(v[r : r + 3]), h, Dq, Dv, Ds)
                Jq[r : r + 3, r : r + 3] = Dq.reshape(3, 3)
                Jv[r : r + 3, r : r + 3] = h * Dv.reshape(3, 3)
        return Jq, Jv

    def _cost_matrix(self) -> np.ndarray:
        h, p = self.params.h, self.params
        Q = np.zeros((self.nv, self.nv))
        Mo = self.mass_matrix[np.ix_(self.idx_o, self.idx_o)]
        if len(self.idx_o):
            if p.mass_scale:
                Mo = Mo * (self.kp.min() * h * h) / np.diag(Mo).max() / p.mass_scale
            Q[np.ix_(self.idx_o, self.idx_o)] = Mo
        Q[self.idx_a, self.idx_a] = h * h * self.kp
        return Q

    def set_params(self, **kw) -> None:
        for k, val in kw.items():
            if not hasattr(self.params, k):
                raise AttributeError(k)
            setattr(self.params, k, val)
        self.Q = self._cost_matrix()

    # ---- contact geometry -----------------------------------------------------------------------
    def contacts(self, q: np.ndarray, like: ContactSet | None = None) -> ContactSet:
        """Contacts within margin at q. With ``like``, the tangent reference axes of matching keys are
        reused (so the frames of perturbed copies vary smoothly)."""
        m, d = self.model, self.data
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_collision(m, d)
        nc = d.ncon
        phi = np.empty(nc)
        normal = np.empty((nc, 3))
        pos = np.empty((nc, 3))
        Jc = np.zeros((nc, 3, self.nv))
        mu = np.empty(nc)
        keys = []
        count: dict[tuple[int, int], int] = {}
        for i in range(nc):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            k = count.get((g1, g2), 0)
            count[(g1, g2)] = k + 1
            keys.append((g1, g2, k))
            n = c.frame[:3].copy()
            phi[i], normal[i], pos[i], mu[i] = c.dist, n, c.pos, c.friction[0]
            b1, b2 = m.geom_bodyid[g1], m.geom_bodyid[g2]
            p1 = c.pos - 0.5 * c.dist * n
            p2 = c.pos + 0.5 * c.dist * n
            if b2 != 0:
                mujoco.mj_jac(m, d, self._jacp, None, p2, b2)
                Jc[i] += self._jacp
            if b1 != 0:
                mujoco.mj_jac(m, d, self._jacp, None, p1, b1)
                Jc[i] -= self._jacp
        if self.planar_axis is not None:
            ref = np.tile(self.planar_axis, (nc, 1))
        else:
            ref = np.eye(3)[np.argmin(np.abs(normal), axis=1)] if nc else np.zeros((0, 3))
            if like is not None:
                lk = {key: r for key, r in zip(like.keys, like.ref_axis)}
                for i, key in enumerate(keys):
                    if key in lk:
                        ref[i] = lk[key]
        tangent = _smooth_tangents(normal, ref) if nc else np.zeros((0, 2, 3))
        # generalised gravity on the object dofs (robot gravity is compensated)
        tau = np.zeros(self.nv)
        if len(self.idx_o):
            mujoco.mj_comVel(m, d)
            bias = np.zeros(self.nv)
            mujoco.mj_rne(m, d, 0, bias)
            tau[self.idx_o] = -bias[self.idx_o]
        return ContactSet(phi, normal, tangent, Jc, mu, keys, ref, pos, tau)

    def tau_h(self, q: np.ndarray, u: np.ndarray, tau_ext: np.ndarray) -> np.ndarray:
        h = self.params.h
        t = h * tau_ext.copy()
        t[self.idx_a] += h * self.kp * (np.asarray(u) - self.q_a(q))
        return t

    # ---- steps -----------------------------------------------------------------------------------
    def exact_step(self, q: np.ndarray, u: np.ndarray) -> StepResult:
        """The unsmoothed CQDC step, solved by Clarabel."""
        h = self.params.h
        cs = self.contacts(q)
        tau = self.tau_h(q, u, cs.tau_ext)
        J, e = cs.cone_jacobian(h)
        v, lam = solve_socp_clarabel(self.Q, tau, J, e, tol=self.params.clarabel_tol)
        force = lam / h
        force[:, 0] /= cs.mu
        return StepResult(q.copy(), np.array(u, float), self.integrate(q, v, h), v, lam, force, cs, tau)

    def linearised_contacts(self, q: np.ndarray, ref: ContactSet, q_ref: np.ndarray) -> ContactSet:
        """The contact geometry of ``ref`` (taken at q_ref) carried to q to first order: J_i and τ_ext
        fixed, φ_i(q) = φ_i(q_ref) + n̂ᵀJc·(q ⊖ q_ref). The model whose derivative is the "frozen" A."""
        dq = self.difference(q_ref, q)
        phi = ref.phi + ref.normal_jacobian() @ dq
        return ContactSet(
            phi, ref.normal, ref.tangent, ref.Jc, ref.mu, ref.keys, ref.ref_axis, ref.pos, ref.tau_ext
        )

    def smoothed_step(
        self,
        q: np.ndarray,
        u: np.ndarray,
        kappa: float | None = None,
        v0: np.ndarray | None = None,
        contacts: ContactSet | None = None,
    ) -> StepResult:
        """The log-barrier smoothed step f_κ(q, u), solved by damped Newton. ``contacts`` overrides
        the geometry MuJoCo would report at q (used for the frozen-geometry model)."""
        h = self.params.h
        kappa = float(self.params.kappa if kappa is None else kappa)
        cs = self.contacts(q) if contacts is None else contacts
        tau = self.tau_h(q, u, cs.tau_ext)
        J, e = cs.cone_jacobian(h)
        v, it, chol, Dw, psi = solve_barrier_newton(
            self.Q, tau, J, e, kappa, v0=v0, tol=self.params.newton_tol, max_iter=self.params.newton_max_iter
        )
        lam = psi / kappa
        force = lam / h
        force[:, 0] /= cs.mu
        return StepResult(
            q.copy(),
            np.array(u, float),
            self.integrate(q, v, h),
            v,
            lam,
            force,
            cs,
            tau,
            kappa,
            it,
            J,
            e,
            chol,
            Dw,
            psi,
        )

    def step(self, q, u, kappa=None):
        """Convenience: next configuration of the smoothed step."""
        return self.smoothed_step(q, u, kappa).q_next

    # ---- sensitivities --------------------------------------------------------------------------
    def _geometry_derivatives(self, step: StepResult):
        """Central differences of (J_i, e_i, τ_ext) along each tangent direction of q."""
        eps, h = self.params.geometry_eps, self.params.h
        cs = step.contacts
        nc, nv = cs.n, self.nv
        dJ = np.zeros((nv, nc, 3, nv))
        de = np.zeros((nv, nc, 3))
        dtau = np.zeros((nv, nv))
        index = {k: i for i, k in enumerate(cs.keys)}
        unmatched = set()
        for k in range(nv):
            dk = np.zeros(nv)
            dk[k] = eps
            sides = []
            for s in (1.0, -1.0):
                cp = self.contacts(self.integrate(step.q, s * dk), like=cs)
                Jp, ep = cp.cone_jacobian(h)
                Jm, em = np.zeros((nc, 3, nv)), np.zeros((nc, 3))
                found = np.zeros(nc, bool)
                for i, key in enumerate(cp.keys):
                    j = index.get(key)
                    if j is not None:
                        Jm[j], em[j], found[j] = Jp[i], ep[i], True
                sides.append((Jm, em, found, cp.tau_ext))
            (Jp, ep, fp, tp), (Jn, en, fn, tn) = sides
            both = fp & fn
            dJ[k, both] = (Jp[both] - Jn[both]) / (2 * eps)
            de[k, both] = (ep[both] - en[both]) / (2 * eps)
            unmatched.update(np.flatnonzero(~both).tolist())
            dtau[:, k] = h * (tp - tn) / (2 * eps)  # ∂τ_h/∂q from gravity
        return dJ, de, dtau, len(unmatched)

    def sensitivities(self, step: StepResult, geometry: str = "full") -> Sensitivities:
        """A, B, C, D of a smoothed step by the implicit function theorem (see the module docstring)."""
        if step.kappa is None:
            raise ValueError("sensitivities need a smoothed step (the exact step is not differentiable)")
        if geometry not in ("full", "frozen"):
            raise ValueError("geometry must be 'full' or 'frozen'")
        h, kappa, nv, nu = self.params.h, step.kappa, self.nv, self.nu
        J, Dw, psi, v = step.J, step.Dw, step.psi, step.v
        cs = step.contacts
        nc = cs.n
        # ∂G/∂u = −κ ∂τ_h/∂u;  ∂τ_h/∂u = h·Kp on the robot rows
        Gu = np.zeros((nv, nu))
        Gu[self.idx_a, np.arange(nu)] = -kappa * h * self.kp
        # ∂G/∂q: the stiffness term first (∂τ_h/∂q_a = −h·Kp)
        Gq = np.zeros((nv, nv))
        Gq[self.idx_a, self.idx_a] = kappa * h * self.kp
        n_unmatched = 0
        if geometry == "full":
            dJ, de, dtau, n_unmatched = self._geometry_derivatives(step)
            Gq -= kappa * dtau
            if nc:
                # dw_i/dq_k (explicit part) = ∂_k J_i v + ∂_k e_i
                dw_expl = np.einsum("kcjn,n->cjk", dJ, v) + np.transpose(de, (1, 2, 0))  # (nc,3,nv)
                Gq -= np.einsum("kcjn,cj->nk", dJ, psi)
                Gq += np.einsum("cjn,cjl,clk->nk", J, Dw, dw_expl)
        else:
            dw_expl = np.zeros((nc, 3, nv))
            if nc:
                dw_expl[:, 0, :] = cs.normal_jacobian() / (cs.mu[:, None] * h)
                Gq += np.einsum("cjn,cjl,clk->nk", J, Dw, dw_expl)
        rhs = np.hstack([Gq, Gu])
        dv = -sla.cho_solve(step.H_chol, rhs)
        dv_dq, dv_du = dv[:, :nv], dv[:, nv:]
        Jq, Jv = self.integrate_jacobians(step.q, v, h)
        A = Jq + Jv @ dv_dq
        B = Jv @ dv_du
        # duals: λ = ψ/κ, dλ = −(1/κ) D_w dw;  f = S λ with S = diag(1/(μh), 1/h, 1/h)
        if nc:
            dw_dq = np.einsum("cjn,nk->cjk", J, dv_dq) + dw_expl
            dw_du = np.einsum("cjn,nk->cjk", J, dv_du)
            S = np.ones((nc, 3)) / h
            S[:, 0] /= cs.mu
            C = -np.einsum("cj,cjl,clk->cjk", S, Dw, dw_dq) / kappa
            D = -np.einsum("cj,cjl,clk->cjk", S, Dw, dw_du) / kappa
        else:
            C, D = np.zeros((0, 3, nv)), np.zeros((0, 3, nu))
        return Sensitivities(A, B, C, D, geometry, n_unmatched, dv_dq, dv_du)


# ---- solvers ------------------------------------------------------------------------------------
def solve_socp_clarabel(
    Q: np.ndarray, tau: np.ndarray, J: np.ndarray, e: np.ndarray, margin: float = 0.0, tol: float = 1e-10
) -> tuple[np.ndarray, np.ndarray]:
    """min ½vᵀQv − τᵀv s.t. J_i v + e_i − margin·e₁ ∈ 𝒬³; returns (v, λ) with Qv − τ = Σ J_iᵀλ_i."""
    nv, nc = Q.shape[0], J.shape[0]
    P = sp.csc_matrix(np.triu(Q))
    A = sp.csc_matrix(-J.reshape(3 * nc, nv)) if nc else sp.csc_matrix((0, nv))
    b = e.copy()
    if nc:
        b[:, 0] -= margin
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = tol
    st.tol_feas = tol
    st.tol_ktratio = 1e-8
    cones = [clarabel.SecondOrderConeT(3)] * nc if nc else [clarabel.ZeroConeT(0)]
    solver = clarabel.DefaultSolver(P, -tau, A, b.reshape(-1), cones, st)
    sol = solver.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        raise RuntimeError(f"CQDC SOCP: Clarabel status {sol.status}")
    v = np.array(sol.x)
    lam = np.array(sol.z).reshape(nc, 3) if nc else np.zeros((0, 3))
    return v, lam


def _barrier_eval(J, e, v):
    w = np.einsum("cjn,n->cj", J, v) + e
    rho = np.hypot(w[:, 1], w[:, 2])
    d = (w[:, 0] - rho) * (w[:, 0] + rho)  # w0² − ‖w_1:2‖², without cancellation
    return w, d


def _feasible(w, d) -> bool:
    return bool(np.all(w[:, 0] > 0) and np.all(d > 0))


def cone_barrier_hessian(w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ψ = ∇log d, D_w = −∇²log d and a factor L with D_w = L Lᵀ, per cone (w: (nc, 3), interior).

    D_w's eigen-decomposition is explicit: with ρ = ‖w_1:2‖, ŵ = w_1:2/ρ, e± = (1, ∓ŵ)/√2 and the
    tangent e⊥ = (0, ŵ⊥), the eigenvalues are 2/(w0 − ρ)², 2/(w0 + ρ)² and 2/d. Building D_w from them
    (rather than 4w̄w̄ᵀ/d² − 2A/d, which cancels catastrophically near the cone's boundary) keeps it
    positive definite to working precision.
    """
    nc = len(w)
    w0 = w[:, 0]
    rho = np.hypot(w[:, 1], w[:, 2])
    d = (w0 - rho) * (w0 + rho)
    what = np.zeros((nc, 2))
    nz = rho > 0
    what[nz] = w[nz, 1:] / rho[nz, None]
    what[~nz] = (1.0, 0.0)
    s2 = np.sqrt(0.5)
    e1 = np.concatenate([np.full((nc, 1), s2), -s2 * what], axis=1)
    e2 = np.concatenate([np.full((nc, 1), s2), s2 * what], axis=1)
    e3 = np.concatenate([np.zeros((nc, 1)), -what[:, 1:2], what[:, 0:1]], axis=1)
    L = np.stack(
        [
            e1 * (np.sqrt(2.0) / (w0 - rho))[:, None],
            e2 * (np.sqrt(2.0) / (w0 + rho))[:, None],
            e3 * np.sqrt(2.0 / d)[:, None],
        ],
        axis=2,
    )  # (nc, 3, 3), columns √λ_k e_k
    Dw = np.einsum("cik,cjk->cij", L, L)
    psi = 2.0 * (w * _SIGN) / d[:, None]
    return psi, Dw, L


def _newton_system(Q, tau, J, kappa, v, w):
    psi, Dw, L = cone_barrier_hessian(w)
    g = kappa * (Q @ v - tau) - np.einsum("cjn,cj->n", J, psi)
    G = np.einsum("cjk,cjn->ckn", L, J).reshape(-1, Q.shape[0])  # D_w = LLᵀ ⇒ JᵀD_wJ = GᵀG
    # H = κQ + GᵀG = RᵀR from a QR factorisation of [√κ·chol(Q)ᵀ; G]: backward stable even when the
    # barrier curvature dwarfs κQ (a start on a touching contact), where forming H and calling
    # Cholesky can lose definiteness.
    R = sla.qr(np.vstack([np.sqrt(kappa) * sla.cholesky(Q), G]), mode="r")[0][: Q.shape[0]]
    return g, (R, False), psi, Dw


def _phase1_start(Q, tau, J, e, scale):
    """A strictly feasible point well inside the cones: the exact step with the cones shrunk by a margin."""
    for margin in (1e-2 * scale, 1e-4 * scale, 1e-7 * scale):
        try:
            v, _ = solve_socp_clarabel(Q, tau, J, e, margin=margin)
        except RuntimeError:
            continue
        if _feasible(*_barrier_eval(J, e, v)):
            return v
    return None


def _damped_newton(Q, tau, J, e, kappa, v, tol, max_iter):
    """Damped Newton from the strictly feasible v; (v, iterations, w) or None if it does not converge."""

    def objective(vv, d):
        return kappa * (0.5 * vv @ Q @ vv - tau @ vv) - np.sum(np.log(d))

    w, d = _barrier_eval(J, e, v)
    f = objective(v, d)
    for it in range(1, max_iter + 1):
        g, chol, _, _ = _newton_system(Q, tau, J, kappa, v, w)
        dv = -sla.cho_solve(chol, g)
        dec2 = -g @ dv
        t = 1.0
        for _ in range(60):
            vn = v + t * dv
            wn, dn = _barrier_eval(J, e, vn)
            if _feasible(wn, dn):
                fn = objective(vn, dn)
                if fn <= f + 0.4 * t * (g @ dv) or dec2 < 1e-8:
                    break
            t *= 0.5
        else:
            return None
        v, w, d, f = vn, wn, dn, fn
        if dec2 / 2 < tol:
            return v, it, w
    return None


def solve_barrier_newton(Q, tau, J, e, kappa, v0=None, tol=1e-11, max_iter=100):
    """Damped Newton on κ(½vᵀQv − τᵀv) − Σ log d_i. Returns (v, iterations, cho(H), D_w, ψ).

    Starts, in order: the warm start v0, zero, and the phase-1 point. A start strictly inside but
    close to a cone's boundary (a contact the plant left barely separated) is valid yet makes the
    damped phase crawl (measured: 100+ iterations from zero vs 10 from the phase-1 point), so a start
    that does not converge within max_iter hands over to the next one rather than failing the step."""
    nv, nc = Q.shape[0], J.shape[0]
    if nc == 0:
        v = np.linalg.solve(Q, tau)
        return v, 0, sla.cho_factor(kappa * Q), np.zeros((0, 3, 3)), np.zeros((0, 3))
    starts = [np.zeros(nv)] if v0 is None else [np.asarray(v0, float), np.zeros(nv)]
    scale = max(1.0, float(np.abs(e[:, 0]).max()))
    out, tried_phase1, iters = None, False, 0
    for s in starts + [None]:
        if s is None:
            tried_phase1 = True
            s = _phase1_start(Q, tau, J, e, scale)
            if s is None:
                break
        else:
            w, d = _barrier_eval(J, e, s)
            # strictly inside, and not within roundoff of the boundary (a start on a touching contact
            # would make the barrier's curvature ~1/slack² and Newton's first steps meaningless)
            if not (_feasible(w, d) and np.min(w[:, 0] - np.hypot(w[:, 1], w[:, 2])) > 1e-8 * scale):
                continue
        out = _damped_newton(Q, tau, J, e, kappa, np.array(s, float), tol, max_iter)
        if out is not None:
            break
        iters += max_iter
    if out is None:
        if tried_phase1 and iters == 0:
            raise RuntimeError("smoothed CQDC step: no strictly feasible point (unresolvable penetration)")
        raise RuntimeError(f"smoothed CQDC step: Newton did not converge in {max_iter} iterations")
    v, it, w = out
    # Hessian, ψ and D_w at the returned point (for the IFT)
    _, chol, psi, Dw = _newton_system(Q, tau, J, kappa, v, w)
    return v, iters + it, chol, Dw, psi
