"""`dexray bench tqc`: the solve criterion tells solved from unsolved; the throughput part gives a ratio."""

import numpy as np
import pytest

from dexray.cluster.bench import bench_tqc, solve_criterion


def _swing_up_and_balance(obs: np.ndarray) -> np.ndarray:
    """Pendulum-v1 (θ̈ = 15 sin θ + 3u, |u| ≤ 2): pump energy to the upright's, then PD near the top."""
    c, w = obs[:, 0], obs[:, 2]
    th = np.arctan2(obs[:, 1], c)
    energy = 0.5 * w**2 + 15.0 * (c - 1.0)  # 0 at the upright at rest
    pump = 2.0 * np.sign(w) * (energy < 0)
    return np.clip(np.where(c > 0.85, -(10.0 * th + 2.0 * w), pump), -2.0, 2.0)[:, None]


def test_pendulum_solve_criterion_separates_a_controller_from_doing_nothing():
    judge, every = solve_criterion("Pendulum-v1", -200.0)
    good = judge(_swing_up_and_balance)
    idle = judge(lambda obs: np.zeros((len(obs), 1)))
    # measured: −111 and −1072 (10 fixed-seed episodes, so the numbers are deterministic)
    assert good["solved"] and good["mean_return"] > -200
    assert not idle["solved"] and idle["mean_return"] < -900
    assert every == 500


def test_pendubot_solve_criterion_is_the_hold_bar():
    from dexray.cluster.pendubot import teacher_for

    judge, every = solve_criterion("dexray/Pendubot-v0", -200.0)
    lqr = teacher_for("accel")  # the energy+LQR baseline acting on observations
    lqr.reset(3)
    result = judge(lqr)
    assert every == 10_000
    assert result["solved"] and result["hold_error_rad"] < 0.05  # the baseline holds every target
    swing_only = teacher_for("accel")
    swing_only.controller.gains.rho_in = -1.0  # never hands over to LQR: swings but cannot hold
    swing_only.reset(3)
    assert not judge(swing_only)["solved"]


@pytest.mark.slow
def test_throughput_part_reports_both_rates_and_their_ratio():
    result = bench_tqc("Pendulum-v1", updates=40, quick=True, net="small")
    assert result["dexray_updates_per_s"] > 0 and result["sb3_updates_per_s"] > 0
    assert result["ratio_updates"] == pytest.approx(
        result["dexray_updates_per_s"] / result["sb3_updates_per_s"]
    )
