"""The shipped pendubot policy: it loads, and does in simulation and on the rig what its README claims.

What it does (assets/policies/README.md): it swings up from hanging in well under the 8 s the
scenario allows, keeps link 2 vertical, survives the push, and holds link 1 near the target; link 1's
accuracy (0.1–0.4 rad) is short of the 0.05 rad the foundation issue asks for, which stays open.
These tests pin that behaviour so a regression shows.
"""

from pathlib import Path

import numpy as np
import pytest

from dexray.actors.envs.pendubot_dynamics import wrap_angle
from dexray.cluster.pendubot import TARGETS
from dexray.learners.bundle import PolicyBundle
from dexray.planners.pendubot_control import simulate_accel

SHIPPED = Path(__file__).resolve().parents[1] / "assets" / "policies" / "pendubot_tqc.npz"


def test_layout_and_provenance():
    bundle = PolicyBundle.load(SHIPPED)
    assert bundle.meta["plant"] == "accel" and bundle.meta["algorithm"] == "tqc"
    assert bundle.obs_names == ["sin_th1", "cos_th1", "sin_th2", "cos_th2", "dth1", "dth2", "target"]
    assert list(bundle.action_high) == [100.0]
    assert bundle.meta["command"].startswith("dexray pendubot train")


def test_swings_up_and_keeps_link_2_vertical_in_sim():
    """Nominal analytic plant, from hanging, 10 s per target; scored over the last 3 s."""
    targets = np.array(TARGETS)
    t, X, _ = simulate_accel(
        PolicyBundle.load(SHIPPED).controller(), np.tile([np.pi, 0, 0, 0], (3, 1)), targets
    )
    last = t >= 7.0
    link2 = np.abs(wrap_angle(X[1:, :, 0] + X[1:, :, 1]))[last]
    link1 = np.abs(wrap_angle(X[1:, :, 0] - targets))[last]
    assert link2.mean(axis=0).max() < 0.05, link2.mean(axis=0)  # link 2 upright at every target
    assert link1.mean(axis=0).max() < 0.5, link1.mean(axis=0)  # link 1 near τ (the open gap: ≤ 0.05)


@pytest.mark.slow
def test_on_the_rig(tmp_path):
    """The full scenario over Zenoh with the default sim-to-real gap (23 s of wall-clock time).

    Slow-marked: the plant is a 1 kHz real-time process, and late in the full suite on 2 shared
    cores its missed deadlines made this flaky; run it with `pytest -m slow` on a quiet machine.
    """
    from dexray.actors.hardware.pendubot_rig import run_hil_scenario

    m = run_hil_scenario(str(SHIPPED), record=tmp_path / "hil.mcap")
    t, x = m["truth"][:, 0], m["truth"][:, 1:]
    link2 = np.abs(wrap_angle(x[:, 0] + x[:, 1]))
    up = link2 < 0.15
    # Fractions, not "every sample": the plant is a real-time process on a shared machine and a
    # stalled tick (counted in missed_deadlines) can knock link 2 briefly out of the band.
    held = up[(t > 2.0) & (t < 17.0)].mean()
    assert held > 0.95, f"link 2 up {held:.1%} of 2–17 s (missed deadlines {m['missed_deadlines']})"
    assert up[t > 21.0].mean() > 0.95, "after the push at 17 s it swung up again and stayed"
    assert m["hold_error_theta1_plus_theta2_rad"] <= 0.05
    assert m["hold_error_theta1_rad"] < 0.5  # the open gap: the issue asks for ≤ 0.05
    assert m["malformed"] == 0 and (tmp_path / "hil.mcap").stat().st_size > 100_000


@pytest.mark.parametrize("tau", TARGETS)
def test_actions_are_bounded_and_finite(tau):
    ctrl = PolicyBundle.load(SHIPPED).controller()
    x = np.random.default_rng(0).uniform([-np.pi, -np.pi, -20, -40], [np.pi, np.pi, 20, 40], (500, 4))
    u = ctrl(x, np.full(500, tau))
    assert np.all(np.abs(u) <= 100.0) and np.isfinite(u).all()
