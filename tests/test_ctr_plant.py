"""The second-order MuJoCo plant and the Section 6 machinery: what the plant has that the quasi-dynamic
model lacks (memory of velocity, no force at a distance), the robot loop it is given, the contact
heuristic, and R-CTR with slack as the always-feasible fallback."""

import cvxpy as cp
import numpy as np
import pytest

from dexray.assets.ctr_systems import BIMANUAL_Q0, iiwa_bimanual, planar_pushing
from dexray.planners.ctr import CqdcParams
from dexray.planners.ctr.plant import CqdcPlant, MujocoPlant
from dexray.planners.ctr.socp import SocpWeights, TrustRegionSocp
from dexray.planners.ctr.stabilise import contact_heuristic, execute, robot_chains
from dexray.planners.ctr.trajopt import CtrTrajOpt, linearised_step


def test_plant_has_no_force_at_a_distance_but_the_smoothed_model_does():
    s = planar_pushing(CqdcParams(h=0.1, kappa=300.0))
    q = np.array([0.0, 0.0, 0.0, -0.16, 0.0])  # 1 cm gap, inside the planner's 25 cm margin
    plant = MujocoPlant(s)
    plant.reset(q)
    for _ in range(5):
        qp = plant.step(s.q_a(q))
    assert np.abs(qp - q).max() < 1e-9  # nothing touches: nothing moves
    assert s.smoothed_step(q, s.q_a(q)).q_next[0] > 1e-4  # the barrier pushes the box from 1 cm


def test_plant_remembers_velocity_the_quasi_dynamic_step_forgets():
    """Push the box, then pull the pusher back out of contact: the exact CQDC box stops dead, the
    plant's box coasts on (it has its 5 kg and a viscous table with time constant 0.1 s)."""
    s = planar_pushing(CqdcParams(h=0.1))
    q0 = np.array([0.0, 0.0, 0.0, -0.152, 0.0])
    push, back = np.array([-0.08, 0.0]), np.array([-0.4, 0.0])
    plant, model = MujocoPlant(s), CqdcPlant(s)
    for p in (plant, model):
        p.reset(q0)
        p.step(push)
        p.step(push)
    x_plant, x_model = plant.q[0], model.q[0]
    plant.step(back)
    model.step(back)
    assert model.q[0] == pytest.approx(x_model, abs=1e-9)
    assert plant.q[0] - x_plant > 5e-3  # ≥ 5 mm of coasting in the 0.1 s after contact ends


def test_robot_loop_bandwidth_and_tracking():
    s = iiwa_bimanual(CqdcParams(h=0.05))
    plant = MujocoPlant(s)
    assert plant.omega_dt == pytest.approx(0.25, rel=1e-6)  # the fastest loop dt integrates stably
    plant.reset(BIMANUAL_Q0)
    u = s.q_a(BIMANUAL_Q0) + 0.03 * np.array([1, 1, 1, -1, -1, -1])  # away from the cylinder
    errs = [np.abs(s.q_a(plant.step(u)) - u).max() for _ in range(3)]
    assert errs[0] > 1e-3  # it lags its command within the first planner step (the model does not)
    assert errs[2] < 1e-3  # and has settled by the third (ω·h = 5)


def test_contact_heuristic_closes_open_contacts_and_leaves_touching_ones():
    s = iiwa_bimanual(CqdcParams(h=0.05))
    assert sorted(set(robot_chains(s))) == [0, 3]  # two arms
    heur = contact_heuristic(s, depth=0.002, engage=0.02)
    q = BIMANUAL_Q0  # both arms 6 mm and more from the cylinder
    U = np.tile(s.q_a(q), (4, 1))
    U2 = heur(q, q, U)
    cs = s.contacts(q)
    Jn = cs.normal_jacobian()[:, s.idx_a]
    implied = cs.phi + Jn @ (U2[0] - s.q_a(q))  # gaps the new command implies
    for arm in (slice(0, 3), slice(3, 6)):
        on_arm = np.abs(Jn[:, arm]).sum(1) > 0
        assert implied[on_arm].min() <= -0.002 + 1e-6  # each arm now presses at its closest contact
    np.testing.assert_allclose(U2 - U2[0], 0.0)  # one offset for the whole warm start
    # once an arm touches (its command has pushed it into contact), the plan is left alone
    q_touch = q.copy()
    q_touch[s.qadr_a] = U2[0]
    assert np.array_equal(heur(q_touch, q, U2), U2)


def test_slack_rctr_is_feasible_where_rctr_is_not():
    """Make the linearised force leave the friction cone whatever the input (λ̄ pushed outside with
    no sensitivity to δu): R-CTR is infeasible, R-CTR with slack solves with the slack paying for it."""
    s = planar_pushing(CqdcParams(h=0.1, kappa=1000.0))
    q = np.array([0.0, 0.0, 0.0, -0.155, 0.0])
    u = s.q_a(q) + np.array([0.01, 0.0])
    st = s.smoothed_step(q, u)
    ls = linearised_step(s, st, s.sensitivities(st), st.q_next, np.array([0.1, 0, 0, 0, 0]), 1)
    ls.lam = np.array([[1.0, 3.0, 0.0]])  # ‖λ_t‖ = 3 > λ_n = 1
    ls.C, ls.D = np.zeros_like(ls.C), np.zeros_like(ls.D)
    w = SocpWeights(q=[1, 1, 0, 0, 0], du=0.0)
    sols = {}
    for kind in ("rctr", "rctr_slack"):
        p = TrustRegionSocp(s.nv, s.nu, 1, 1, s.idx_a, w, kind=kind, radius=0.02)
        p.set_step(0, ls)
        sols[kind] = (p.solve(), p)
    assert sols["rctr"][0].status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE)
    sol, prob = sols["rctr_slack"]
    assert sol.status == cp.OPTIMAL and prob.slack.value[0, 0] == pytest.approx(2.0, abs=1e-5)


def test_trajopt_falls_back_to_slack_rctr_and_logs_it(monkeypatch):
    import dexray.planners.ctr.trajopt as tj

    s = planar_pushing(CqdcParams(h=0.1, kappa=1000.0))
    q0 = np.array([0.0, 0.0, 0.0, -0.155, 0.0])
    original = tj.linearised_step

    def outside_the_cone(*args, **kw):  # every linearised force outside its cone, insensitive to δu
        ls = original(*args, **kw)
        ls.lam = np.tile([1.0, 3.0, 0.0], (len(ls.lam), 1))
        ls.C, ls.D = np.zeros_like(ls.C), np.zeros_like(ls.D)
        return ls

    monkeypatch.setattr(tj, "linearised_step", outside_the_cone)
    to = CtrTrajOpt(
        s,
        T=3,
        weights=SocpWeights(q=[10.0, 10.0, 0, 0, 0], du=0.1),
        kind="rctr",
        radius=0.02,
        n_contacts=1,
        geometry="frozen",
    )
    res = to.solve(q0, np.tile(s.q_a(q0) + [0.01, 0.0], (3, 1)), np.array([0.1, 0, 0, 0, 0]), n_iter=1)
    assert res.fallbacks and res.fallbacks[0].startswith("rctr r=0.02: infeasible")
    assert "rctr_slack" in to._socps and to._socps["rctr_slack"].n_solves == 1


def test_execute_closes_the_loop_on_the_measured_plant_state():
    s = planar_pushing(CqdcParams(h=0.1, kappa=3000.0))
    to = CtrTrajOpt(
        s,
        T=5,
        weights=SocpWeights(q=[10.0, 10.0, 0, 0, 0], du=0.1),
        radius=0.02,
        n_iter=2,
        max_command=0.05,
        geometry="frozen",
    )
    q0, goal = np.array([0.0, 0.0, 0.0, -0.2, 0.0]), np.array([0.1, 0.0, 0.0, 0.0, 0.0])
    plant = MujocoPlant(s)
    closed = execute(to, plant, q0, goal, 12, mode="closed_no_heuristic")
    # every replan started from what the plant measured: replaying the commands reproduces the states
    plant.reset(q0)
    replay = [plant.step(u) for u in closed.us]
    np.testing.assert_allclose(replay, closed.qs[1:], atol=1e-12)
    assert closed.qs[-1][0] > 0.03  # the box was pushed towards the goal
    opened = execute(to, plant, q0, goal, 12, mode="open")
    assert opened.n_heuristic == 0 and len(opened.us) == 12
