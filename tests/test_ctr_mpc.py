"""CtrTrajOpt and CTR-MPC on planar pushing, closing the loop on the exact (unsmoothed) CQDC step.

Set-up: box at the origin, the sphere 5 cm behind it (inside the 0.25 m contact margin, so the smoothed
model sees it), goals 0.3 m away at 0° and 20° (20° needs steering: the push must leave the face
normal). Planner: R-CTR, κ = 3000, r = 0.02, T = 10 (1 s at h = 0.1), two SOCP iterations per
control step, |u − q_a| ≤ 5 cm. Plant: the exact SOCP step (Clarabel). Tolerance: the box centre
within 1 cm of the goal after 40 steps (4 s); measured 3–5 mm.
"""

import numpy as np
import pytest

from dexray.assets.ctr_systems import planar_pushing
from dexray.planners.ctr import CqdcParams
from dexray.planners.ctr.socp import SocpWeights
from dexray.planners.ctr.trajopt import CtrMpc, CtrTrajOpt

Q0 = np.array([0.0, 0.0, 0.0, -0.2, 0.0])
WEIGHTS = SocpWeights(q=[10.0, 10.0, 0.0, 0.0, 0.0], terminal=10.0, du=0.1)


def _planner(kind="rctr", kappa=3000.0, radius=0.02, T=10):
    s = planar_pushing(CqdcParams(h=0.1, kappa=kappa))
    return CtrTrajOpt(s, T=T, weights=WEIGHTS, kind=kind, radius=radius, n_iter=3, max_command=0.05)


def _goal(deg, dist=0.3):
    a = np.deg2rad(deg)
    return np.array([dist * np.cos(a), dist * np.sin(a), 0.0, 0.0, 0.0])


@pytest.mark.parametrize("kind", ["rctr", "ctr", "etr"])
def test_trajopt_lowers_the_rolled_out_cost(kind):
    to = _planner(kind)
    goal = _goal(10)
    U0 = np.tile(Q0[3:], (to.T, 1))
    res = to.solve(Q0, U0, goal, n_iter=10)
    assert res.accepted >= 8
    assert all(b <= a for a, b in zip(res.costs, res.costs[1:]))  # accepted steps only ever lower it
    assert res.cost < 0.6 * res.costs[0]
    # the returned plan is a rollout of the smoothed model under the returned inputs
    np.testing.assert_allclose(to.rollout(Q0, res.U).qs, res.qs, atol=1e-12)


@pytest.mark.parametrize("deg", [0, 20])
def test_ctr_mpc_pushes_the_box_to_the_goal(deg):
    to = _planner()
    goal = _goal(deg)
    mpc = CtrMpc(to, iters_per_step=2)
    res = mpc.run(Q0, goal, n_steps=40)
    err = np.hypot(*(res.qs[-1, :2] - goal[:2]))
    assert err < 0.01, f"final box error {err * 1e3:.1f} mm"
    assert not res.fallbacks
    # the plant is the exact step: the sphere never ends a step inside the box by more than the Anitescu
    # relaxation's linearisation error
    s = to.system
    assert min(s.contacts(q).phi.min(initial=1.0) for q in res.qs) > -5e-3
    # SOCP solve time (CPU, so that a loaded 2-core CI machine does not flake): measured ≈ 4.5 ms
    assert np.median(res.socp_cpu_ms) < 30.0


def test_contact_free_start_needs_the_initial_guess_heuristic():
    """Sphere 0.3 m behind the box, beyond the 0.25 m margin: the smoothed model has no contact and so
    no gradient, and MPC alone never moves the box. The straight-line heuristic (re-applied at every
    replan that finds no contact) brings the sphere in, and MPC then pushes the box to the goal."""
    from dexray.assets.ctr_systems import PUSH_BOX_HALF, PUSH_SPHERE_R
    from dexray.planners.ctr.trajopt import pushing_initial_guess

    q0 = np.array([0.0, 0.0, 0.0, -0.45, 0.0])
    goal = np.array([0.3, 0.05, 0.0, 0.0, 0.0])
    to = _planner()
    assert to.system.contacts(q0).n == 0
    plain = CtrMpc(to, iters_per_step=2).run(q0, goal, n_steps=15)
    np.testing.assert_allclose(plain.qs[-1, :3], q0[:3], atol=1e-9)
    guess = pushing_initial_guess(to.system, PUSH_BOX_HALF, PUSH_SPHERE_R)
    res = CtrMpc(to, iters_per_step=2, initial_guess=guess).run(q0, goal, n_steps=50)
    assert res.n_initial_guess >= 1
    err = np.hypot(*(res.qs[-1, :2] - goal[:2]))
    assert err < 0.01, f"final box error {err * 1e3:.1f} mm"


def test_ctr_mpc_rotates_the_cylinder_with_two_arms():
    """IiwaBimanual: rotate the cylinder by 0.5 rad in place. The initial guess squeezes (each arm's
    joints 0.05 rad towards the cylinder), as a contact heuristic would; R-CTR MPC on the exact plant
    then turns it. Frozen-geometry sensitivities (20× cheaper here; the full ones reach the same goal)."""
    from dexray.assets.ctr_systems import BIMANUAL_Q0, iiwa_bimanual

    s = iiwa_bimanual(CqdcParams(h=0.05, kappa=300.0))
    w = SocpWeights(q=[10, 10, 3, 0, 0, 0, 0, 0, 0], terminal=10.0, du=0.01)
    T = 10
    to = CtrTrajOpt(
        s,
        T=T,
        weights=w,
        kind="rctr",
        radius=0.05,
        n_iter=3,
        n_contacts=16,
        max_command=0.2,
        geometry="frozen",
    )
    goal = BIMANUAL_Q0.copy()
    goal[2] = 0.5
    U0 = np.tile(s.q_a(BIMANUAL_Q0) + 0.05 * np.array([-1, -1, -1, 1, 1, 1]), (T, 1))
    res = CtrMpc(to, iters_per_step=2).run(BIMANUAL_Q0, goal, n_steps=40, U0=U0)
    qf = res.qs[-1]
    assert abs(qf[2] - 0.5) < 0.02, qf[:3]
    assert np.hypot(qf[0] - goal[0], qf[1] - goal[1]) < 0.01, qf[:3]


@pytest.mark.parametrize("system", ["iiwa_bimanual", "allegro_hand"])
def test_ctr_mpc_reaches_hard_goals_within_table6_bounds(system):
    """The ablation's settings (setups.py): R-CTR MPC on the exact CQDC step from the start to three
    sampled hard goals (cylinder ≥ 4 cm or 0.3 rad, cube ≥ 8 mm or 0.15 rad from the start), within
    the paper's Table 6 bounds of 10 mm and 30 mrad. Measured: IiwaBimanual 0.1–2.4 mm (κ 300, r 0.05
    left 16–75 mm on the same goals); Allegro 0.7–1.8 mm and 3–10 mrad."""
    from dexray.planners.ctr.ablation import run_episode
    from dexray.planners.ctr.setups import make_setup, sample_goals
    from dexray.planners.ctr.stabilise import object_errors

    su = make_setup(system)
    goals = sample_goals(su, 3, seed=0)
    to = su.trajopt("rctr")
    for g in goals:
        p0, r0 = object_errors(su.system, su.q0, g)
        assert p0 >= su.goal_walk["min_disp"] or r0 >= su.goal_walk["min_rot"]
        row = run_episode(su, g, "rctr", trajopt=to)
        assert row["pos_err_m"] <= 0.01 and row["rot_err_rad"] <= 0.03, row
