"""CtrTrajOpt (iterated trust-region SOCPs around a nominal trajectory) and CTR-MPC.

``CtrTrajOpt.solve`` is Algorithm 1 with the affine linearisation (digest §9 row 8, the consistent
reading): each iteration rolls the smoothed dynamics f_κ out from the measured q_0 under the nominal
inputs ū, linearises every step (A, B from the primal and C, D from the dual sensitivities), solves
one trust-region SOCP for (δq, δu), and sets ū ← ū + δu. Because the nominal is always a rollout
of f_κ, δ = 0 is feasible for every kind of trust region. A step that does not lower the true
(rolled-out) cost is rejected and the radius halved; an infeasible or failed SOCP falls back to the
looser trust regions at the same radius (CTR → R-CTR → R-CTR with slack, which is always
feasible; ETR only after a numerical failure of that), then to a halved radius (logged in
``TrajOptResult.fallbacks``).

``CtrMpc`` is Algorithm 2 with "apply the first input, then replan" (digest §9 row 9, the Brief
reading): at every control step it warm-starts CtrTrajOpt with the previous plan shifted by one,
applies u_0 to the plant (by default the exact, unsmoothed CQDC step) and replans from the
measured state.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dexray.planners.ctr.cqdc import CqdcSystem, Sensitivities, StepResult
from dexray.planners.ctr.socp import LinearisedStep, SocpWeights, TrustRegionSocp

log = logging.getLogger(__name__)

# an infeasible or failed SOCP tries these, in order, at the same radius (then the radius is halved)
_FALLBACK = {"ctr": ("rctr", "rctr_slack"), "rctr": ("rctr_slack",), "rctr_slack": ("etr",), "etr": ()}


@dataclass
class Rollout:
    qs: np.ndarray  # (T+1, nq)
    U: np.ndarray  # (T, nu)
    steps: list[StepResult]
    sens: list[Sensitivities] | None = None


@dataclass
class TrajOptResult:
    U: np.ndarray
    qs: np.ndarray
    cost: float
    costs: list[float]
    radius: float
    socp_wall_ms: list[float] = field(default_factory=list)  # per solve, first (compiling) solves excluded
    socp_solver_ms: list[float] = field(default_factory=list)
    socp_cpu_ms: list[float] = field(default_factory=list)
    compile_ms: list[float] = field(default_factory=list)  # first solves of each problem (DPP compilation)
    linearise_ms: list[float] = field(default_factory=list)
    accepted: int = 0
    fallbacks: list[str] = field(default_factory=list)

    def record(self, sol) -> None:
        if sol.first:
            self.compile_ms.append(sol.wall_ms)
        else:
            self.socp_wall_ms.append(sol.wall_ms)
            self.socp_solver_ms.append(sol.solver_ms)
            self.socp_cpu_ms.append(sol.cpu_ms)


def linearised_step(
    system: CqdcSystem,
    step: StepResult,
    sens: Sensitivities,
    q_next_nominal: np.ndarray,
    goal: np.ndarray,
    n_contacts: int,
    u_lo: np.ndarray | None = None,
    u_hi: np.ndarray | None = None,
) -> LinearisedStep:
    """The SOCP data of one step: the n_contacts nearest contacts, forces as λ̃ = (μ f_n, f_t)."""
    cs = step.contacts
    order = np.argsort(cs.phi, kind="stable")[:n_contacts]
    mu = cs.mu[order]
    scale = np.stack([mu, np.ones_like(mu), np.ones_like(mu)], axis=1)  # (m, 3)
    lam = step.force[order] * scale
    C = sens.C[order] * scale[:, :, None]
    D = sens.D[order] * scale[:, :, None]
    delta = system.difference(step.q, q_next_nominal)  # q̄_{t+1} ⊖ q̄_t
    Jn = cs.normal_jacobian()[order]
    Jt = cs.tangent_jacobian()[order] * mu[:, None, None]
    return LinearisedStep(
        A=sens.A,
        B=sens.B,
        r=system.difference(q_next_nominal, step.q_next),
        goal_offset=-system.difference(q_next_nominal, goal),
        effort_offset=step.u - system.q_a(step.q),
        C=C,
        D=D,
        lam=lam,
        phi_next=cs.phi[order] + Jn @ delta,
        Jn=Jn,
        Jt=Jt,
        slide_next=Jt @ delta,
        u_lo=None if u_lo is None else u_lo - step.u,
        u_hi=None if u_hi is None else u_hi - step.u,
    )


class CtrTrajOpt:
    """Iterated trust-region SOCPs (kind ∈ {"etr", "ctr", "rctr"}) around a nominal trajectory."""

    def __init__(
        self,
        system: CqdcSystem,
        T: int,
        weights: SocpWeights,
        kind: str = "rctr",
        radius: float = 0.05,
        n_iter: int = 5,
        n_contacts: int | None = None,
        geometry: str = "full",
        action_only: bool = False,
        tr_scale_q: np.ndarray | float = 1.0,
        tr_scale_u: np.ndarray | float = 1.0,
        u_bounds: tuple[np.ndarray, np.ndarray] | None = None,
        kappa: float | None = None,
        min_radius_frac: float = 1.0 / 16,
        max_command: float | None = None,
    ):
        self.system, self.T, self.weights, self.kind = system, T, weights, kind
        self.radius, self.n_iter, self.geometry, self.kappa = radius, n_iter, geometry, kappa
        self.n_contacts = n_contacts if n_contacts is not None else max(1, system.model.npair)
        self.u_bounds = u_bounds
        self.min_radius = radius * min_radius_frac
        self._socp_args = dict(
            nv=system.nv,
            nu=system.nu,
            T=T,
            n_contacts=self.n_contacts,
            idx_a=system.idx_a,
            weights=weights,
            action_only=action_only,
            tr_scale_q=tr_scale_q,
            tr_scale_u=tr_scale_u,
            radius=radius,
            u_bounds=u_bounds is not None,
            max_command=max_command,
        )
        self._socps: dict[str, TrustRegionSocp] = {}
        self.socp = self._get_socp(kind)

    def _get_socp(self, kind: str) -> TrustRegionSocp:
        if kind not in self._socps:
            self._socps[kind] = TrustRegionSocp(kind=kind, **self._socp_args)
        return self._socps[kind]

    # ---- model evaluation ---------------------------------------------------------------------
    def rollout(self, q0: np.ndarray, U: np.ndarray) -> Rollout:
        qs = [np.array(q0, float)]
        steps = []
        v = None
        for u in U:
            st = self.system.smoothed_step(qs[-1], u, self.kappa, v0=v)
            v = st.v
            steps.append(st)
            qs.append(st.q_next)
        return Rollout(np.array(qs), np.array(U, float), steps)

    def linearise(self, roll: Rollout) -> Rollout:
        roll.sens = [self.system.sensitivities(st, self.geometry) for st in roll.steps]
        return roll

    def cost(self, qs: np.ndarray, U: np.ndarray, goal: np.ndarray) -> float:
        w = np.asarray(self.weights.q, float)
        weff = np.broadcast_to(np.asarray(self.weights.effort, float), (self.system.nu,))
        c = 0.0
        for t in range(1, len(qs)):
            e = w * self.system.difference(goal, qs[t])
            c += (self.weights.terminal if t == len(qs) - 1 else 1.0) * float(e @ e)
        for t in range(len(U)):
            a = weff * (U[t] - self.system.q_a(qs[t]))
            c += float(a @ a)
        return c

    def _load(self, socp: TrustRegionSocp, roll: Rollout, goal: np.ndarray) -> None:
        lo, hi = self.u_bounds if self.u_bounds is not None else (None, None)
        for t in range(self.T):
            socp.set_step(
                t,
                linearised_step(
                    self.system, roll.steps[t], roll.sens[t], roll.qs[t + 1], goal, self.n_contacts, lo, hi
                ),
            )

    # ---- Algorithm 1 ------------------------------------------------------------------------------
    def solve(
        self, q0: np.ndarray, U0: np.ndarray, goal: np.ndarray, n_iter: int | None = None
    ) -> TrajOptResult:
        U = np.array(U0, float)
        if self.u_bounds is not None:
            U = np.clip(U, *self.u_bounds)
        t0 = time.perf_counter()
        roll = self.linearise(self.rollout(q0, U))
        lin_ms = [(time.perf_counter() - t0) * 1e3]
        cost = self.cost(roll.qs, U, goal)
        res = TrajOptResult(U, roll.qs, cost, [cost], self.radius, linearise_ms=lin_ms)
        radius = self.radius
        loaded = None
        kind = self.kind
        for _ in range(self.n_iter if n_iter is None else n_iter):
            socp = self._get_socp(kind)
            if loaded is not socp:
                self._load(socp, roll, goal)
                loaded = socp
            sol = socp.solve(radius)
            res.record(sol)
            if not np.isfinite(sol.value):
                # an infeasible or failed solve: log it, try the looser trust regions at this
                # radius (CTR → R-CTR → R-CTR+slack), and failing those halve the radius
                res.fallbacks.append(f"{kind} r={radius:.4g}: {sol.status}")
                log.info("CTR SOCP %s at r=%.4g: %s; falling back", kind, radius, sol.status)
                for fb in _FALLBACK[kind]:
                    socp = self._get_socp(fb)
                    self._load(socp, roll, goal)
                    loaded = socp
                    sol = socp.solve(radius)
                    res.record(sol)
                    if np.isfinite(sol.value):
                        break
                    res.fallbacks.append(f"{fb} r={radius:.4g}: {sol.status}")
                if not np.isfinite(sol.value):
                    radius /= 2
                    if radius < self.min_radius:
                        break
                    continue
            U_new = U + sol.du
            if self.u_bounds is not None:
                U_new = np.clip(U_new, *self.u_bounds)
            try:
                new = self.rollout(q0, U_new)
                cost_new = self.cost(new.qs, U_new, goal)
            except RuntimeError as exc:  # a step without a strictly feasible point: reject the update
                res.fallbacks.append(f"rollout: {exc}")
                cost_new = np.inf
            if cost_new < cost:
                t1 = time.perf_counter()
                roll, U, cost = self.linearise(new), U_new, cost_new
                res.linearise_ms.append((time.perf_counter() - t1) * 1e3)
                res.accepted += 1
                loaded = None
            else:
                radius /= 2
                if radius < self.min_radius:
                    break
            res.costs.append(cost)
        res.U, res.qs, res.cost, res.radius = U, roll.qs, cost, radius
        return res


@dataclass
class MpcResult:
    qs: np.ndarray  # (n+1, nq) plant states
    us: np.ndarray  # (n, nu) applied inputs
    socp_wall_ms: np.ndarray  # every SOCP solve but the first (compiling) one of each problem
    socp_solver_ms: np.ndarray
    step_ms: np.ndarray  # wall time of each MPC iteration (trajopt incl. rollouts and sensitivities;
    # the first iteration includes the SOCP compilation)
    plans: list[np.ndarray] = field(default_factory=list)
    fallbacks: list[str] = field(default_factory=list)
    n_initial_guess: int = 0  # control steps whose plan was reset by the contact-free heuristic
    compile_ms: list[float] = field(default_factory=list)
    socp_cpu_ms: list[float] = field(default_factory=list)


InitialGuess = Callable[[np.ndarray, np.ndarray, int], np.ndarray]


def pushing_initial_guess(
    system: CqdcSystem, box_half: float, pusher_radius: float, step: float = 0.03, standoff: float = 0.01
) -> InitialGuess:
    """Planar-pushing heuristic for contact-free starts (digest §9 row 10, both readings): a
    straight-line input sequence from the pusher to the point behind the box on the goal line,
    ``standoff`` short of the face, at most ``step`` per control step, then holding there."""

    def guess(q: np.ndarray, goal: np.ndarray, T: int) -> np.ndarray:
        box, pusher = q[:2], system.q_a(q)
        d = goal[:2] - box
        d = d / max(np.linalg.norm(d), 1e-9)
        target = box - d * (box_half + pusher_radius + standoff)
        path = target - pusher
        n = np.linalg.norm(path)
        k = np.minimum(np.arange(1, T + 1) * step, n) / max(n, 1e-9)
        return pusher + k[:, None] * path

    return guess


class CtrMpc:
    """Receding-horizon CtrTrajOpt on a plant (default: the exact CQDC step of the same system).

    ``initial_guess(q, goal, T) -> U`` is used whenever the measured state has no contact within the
    margins (the smoothed model then has no gradient towards the object): the plan is replaced by
    the heuristic's before CtrTrajOpt runs, as Algorithm 3 re-applies it at every replan."""

    def __init__(
        self,
        trajopt: CtrTrajOpt,
        plant: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
        iters_per_step: int = 2,
        initial_guess: InitialGuess | None = None,
    ):
        self.trajopt = trajopt
        self.plant = plant or (lambda q, u: trajopt.system.exact_step(q, u).q_next)
        self.iters_per_step = iters_per_step
        self.initial_guess = initial_guess

    def run(
        self,
        q0: np.ndarray,
        goal: np.ndarray,
        n_steps: int,
        U0: np.ndarray | None = None,
        done: Callable[[np.ndarray], bool] | None = None,
        keep_plans: bool = False,
    ) -> MpcResult:
        sys_ = self.trajopt.system
        q = np.array(q0, float)
        U = np.tile(sys_.q_a(q), (self.trajopt.T, 1)) if U0 is None else np.array(U0, float)
        qs, us, wall, solver, step_ms, plans, fbs, compile_ms, cpu = (
            [q.copy()],
            [],
            [],
            [],
            [],
            [],
            [],
            [],
            [],
        )
        n_guess = 0
        for _ in range(n_steps):
            t0 = time.perf_counter()
            if self.initial_guess is not None and sys_.contacts(q).n == 0:
                U = self.initial_guess(q, goal, self.trajopt.T)
                n_guess += 1
            res = self.trajopt.solve(q, U, goal, n_iter=self.iters_per_step)
            step_ms.append((time.perf_counter() - t0) * 1e3)
            wall += res.socp_wall_ms
            solver += res.socp_solver_ms
            compile_ms += res.compile_ms
            cpu += res.socp_cpu_ms
            fbs += res.fallbacks
            if keep_plans:
                plans.append(res.qs)
            u = res.U[0]
            q = self.plant(q, u)
            qs.append(q.copy())
            us.append(u.copy())
            U = np.vstack([res.U[1:], res.U[-1:]])
            if done is not None and done(q):
                break
        return MpcResult(
            np.array(qs),
            np.array(us),
            np.array(wall),
            np.array(solver),
            np.array(step_ms),
            plans,
            fbs,
            n_guess,
            compile_ms,
            cpu,
        )
