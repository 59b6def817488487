"""Roadmap execution on the plant: the recovery's choice of contact configuration and the re-fit of a
vertex's contact configuration to a cube that is not where the vertex put it."""

import numpy as np
import pytest

from dexray.planners.ctr.execution import RoadmapExecutor, recovery_grasp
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
