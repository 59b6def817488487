"""Trust-region SOCPs over a horizon: ETR, CTR, R-CTR and their action-only forms.

Decision variables are deviations from a nominal trajectory (q̄_t, ū_t), t = 0..T (T inputs):
δq_t ∈ ℝ^nv (tangent at q̄_t, δq_0 = 0: the start is measured) and δu_t ∈ ℝ^nu. Per time step

    dynamics   δq_{t+1} = A_t δq_t + B_t δu_t + r_t          r_t = f_κ(q̄_t, ū_t) ⊖ q̄_{t+1}
    forces     λ̂_t,i = λ̄_t,i + C_t,i δq_t + D_t,i δu_t       (λ̃ = (μ f_n, f_t1, f_t2) per contact)

and the trust region S_t, one of

    ETR     ‖diag(s_q, s_u)[δq_t; δu_t]‖ ≤ r                      (the ellipsoid, Σ^{-1/2} = diag(s)/r)
    R-CTR   ETR ∩ {λ̂_t,i ∈ 𝒬³ ∀i}                               (dual: the linearised force stays in
                                                                  the friction cone, ‖f̂_t‖ ≤ μ f̂_n)
    R-CTR+s ETR ∩ {‖λ̂_t,i,1:2‖ ≤ λ̂_t,i,0 + s_t,i, s ≥ 0}         (the Ring Review's slack form: the
                                                                  cone widened by a slack penalised
                                                                  by w_s·Σs; always feasible, the
                                                                  failure fallback)
    CTR     R-CTR ∩ {φ_t,i + n̂ᵀJc Δ̂_t ≥ μ‖T̂ᵀJc (Δ̂_t − δq_t)‖ ∀i} (primal: the linearised next state
                                                                  satisfies the unrelaxed cone
                                                                  J_i q̂₊ + c_i ∈ K_i, with
                                                                  Δ̂_t = q̂_{t+1} ⊖ q̄_t)

``action_only=True`` puts the ellipsoid on δu_t alone (δq_t is then bounded only through the
dynamics); with T = 1 (δq_0 = 0) the sets are the one-step action-only regions of the paper
(A-CTR, RA-CTR). The digest's §9 rows 1–4 list the paper's competing definitions; these are the
"Brief Review" ones (ETR on δz, CTR = ETR ∩ primal ∩ dual, R-CTR = CTR without the primal).

``max_command`` bounds the stiffness controller's stretch |u_t − q_a,t| ≤ c componentwise (the
reference iMPC's box |u_t − q_a,t| ≤ u_size·h); without it a plan may command jumps that the
nominal tolerates but that the trust region, centred on the nominal, does not see.

The cost is Σ_{t=1..T} ‖w_q∘(q_t ⊖ q_goal)‖² (w_q·√terminal at t = T) + Σ_t ‖w_du∘δu_t‖² +
‖w_eff∘(u_t − q_a,t)‖² (the spring stretch of the stiffness controller, i.e. the commanded force).

Every problem is built once per (kind, horizon, contact slots) and re-parameterised per solve: A, B,
r, C, D, λ̄, the nominal/goal offsets, the primal-cone data and the radius are cvxpy ``Parameter``s
of a DPP problem solved by Clarabel, so a solve does no re-canonicalisation. Contact slots beyond
those active at a time step are padded with an inert cone (λ̄ = (1, 0, 0), C = D = 0; φ = 1, J = 0).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

# OPTIMAL_INACCURATE is a status the callers handle (accepted like OPTIMAL; the trajopt's rollout check
# rejects a bad step), so cvxpy's per-solve warning about it is noise in long runs
warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)

KINDS = ("etr", "ctr", "rctr", "rctr_slack")


@dataclass
class SocpWeights:
    q: np.ndarray  # (nv,) running weight on q_t ⊖ q_goal
    terminal: float = 10.0  # multiplier of the squared weight at t = T
    du: float | np.ndarray = 1e-2  # proximal weight on δu_t
    effort: float | np.ndarray = 0.0  # weight on u_t − q_a,t


@dataclass
class LinearisedStep:
    """Everything a time step contributes to the SOCP, in the units the SOCP uses."""

    A: np.ndarray  # (nv, nv)
    B: np.ndarray  # (nv, nu)
    r: np.ndarray  # (nv,) dynamics residual of the nominal
    goal_offset: np.ndarray  # (nv,) q̄_{t+1} ⊖ q_goal
    effort_offset: np.ndarray  # (nu,) ū_t − q̄_a,t
    C: np.ndarray  # (nc, 3, nv) ∂λ̃/∂q
    D: np.ndarray  # (nc, 3, nu) ∂λ̃/∂u
    lam: np.ndarray  # (nc, 3) λ̃ at the nominal
    phi_next: np.ndarray  # (nc,) φ + n̂ᵀJc (q̄_{t+1} ⊖ q̄_t)
    Jn: np.ndarray  # (nc, nv) n̂ᵀJc
    Jt: np.ndarray  # (nc, 2, nv) μ T̂ᵀJc
    slide_next: np.ndarray  # (nc, 2) μ T̂ᵀJc (q̄_{t+1} ⊖ q̄_t)
    u_lo: np.ndarray | None = None  # (nu,) bounds on δu_t (already offset by ū_t)
    u_hi: np.ndarray | None = None


@dataclass
class SocpSolution:
    dq: np.ndarray  # (T+1, nv)
    du: np.ndarray  # (T, nu)
    value: float
    status: str
    wall_ms: float  # the whole prob.solve call (parameter map + Clarabel)
    solver_ms: float  # Clarabel's own solve time
    first: bool = False  # the first solve of this problem, which includes the one-off DPP compilation
    cpu_ms: float = float("nan")  # process CPU time of the solve call (robust to a loaded machine)


class TrustRegionSocp:
    """One trust-region trajectory SOCP (see the module docstring), built once, solved many times."""

    def __init__(
        self,
        nv: int,
        nu: int,
        T: int,
        n_contacts: int,
        idx_a: np.ndarray,
        weights: SocpWeights,
        kind: str = "rctr",
        action_only: bool = False,
        tr_scale_q: np.ndarray | float = 1.0,
        tr_scale_u: np.ndarray | float = 1.0,
        radius: float = 0.05,
        u_bounds: bool = False,
        max_command: float | None = None,
        slack_weight: float = 1e3,
    ):
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}")
        self.nv, self.nu, self.T, self.nc = nv, nu, T, n_contacts
        self.kind, self.action_only = kind, action_only
        idx_a = np.asarray(idx_a)
        nc = n_contacts
        self.dq = cp.Variable((T + 1, nv), name="dq")
        self.du = cp.Variable((T, nu), name="du")
        self.slack = cp.Variable((T, nc), nonneg=True, name="slack") if kind == "rctr_slack" and nc else None
        self.radius = cp.Parameter(nonneg=True, value=radius, name="radius")
        self.max_command = cp.Parameter(nonneg=True, value=max_command or 0.0, name="max_command")
        P = self.params = {}

        def par(name, shape, value=0.0):
            p = cp.Parameter(shape, name=name)
            p.value = np.full(shape, value)
            P[name] = p
            return p

        sq = np.broadcast_to(np.asarray(tr_scale_q, float), (nv,))
        su = np.broadcast_to(np.asarray(tr_scale_u, float), (nu,))
        wq = np.broadcast_to(np.asarray(weights.q, float), (nv,))
        wdu = np.broadcast_to(np.asarray(weights.du, float), (nu,))
        weff = np.broadcast_to(np.asarray(weights.effort, float), (nu,))
        cons = [self.dq[0] == 0]
        cost = 0
        for t in range(T):
            dq_t, dq_n, du_t = self.dq[t], self.dq[t + 1], self.du[t]
            A, B, r = par(f"A{t}", (nv, nv)), par(f"B{t}", (nv, nu)), par(f"r{t}", (nv,))
            cons.append(dq_n == A @ dq_t + B @ du_t + r)
            e = par(f"e{t + 1}", (nv,))
            w = wq * (np.sqrt(weights.terminal) if t == T - 1 else 1.0)
            cost += cp.sum_squares(cp.multiply(w, dq_n + e))
            if np.any(wdu):
                cost += cp.sum_squares(cp.multiply(wdu, du_t))
            if np.any(weff) or max_command is not None:
                a = par(f"a{t}", (nu,))
                stretch = du_t - dq_t[idx_a] + a  # u_t − q_a,t
                if np.any(weff):
                    cost += cp.sum_squares(cp.multiply(weff, stretch))
                if max_command is not None:
                    cons.append(cp.abs(stretch) <= self.max_command)
            if action_only:
                cons.append(cp.norm(cp.multiply(su, du_t)) <= self.radius)
            else:
                cons.append(cp.norm(cp.hstack([cp.multiply(sq, dq_t), cp.multiply(su, du_t)])) <= self.radius)
            if u_bounds:
                cons += [du_t >= par(f"ulo{t}", (nu,), -1e3), du_t <= par(f"uhi{t}", (nu,), 1e3)]
            if kind in ("ctr", "rctr", "rctr_slack") and nc:
                C, D = par(f"C{t}", (3 * nc, nv)), par(f"D{t}", (3 * nc, nu))
                lam0 = par(f"l{t}", (3 * nc,))
                lam0.value[:nc] = 1.0
                lam = C @ dq_t + D @ du_t + lam0
                normal = lam[:nc] if self.slack is None else lam[:nc] + self.slack[t]
                cons.append(cp.SOC(normal, cp.vstack([lam[nc : 2 * nc], lam[2 * nc :]]), axis=0))
                if self.slack is not None:
                    cost += slack_weight * cp.sum(self.slack[t])
            if kind == "ctr" and nc:
                g, Jn = par(f"g{t}", (nc,), 1.0), par(f"Jn{t}", (nc, nv))
                Jt, s = par(f"Jt{t}", (2 * nc, nv)), par(f"s{t}", (2 * nc,))
                tang = Jt @ (dq_n - dq_t) + s
                cons.append(cp.SOC(g + Jn @ dq_n, cp.vstack([tang[:nc], tang[nc:]]), axis=0))
        self.problem = cp.Problem(cp.Minimize(cost), cons)
        assert self.problem.is_dpp()
        self.n_solves = 0

    def set_step(self, t: int, s: LinearisedStep) -> None:
        """Load time step t's linearisation (contact arrays may have fewer than n_contacts rows)."""
        P, nc = self.params, self.nc
        P[f"A{t}"].value = s.A
        P[f"B{t}"].value = s.B
        P[f"r{t}"].value = s.r
        P[f"e{t + 1}"].value = s.goal_offset
        if f"a{t}" in P:
            P[f"a{t}"].value = s.effort_offset
        if f"ulo{t}" in P:
            P[f"ulo{t}"].value = s.u_lo if s.u_lo is not None else np.full(self.nu, -1e3)
            P[f"uhi{t}"].value = s.u_hi if s.u_hi is not None else np.full(self.nu, 1e3)
        m = min(len(s.lam), nc)
        if f"C{t}" in P:
            C = np.zeros((3 * nc, self.nv))
            D = np.zeros((3 * nc, self.nu))
            lam = np.zeros(3 * nc)
            lam[:nc] = 1.0
            for j in range(3):
                C[j * nc : j * nc + m] = s.C[:m, j]
                D[j * nc : j * nc + m] = s.D[:m, j]
                lam[j * nc : j * nc + m] = s.lam[:m, j]
            P[f"C{t}"].value, P[f"D{t}"].value, P[f"l{t}"].value = C, D, lam
        if f"g{t}" in P:
            g = np.ones(nc)
            Jn = np.zeros((nc, self.nv))
            Jt = np.zeros((2 * nc, self.nv))
            sl = np.zeros(2 * nc)
            g[:m], Jn[:m] = s.phi_next[:m], s.Jn[:m]
            for j in range(2):
                Jt[j * nc : j * nc + m] = s.Jt[:m, j]
                sl[j * nc : j * nc + m] = s.slide_next[:m, j]
            P[f"g{t}"].value, P[f"Jn{t}"].value, P[f"Jt{t}"].value, P[f"s{t}"].value = g, Jn, Jt, sl

    def solve(self, radius: float | None = None) -> SocpSolution:
        if radius is not None:
            self.radius.value = radius
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            self.problem.solve(solver=cp.CLARABEL)
            status = self.problem.status
        except cp.error.SolverError as exc:  # numerical failure: report, the caller falls back
            status = f"solver_error: {exc}"
        wall = (time.perf_counter() - t0) * 1e3
        cpu = (time.process_time() - c0) * 1e3
        first = self.n_solves == 0
        self.n_solves += 1
        ok = status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
        stats = self.problem.solver_stats
        solver_ms = (
            1e3 * stats.solve_time if (ok and stats is not None and stats.solve_time) else float("nan")
        )
        if not ok:
            return SocpSolution(
                np.zeros((self.T + 1, self.nv)),
                np.zeros((self.T, self.nu)),
                np.inf,
                status,
                wall,
                solver_ms,
                first,
                cpu,
            )
        return SocpSolution(
            self.dq.value.copy(),
            self.du.value.copy(),
            float(self.problem.value),
            status,
            wall,
            solver_ms,
            first,
            cpu,
        )
