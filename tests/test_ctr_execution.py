"""Roadmap execution on the plant: the recovery's choice of contact configuration and the re-fit of a
vertex's contact configuration to a cube that is not where the vertex put it."""

import numpy as np
import pytest

from dexray.planners.ctr.execution import RoadmapExecutor, recovery_grasp, recovery_kind
from dexray.planners.ctr.roadmap import Roadmap, RoadmapParams, cube_pose, vertex_id, yaw_quat


def _roadmap(n_yaw=16):
    p = RoadmapParams(n_yaw=n_yaw)
    configs = {cd: {"ok": True, "qa": [0.0] * 16, "cost": 0.0} for cd in Roadmap.class_vertices(p)}
    return Roadmap(p, Roadmap.make_vertices(p, configs), {})


def test_recovery_turns_towards_the_vertex_and_back_after_an_overshoot():
    rm = _roadmap()
    v = rm.vertices[vertex_id(3, 1)]
    assert recovery_grasp(rm, v, v["yaw"] - 0.1, 0.015)["id"] == vertex_id(3, 1)  # short: keep turning +
    assert recovery_grasp(rm, v, v["yaw"] + 0.1, 0.015)["id"] == vertex_id(3, -1)  # overshot: turn back
    assert recovery_grasp(rm, v, v["yaw"] + 0.01, 0.015) is v  # close enough: v's own grasp
    # across the ±π seam the short way round decides
    w = rm.vertices[vertex_id(8, -1)]  # yaw −π (wrapped)
    assert recovery_grasp(rm, w, np.pi - 0.1, 0.015)["id"] == vertex_id(8, 1)


def test_recovery_kind_recentres_a_drifted_cube_and_turns_a_turned_one():
    p = RoadmapParams()  # 10 mm / 30 mrad
    assert recovery_kind(0.004, 0.014, p) is None  # within half of both tolerances: no recovery
    assert recovery_kind(0.008, 0.005, p) == "recentre"  # slid across the palm
    assert recovery_kind(0.006, 0.017, p) == "recentre"  # both over half: position the larger share
    assert recovery_kind(0.006, 0.020, p) == "turn"  # rotation the larger share
    assert recovery_kind(0.002, 0.025, p) == "turn"


@pytest.fixture(scope="module")
def executor():
    return RoadmapExecutor(_roadmap(), max_command=None)


def test_fitted_grasp_follows_a_moved_cube(executor):
    """At the vertex's own cube pose the fit is the vertex's joints; with the cube moved 4 mm and
    turned 50 mrad, every fingertip lands at least as near its target on the cube as the vertex's
    joints put it, and the fingertips' mean miss is less than half of the nominal one (the rest
    posture is well inside the fingers' ranges)."""
    w = executor.worker
    qa = w.system.q_a(w.q_rest)
    vertex = {"qa": qa.tolist(), "yaw": 0.3}
    q = w.hand_config(qa, 0.3)
    assert np.array_equal(executor.fitted_grasp(vertex, q), qa)
    moved = q.copy()
    moved[w.cube] = cube_pose(0.35)
    moved[w.cube[0]] += 0.004
    moved[w.cube[3:7]] = yaw_quat(0.35)
    fit = executor.fitted_grasp(vertex, moved)
    kin = w.synth.kin
    tips0 = kin.tips(q)
    c, s = np.cos(0.05), np.sin(0.05)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    targets = (tips0 - q[w.cube[:3]]) @ Rz.T + moved[w.cube[:3]]
    e_nom = np.linalg.norm(tips0 - targets, axis=1)
    e_fit = np.linalg.norm(kin.tips(w.hand_config(fit, 0.35)) - targets, axis=1)
    assert np.all(e_fit <= e_nom + 1e-9)
    assert e_fit.mean() < 0.5 * e_nom.mean()


def test_executed_commands_are_the_planned_stretch_scaled_about_the_measured_joints(executor):
    from dexray.planners.ctr.execution import _Continuing

    plant = executor.plant
    w = executor.worker
    qa = w.system.q_a(w.q_rest)
    plant.reset(w.hand_config(qa, 0.0))
    u = qa + 0.04
    _Continuing(plant, qa.copy(), 0.5).step(u)
    np.testing.assert_allclose(plant.u_prev, qa + 0.02, atol=1e-12)
    q_meas = w.system.q_a(plant.q)
    assert np.abs(q_meas - qa).max() > 1e-3  # the joints moved towards the command
    _Continuing(plant, plant.u_prev.copy(), 0.5).step(u)  # scaled about where they are now, not qa
    np.testing.assert_allclose(plant.u_prev, q_meas + 0.5 * (u - q_meas), atol=1e-12)
    _Continuing(plant, plant.u_prev.copy(), 1.0).step(u)  # gain 1: the plan's command as it is
    np.testing.assert_allclose(plant.u_prev, u, atol=1e-12)


@pytest.mark.slow
def test_a_drifted_cube_is_recentred_on_the_plant():
    """The cube slid 8 mm along +x (towards the finger bases) at the rest grasp: the recovery round
    chooses the re-centring (synthesised contact configuration for the palm-centre goal, then the
    closed-loop MPC on the second-order plant) and ends with the cube at least 4 times nearer the
    palm centre (measured: 8.0 → 0.74 mm, 2 mrad), its yaw still within the 30 mrad tolerance. A
    drift along −x (away from the finger bases) is not tested: no fingertip reaches the cube's −x
    face there (synthesis reach pools), and the re-centring corrects it only in part."""
    rm = _roadmap()
    ex = RoadmapExecutor(rm)
    w = ex.worker
    qa = w.system.q_a(w.q_rest)
    v = dict(rm.vertices[vertex_id(0, 1)], qa=qa.tolist())
    q = w.hand_config(w.qa_open, v["yaw"])
    q[w.cube[0]] += 0.008
    ex.plant.reset(q)
    for _ in range(5):  # settle on the palm with the hand open, then take the vertex grasp
        ex.plant.step(w.qa_open)
    ex._regrasp(ex.fitted_grasp(v, ex.plant.q))
    pos0, rot0 = ex._errors(v)
    assert pos0 > 0.006 and rot0 < 0.015
    kind, res, _, _ = ex.recovery_round(v, pos0, rot0)
    pos1, rot1 = ex._errors(v)
    assert kind == "recentre" and len(res.us) > 0
    assert pos1 < 0.25 * pos0, (pos0, pos1)
    assert rot1 < rm.p.rot_tol, rot1
