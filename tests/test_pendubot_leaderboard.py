"""Leaderboard criteria on a hand-computable trajectory, simulator semantics, and the baseline's scores."""

import numpy as np
import pytest

from dexray.actors.envs import pendubot_leaderboard as lb
from dexray.actors.envs.pendubot_dynamics import TorqueParams
from dexray.planners.pendubot_control import EnergyLQRTorque


def test_criteria_on_a_hand_computed_trajectory():
    t = np.arange(5) * 0.5
    up, down = [0.0, 0.0], [np.pi, 0.0]  # θ1 = 0 tip at 0.5 m > 0.45 m; hanging is −0.5 m
    pos = np.array([down, [np.pi / 2, 0.0], up, up, up])
    vel = np.array([[0.0, 0.0], [1.0, 2.0], [0.0, 1.0], [0.0, 0.0], [2.0, 0.0]])
    x = np.concatenate([pos, vel], axis=1)[None]
    u = np.array([[2.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [0.0, 0.0], [3.0, 0.0]])[None]
    c = lb.criteria(t, x, u)
    assert c["success"][0] and c["swingup_time"][0] == 1.0  # up from row 2 on
    assert c["max_tau"][0] == 3.0
    assert c["energy"][0] == pytest.approx(2 * np.pi / 2 + 1 * np.pi / 2)  # |Δθ1 u| over the first 4 rows
    assert c["integ_tau"][0] == pytest.approx((2 + 1 + 1 + 0) * 0.5)
    assert c["tau_cost"][0] == pytest.approx((4 + 1 + 1 + 0) * 0.5)
    assert c["tau_smoothness"][0] == pytest.approx(np.std([-3.0, 2.0, -1.0, 3.0]))
    assert c["velocity_cost"][0] == pytest.approx((0 + 5 + 1 + 0) * 0.5)
    late = x.copy()
    late[0, 3, :2] = down  # the second-last row is down: t[-1], a failure
    c2 = lb.criteria(t, late, u)
    assert not c2["success"][0] and c2["swingup_time"][0] == t[-1]
    v1 = 1 - sum(w * c[k][0] / n for k, (w, n) in lb.SCORE_V1.items())
    v2 = 1 - sum(np.tanh(np.pi * w * c[k][0] / n) for k, (w, n) in lb.SCORE_V2.items()) / 5
    assert lb.score(c, "v1")[0] == pytest.approx(v1) and lb.score(c, "v2")[0] == pytest.approx(v2)
    assert lb.score(c2, "v1")[0] == 0.0 and lb.score(c2, "v2")[0] == 0.0


class _Recorder:
    """Constant output; remembers what it measured."""

    def __init__(self, u=1.0):
        self.u, self.seen = u, []

    def reset(self, n):
        self.seen = []

    def __call__(self, x, target):
        self.seen.append(x.copy())
        return np.full(len(x), self.u)


def test_simulator_delay_and_torque_response_semantics():
    n = 3
    dist = lb.Disturbances.none(n)
    dist.delay_steps[:] = [0, 3, 0]
    dist.k_resp[:] = [1.0, 1.0, 0.5]
    ctrl = _Recorder()
    res = lb.simulate(ctrl, n, dist=dist, t_final=0.02)
    seen = np.stack(ctrl.seen)  # [10, n, 4]
    np.testing.assert_array_equal(seen[:, 0], res.x[0, :10])  # no delay: x_k
    np.testing.assert_array_equal(seen[5, 1], res.x[1, 2])  # three steps late
    np.testing.assert_array_equal(seen[1, 1], res.x[1, 0])  # clamped to x0 at the start
    np.testing.assert_allclose(res.u[2, :3, 0], [0.5, 0.75, 0.875])  # u_last + k (u − u_last)
    assert np.all(res.u[:, :, 1] == 0.0)  # joint 2 passive


def test_held_controller_and_declared_rates():
    inner = _Recorder()
    held = lb.HeldController(inner, every=5)
    res = lb.simulate(held, 2, t_final=0.02)
    assert len(inner.seen) == 2 and np.all(res.u_con == 1.0)  # 10 leaderboard steps, 2 policy updates
    inner.control_hz = 100.0
    assert lb._control_hz(inner) == 100.0

    class Bundled:
        bundle = type("B", (), {"meta": {"control_hz": 50}})()

    assert lb._control_hz(Bundled()) == 50.0 and lb._control_hz(_Recorder()) is None


def test_perturbation_pulses_follow_the_published_generator():
    mu, sigma, amp = lb._random_pulses(200, np.random.default_rng(0))
    flat = np.sort(mu.reshape(200, -1), axis=1)
    assert np.diff(flat, axis=1).min() >= 1.0 and flat.min() >= 1.0 and flat.max() <= lb.T_FINAL
    assert sigma.min() >= 0.05 and sigma.max() <= 0.1
    assert np.abs(amp).min() >= 0.5 and np.abs(amp).max() <= 5.0


def test_battery_layout_matches_published_sizes():
    p = TorqueParams()
    params, dist, labels, keys, values = lb._battery_runs(p, lb.Battery(), np.random.default_rng(0))
    counts = {t: int((labels == t).sum()) for t in lb.ROBUSTNESS_TESTS}
    assert counts == {
        "model": 210,
        "velocity_noise": 210,
        "torque_noise": 210,
        "torque_response": 21,
        "delay": 21,
        "perturbation": 50,
    }
    assert values["delay"][-1] == pytest.approx(0.04) and dist.delay_steps.max() == 20
    m2r2 = (labels == "model") & (keys == "m2r2")
    np.testing.assert_allclose(
        (params.m2 * params.r2)[m2r2][[0, -1]], [0.75 * p.m2 * p.r2, 1.25 * p.m2 * p.r2]
    )


def test_energy_lqr_baseline_scores_quick(tmp_path):
    result = lb.leaderboard(EnergyLQRTorque(), quick=True)
    sim, rob = result["sim"], result["robustness"]
    assert result["mode"] == "quick" and rob["mode"] == "quick" and rob["runs"] == 100
    assert sim["success"] and sim["swingup_time"] < 3.0
    assert sim["max_tau"] <= 6.0 + 1e-9 and 5.0 < sim["energy"] < 60.0
    assert 0.7 < sim["score_v1"] < 1.0 and 0.2 < sim["score_v2"] < 0.8
    for rule in ("tests_v1", "tests_v2"):
        assert set(rob[rule]) == set(lb.ROBUSTNESS_TESTS) and all(0 <= v <= 1 for v in rob[rule].values())
    assert 0.5 < rob["score_v2"] <= 1.0 and 0.5 < rob["score_v1"] <= 1.0
    assert rob["tests_v2"]["torque_noise"] == 1.0  # swing-up shrugs off torque noise
    table = lb.leaderboard_table(result)
    assert "AR-EAPO" in table and "History-SAC" in table and "Quick battery" in table
    tr = sim["trajectory"]
    png = tmp_path / "ts.png"
    lb.plot_timeseries(tr["t"], tr["x"], tr["u"], png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
