"""The batched FSWO/GSWO residual against closed-form cases and a reference NNLS solve."""

import numpy as np
from scipy.optimize import nnls

from dexray.planners.grasp.wrench import solve_wrench, wrench_basis


def _on_sphere(dirs):
    """Contacts on the unit sphere at the given outward directions, forces pointing inwards."""
    dirs = np.asarray(dirs, float)
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    return dirs, -dirs


def test_closed_form_cases():
    p2, n2 = _on_sphere([[1, 0, 0], [-1, 0, 0]])
    a = np.radians(120)
    p3, n3 = _on_sphere([[1, 0, 0], [np.cos(a), np.sin(a), 0], [np.cos(2 * a), np.sin(2 * a), 0]])
    same, n_same = _on_sphere([[1, 0, 0], [1, 0.01, 0]])
    p = np.stack([np.vstack([p2, p2[:1]]), p3, np.vstack([same, same[:1]])])
    n = np.stack([np.vstack([n2, n2[:1]]), n3, np.vstack([n_same, n_same[:1]])])
    sol = solve_wrench(p, n, np.zeros((3, 3)), torque_weight=1.0, iters=200)
    assert sol.residual[0] < 1e-8 and sol.residual[1] < 1e-8  # antipodal pair; three at 120°
    assert sol.residual[2] > 0.99  # all pushing one way: the anchored unit force is left, ‖n_j‖² = 1
    assert np.all(sol.forces[..., 0] >= 0)


def test_fswo_matches_nnls_reference():
    rng = np.random.default_rng(0)
    B, k = 64, 4
    p = rng.normal(size=(B, k, 3))
    p /= np.linalg.norm(p, axis=-1, keepdims=True)
    n = -p + 0.4 * rng.normal(size=(B, k, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    sol = solve_wrench(p, n, np.zeros((B, 3)), torque_weight=2.0, iters=400)
    G = wrench_basis(p, n, np.zeros((B, 3)), 2.0)[..., 0]  # normal forces only: [B, 6, k]
    for b in range(B):
        ref = min(nnls(np.delete(G[b], j, axis=1), -G[b][:, j])[1] ** 2 for j in range(k))
        assert sol.residual[b] >= ref - 1e-9  # every iterate is feasible: never below the optimum
        assert sol.residual[b] <= ref + 1e-4 + 1e-3 * ref


def test_friction_lowers_the_residual_and_warm_start_helps():
    # two contacts 20° off antipodal: frictionless they cannot balance; with μ = 0.5 (26.6°) they can
    p, n = _on_sphere([[1, 0, 0], [-np.cos(np.radians(20)), np.sin(np.radians(20)), 0]])
    p, n = p[None], n[None]
    fswo = solve_wrench(p, n, np.zeros((1, 3)), 1.0, mu=0.0, iters=300)
    gswo = solve_wrench(p, n, np.zeros((1, 3)), 1.0, mu=0.5, iters=300)
    assert fswo.residual[0] > 0.05 and gswo.residual[0] < 1e-6
    f = gswo.forces[0]
    assert np.all(np.linalg.norm(f[:, 1:], axis=-1) <= 0.5 * f[:, 0] + 1e-9)  # inside the cones

    rng = np.random.default_rng(1)
    p = rng.normal(size=(32, 3, 3))
    n = -p / np.linalg.norm(p, axis=-1, keepdims=True)
    cold = solve_wrench(p, n, np.zeros((32, 3)), 1.0, mu=0.3, iters=5)
    long = solve_wrench(p, n, np.zeros((32, 3)), 1.0, mu=0.3, iters=300)
    warm = solve_wrench(p, n, np.zeros((32, 3)), 1.0, mu=0.3, iters=5, warm=long.state)
    assert np.all(warm.residual <= cold.residual + 1e-12)
    np.testing.assert_allclose(warm.residual, long.residual, atol=1e-6)
