"""Trust-region SOCPs (ETR, CTR, R-CTR, action-only): constraints hold, problems are built once and
re-parameterised, and the contact trust region refuses the non-physical "pull" that the ellipsoid allows."""

import time

import cvxpy as cp
import numpy as np
import pytest

from dexray.assets.ctr_systems import BIMANUAL_Q0, iiwa_bimanual, planar_pushing
from dexray.planners.ctr import CqdcParams
from dexray.planners.ctr.socp import SocpWeights, TrustRegionSocp
from dexray.planners.ctr.trajopt import CtrTrajOpt, linearised_step

W_PUSH = SocpWeights(q=[10.0, 10.0, 0.0, 0.0, 0.0], terminal=10.0, du=0.1)


def _pushing_nominal(T=5, kappa=1000.0):
    s = planar_pushing(CqdcParams(h=0.1, kappa=kappa))
    q0 = np.array([0.0, 0.0, 0.0, -0.155, 0.0])
    U = s.q_a(q0) + np.outer(np.arange(1, T + 1), [0.01, 0.0])  # creep forward
    return s, q0, U


@pytest.mark.parametrize("kind", ["etr", "rctr", "ctr"])
@pytest.mark.parametrize("action_only", [False, True])
def test_solution_satisfies_its_trust_region(kind, action_only):
    s, q0, U = _pushing_nominal()
    goal = np.array([0.2, 0.05, 0, 0, 0])
    to = CtrTrajOpt(s, T=5, weights=W_PUSH, kind=kind, radius=0.02, action_only=action_only, n_contacts=2)
    roll = to.linearise(to.rollout(q0, U))
    to._load(to.socp, roll, goal)
    sol = to.socp.solve(0.02)
    assert sol.status == cp.OPTIMAL
    assert np.allclose(sol.dq[0], 0)
    steps = [linearised_step(s, roll.steps[t], roll.sens[t], roll.qs[t + 1], goal, 2) for t in range(5)]
    for t, ls in enumerate(steps):
        dq, du, dn = sol.dq[t], sol.du[t], sol.dq[t + 1]
        z = du if action_only else np.concatenate([dq, du])
        assert np.linalg.norm(z) <= 0.02 + 1e-6
        np.testing.assert_allclose(dn, ls.A @ dq + ls.B @ du + ls.r, atol=1e-7)
        lam = ls.lam + ls.C @ dq + ls.D @ du
        if kind in ("rctr", "ctr"):
            assert np.all(np.hypot(lam[:, 1], lam[:, 2]) <= lam[:, 0] + 1e-6)  # dual: friction cone
        if kind == "ctr":
            gap = ls.phi_next + ls.Jn @ dn
            slide = ls.Jt @ (dn - dq) + ls.slide_next
            assert np.all(np.linalg.norm(slide, axis=1) <= gap + 1e-6)  # primal: Anitescu cone
    # the nominal (δ = 0) is feasible, so the optimum is no worse than it
    e = np.array([ls.goal_offset for ls in steps])
    w = np.asarray(W_PUSH.q)
    zero_cost = sum(np.sum((w * e[t]) ** 2) * (W_PUSH.terminal if t == 4 else 1.0) for t in range(5))
    assert sol.value <= zero_cost + 1e-9


def test_contact_trust_region_refuses_to_pull():
    """The blog's sphere-and-box example: a goal behind the box asks the pusher to pull it. The ellipsoid
    takes the linear model at its word (the box follows the retreating sphere, λ̂_n < 0); R-CTR keeps
    λ̂_n ≥ 0 and so predicts what the exact step does: the box stays."""
    s = planar_pushing(CqdcParams(h=0.1, kappa=1000.0))
    q = np.array([0.0, 0.0, 0.0, -0.155, 0.0])  # 5 mm gap
    u = s.q_a(q) + np.array([0.01, 0.0])
    st = s.smoothed_step(q, u)
    se = s.sensitivities(st)
    goal = np.array([-0.1, 0.0, 0.0, 0.0, 0.0])
    pred = {}
    for kind in ("etr", "rctr"):
        p = TrustRegionSocp(
            s.nv, s.nu, 1, 1, s.idx_a, SocpWeights(q=[1, 1, 0, 0, 0], du=0.0), kind=kind, radius=0.03
        )
        ls = linearised_step(s, st, se, st.q_next, goal, 1)
        p.set_step(0, ls)
        sol = p.solve()
        lam_n = (ls.lam + ls.C @ sol.dq[0] + ls.D @ sol.du[0])[0, 0]
        pred[kind] = (st.q_next + sol.dq[1])[0], lam_n, s.exact_step(q, u + sol.du[0]).q_next[0]
    (etr_x, etr_lam, etr_true), (rctr_x, rctr_lam, rctr_true) = pred["etr"], pred["rctr"]
    assert etr_lam < -0.01 and etr_x < q[0] - 2e-3  # ETR predicts pulling the box 2+ mm towards the sphere
    assert rctr_lam >= -1e-7 and rctr_x > q[0] - 1e-5  # R-CTR: no pulling
    assert etr_true > q[0] - 1e-9 and rctr_true > q[0] - 1e-9  # the exact step: nothing can pull


def test_problem_is_built_once_and_reparameterised():
    """A second solve with new parameters reuses the canonicalisation (DPP) and agrees with a fresh build."""
    s = iiwa_bimanual(CqdcParams(h=0.05, kappa=1000.0))
    T, nc = 8, 12
    w = SocpWeights(q=[10, 10, 1, 0, 0, 0, 0, 0, 0], du=0.1)
    to = CtrTrajOpt(s, T=T, weights=w, kind="ctr", radius=0.05, n_contacts=nc)
    q0 = BIMANUAL_Q0.copy()
    U = np.tile(s.q_a(q0), (T, 1)) + np.array([-0.02, -0.02, -0.02, 0.02, 0.02, 0.02])
    goal = q0.copy()
    goal[2] = 0.3
    roll = to.linearise(to.rollout(q0, U))
    to._load(to.socp, roll, goal)
    t0 = time.perf_counter()
    first = to.socp.solve()
    first_ms = (time.perf_counter() - t0) * 1e3
    times, cpu = [], []
    for k in range(5):
        U2 = U + 0.005 * (k + 1)
        roll2 = to.linearise(to.rollout(q0, U2))
        to._load(to.socp, roll2, goal)
        sol = to.socp.solve()
        times.append(sol.wall_ms)
        cpu.append(sol.cpu_ms)
        assert sol.status == cp.OPTIMAL and not sol.first
    # a fresh problem with the same (last) data gives the same solution
    fresh = CtrTrajOpt(s, T=T, weights=w, kind="ctr", radius=0.05, n_contacts=nc)
    fresh._load(fresh.socp, roll2, goal)
    ref = fresh.socp.solve()
    np.testing.assert_allclose(sol.du, ref.du, atol=1e-5)
    assert first.status == cp.OPTIMAL and first.first
    assert np.median(times) < first_ms / 3  # no re-canonicalisation
    assert np.median(cpu) < 60.0  # CPU time: robust to a loaded CI machine (measured ≈ 15–20 ms)
