"""The CQDC contact step: geometry from MuJoCo, the exact (Clarabel) and smoothed (Newton) steps, and the
implicit-function-theorem sensitivities A, B, C, D against finite differences.

Tolerances. The IFT result is exact up to the Newton solve (run to machine precision) and, for
``geometry="full"``, the central-difference geometry derivatives (ε_g = 1e-6, error O(ε_g²)). The
reference is a central difference of the whole step with ε = 1e-6, whose error is O(ε²) truncation
plus O(u/ε) ≈ 1e-10 roundoff amplified by the conditioning of the barrier problem; measured errors
are 1e-11–1e-9 (planar) and ≤ 2e-7 (Allegro, κ = 1000: box–box contacts, a stiffer barrier).
The bound, 1e-6 relative (Frobenius) for the planar systems and 1e-5 for the Allegro, leaves 10–1000×
margin; a missing term of the derivative shows up at O(1e-1–1) (see the frozen-geometry test).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexray.assets.ctr_systems import (
    BIMANUAL_Q0,
    allegro_hand,
    allegro_q0,
    iiwa_bimanual,
    planar_pushing,
)
from dexray.planners.ctr import CqdcParams
from dexray.planners.ctr.check import fd_sensitivities, relative_errors
from dexray.planners.ctr.cqdc import cone_barrier_hessian, solve_barrier_newton

# ---- configurations --------------------------------------------------------------------------------
# planar pushing q = (box x, y, yaw, pusher x, y), u = pusher command
PUSH_CASES = {
    "sticking": (np.array([0.0, 0.0, 0.1, -0.2, 0.03]), np.array([-0.1, 0.04])),
    "sliding": (np.array([0.0, 0.0, 0.0, -0.152, 0.0]), np.array([-0.12, 0.12])),
    "separated": (np.array([0.0, 0.0, 0.0, -0.3, 0.02]), np.array([-0.28, 0.02])),
    "corner": (np.array([0.0, 0.0, 0.3, -0.17, -0.14]), np.array([-0.1, -0.1])),
}


def _allegro_case():
    s = allegro_hand(CqdcParams(h=0.1, kappa=1000.0))
    q = allegro_q0(s)
    x, y, z, w = Rotation.from_rotvec([0.05, -0.03, 0.1]).as_quat()
    a = s.model.jnt_qposadr[-1]
    q[a : a + 7] = [0.002, -0.001, 0.034, w, x, y, z]
    u = s.q_a(q) + np.random.default_rng(1).normal(0.0, 0.05, s.nu)
    return s, q, u


def _bimanual_case():
    s = iiwa_bimanual(CqdcParams(h=0.05, kappa=1000.0))
    u = s.q_a(BIMANUAL_Q0) + np.array([-0.05, -0.05, -0.05, 0.05, 0.05, 0.05])
    return s, BIMANUAL_Q0.copy(), u


# ---- contact geometry --------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["push", "bimanual", "allegro"])
def test_signed_distance_gradient_is_normal_jacobian(which):
    """∂φ_i/∂q (central differences of MuJoCo's dist) equals n̂ᵀJc built from mj_jac at the witness points."""
    if which == "push":
        s, q = planar_pushing(), PUSH_CASES["corner"][0]
    elif which == "bimanual":
        s, q, _ = _bimanual_case()
    else:
        s, q, _ = _allegro_case()
    cs = s.contacts(q)
    assert cs.n > 0
    eps = 1e-7
    G = np.zeros((cs.n, s.nv))
    for k in range(s.nv):
        d = np.zeros(s.nv)
        d[k] = eps
        p, m = s.contacts(s.integrate(q, d), like=cs), s.contacts(s.integrate(q, -d), like=cs)
        assert p.keys == cs.keys == m.keys
        G[:, k] = (p.phi - m.phi) / (2 * eps)
    # box–box contacts (palm–cube) are corner points whose distance is smooth to ~1e-7
    np.testing.assert_allclose(G, cs.normal_jacobian(), atol=2e-6)


def test_near_contacts_are_reported_with_positive_distance():
    s = planar_pushing(margin=0.25)
    cs = s.contacts(PUSH_CASES["separated"][0])
    assert cs.n == 1 and abs(cs.phi[0] - 0.15) < 1e-9  # 0.3 − 0.1 − 0.05: a gap, within the 0.25 margin
    assert s.contacts(np.array([0.0, 0.0, 0.0, -0.5, 0.0])).n == 0  # beyond the margin


# ---- exact and smoothed steps ---------------------------------------------------------------------------
@pytest.mark.parametrize("case", list(PUSH_CASES))
def test_exact_step_satisfies_kkt(case):
    s = planar_pushing()
    q, u = PUSH_CASES[case]
    st = s.exact_step(q, u)
    J, e = st.contacts.cone_jacobian(s.params.h)
    w = np.einsum("cjn,n->cj", J, st.v) + e
    lam = st.lam
    # stationarity Qv − τ_h = Σ J_iᵀ λ_i
    np.testing.assert_allclose(s.Q @ st.v - st.tau_h, np.einsum("cjn,cj->n", J, lam), atol=1e-8)
    for wi, li in zip(w, lam):
        assert wi[0] >= np.hypot(wi[1], wi[2]) - 1e-8  # primal cone (Anitescu non-penetration)
        assert li[0] >= np.hypot(li[1], li[2]) - 1e-8  # dual cone (friction cone)
        assert abs(wi @ li) < 1e-7  # complementarity
    f = st.force
    assert np.all(np.hypot(f[:, 1], f[:, 2]) <= s.contacts(q).mu * f[:, 0] + 1e-7)


def test_exact_step_matches_cvxpy():
    cp = pytest.importorskip("cvxpy")
    s, q, u = _bimanual_case()
    st = s.exact_step(q, u)
    J, e = st.contacts.cone_jacobian(s.params.h)
    v = cp.Variable(s.nv)
    cons = [cp.SOC(J[i, 0] @ v + e[i, 0], J[i, 1:] @ v + e[i, 1:]) for i in range(len(J))]
    cp.Problem(cp.Minimize(0.5 * cp.quad_form(v, s.Q) - st.tau_h @ v), cons).solve(solver=cp.CLARABEL)
    np.testing.assert_allclose(st.v, v.value, atol=1e-6)


@pytest.mark.parametrize("case", ["sticking", "sliding", "corner"])
def test_smoothed_step_converges_to_exact_as_kappa_grows(case):
    """κ multiplies the cost: κ → ∞ recovers the exact step, with error O(1/κ)."""
    s = planar_pushing()
    q, u = PUSH_CASES[case]
    exact = s.exact_step(q, u)
    errs = [np.linalg.norm(s.smoothed_step(q, u, k).q_next - exact.q_next) for k in (1e2, 1e3, 1e4, 1e5, 1e6)]
    assert errs[-1] < 1e-4
    for a, b in zip(errs[1:], errs[2:]):  # each decade of κ cuts the error by ~10 once in the O(1/κ) regime
        assert b < 0.2 * a


def test_smoothed_step_optimality_and_duals():
    """Stationarity, strict interior, λ_iᵀw_i = 2/κ, and forces inside the friction cone."""
    s, q, u = _bimanual_case()
    for kappa in (10.0, 1000.0):
        st = s.smoothed_step(q, u, kappa)
        w = np.einsum("cjn,n->cj", st.J, st.v) + st.e
        np.testing.assert_allclose(
            s.Q @ st.v - st.tau_h,
            np.einsum("cjn,cj->n", st.J, st.lam),
            atol=1e-9 * (1 + np.abs(st.tau_h).max()),
        )
        np.testing.assert_allclose(np.einsum("cj,cj->c", st.lam, w), 2.0 / kappa, rtol=1e-8)
        assert np.all(w[:, 0] > np.hypot(w[:, 1], w[:, 2]))
        f = st.force
        assert np.all(np.hypot(f[:, 1], f[:, 2]) < st.contacts.mu * f[:, 0])
        assert np.all(f[:, 0] > 0)  # force at a distance: every reported contact pushes a little


def test_barrier_hessian_factor_is_stable_near_the_boundary():
    """D_w = LLᵀ equals −∇²log d, and stays positive definite where the textbook formula cancels."""
    rng = np.random.default_rng(0)
    w = rng.normal(size=(20, 3))
    w[:, 0] = np.hypot(w[:, 1], w[:, 2]) + rng.uniform(0.1, 2.0, 20)
    _, Dw, _ = cone_barrier_hessian(w)
    for wi, Di in zip(w, Dw):
        d = wi[0] ** 2 - wi[1] ** 2 - wi[2] ** 2
        wb = wi * [1, -1, -1]
        np.testing.assert_allclose(Di, 4 * np.outer(wb, wb) / d**2 - 2 * np.diag([1, -1, -1]) / d, rtol=1e-9)
    # a touching contact (slack 4e-10) next to a tiny κQ entry: Newton still converges
    Q = np.diag([0.2, 0.2, 1.3e-3, 1.0, 1.0])
    J = np.array([[[2.0, 0.0, 0.0, -2.0, 0.0], [0.0, 1.0, 0.0, 0.0, -1.0], [0.0] * 5]])
    e = np.array([[4.2e-10, 0.0, 0.0]])
    v, it, *_ = solve_barrier_newton(Q, np.array([0.0, 0.0, 0.0, 0.1, 0.0]), J, e, 100.0)
    assert np.all(np.isfinite(v)) and it < 100


def test_smoothed_step_starts_from_penetration():
    """A penetrating start (φ < 0) makes v = 0 infeasible; phase 1 (a margin-shrunk exact step) fixes it."""
    s = planar_pushing()
    q = np.array([0.0, 0.0, 0.0, -0.14, 0.0])  # 1 cm penetration
    st = s.smoothed_step(q, s.q_a(q), 1000.0)
    assert st.contacts.phi[0] < 0
    w = np.einsum("cjn,n->cj", st.J, st.v) + st.e
    assert w[0, 0] > abs(w[0, 1])
    assert s.contacts(st.q_next).phi[0] > s.contacts(q).phi[0]  # pushed apart


# ---- sensitivities -----------------------------------------------------------------------------------
@pytest.mark.parametrize("case", list(PUSH_CASES))
@pytest.mark.parametrize("kappa", [100.0, 1000.0])
def test_planar_pushing_sensitivities_match_finite_differences(case, kappa):
    s = planar_pushing()
    q, u = PUSH_CASES[case]
    st = s.smoothed_step(q, u, kappa)
    err = relative_errors(s.sensitivities(st, "full"), fd_sensitivities(s, q, u, kappa))
    assert max(err.values()) < 1e-6, err


def test_bimanual_sensitivities_match_finite_differences():
    s, q, u = _bimanual_case()
    st = s.smoothed_step(q, u)
    assert st.contacts.n >= 8
    err = relative_errors(s.sensitivities(st, "full"), fd_sensitivities(s, q, u, s.params.kappa))
    assert max(err.values()) < 1e-6, err


def test_allegro_se3_sensitivities_match_finite_differences():
    """Free-body cube: A and C in MuJoCo tangent coordinates (quaternion integration derivatives)."""
    s, q, u = _allegro_case()
    st = s.smoothed_step(q, u)
    assert st.contacts.n >= 10
    err = relative_errors(s.sensitivities(st, "full"), fd_sensitivities(s, q, u, s.params.kappa))
    assert max(err.values()) < 1e-5, err


@pytest.mark.parametrize("which", ["push", "bimanual", "allegro"])
def test_frozen_geometry_is_the_derivative_of_the_linearised_geometry_model(which):
    """geometry="frozen" (J held, φ to first order) is exact for that model and misses the curvature
    terms of the real one: on these contacts they are 10–100 % of A and C, while B and D are unaffected."""
    if which == "push":
        s = planar_pushing()
        q, u = PUSH_CASES["sticking"]
        kappa = 100.0
    elif which == "bimanual":
        s, q, u = _bimanual_case()
        kappa = s.params.kappa
    else:
        s, q, u = _allegro_case()
        kappa = s.params.kappa
    st = s.smoothed_step(q, u, kappa)
    frozen = s.sensitivities(st, "frozen")
    err_model = relative_errors(frozen, fd_sensitivities(s, q, u, kappa, frozen=True))
    assert max(err_model.values()) < 1e-5, err_model
    err_true = relative_errors(frozen, fd_sensitivities(s, q, u, kappa))
    assert err_true["A"] > 0.1 and err_true["C"] > 0.1, err_true
    assert err_true["B"] < 1e-6 and err_true["D"] < 1e-5, err_true
