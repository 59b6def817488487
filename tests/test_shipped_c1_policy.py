"""The shipped C.1 policy (TQC on dexray/PendubotTorque-v0, its catch handed to a low-gain LQR hold): it loads
and scores on the RealAIGym leaderboard what assets/policies/README.md says it scores.

The leaderboard simulation and the robustness battery are deterministic for a given seed, so the bounds
below are the measured scores less a margin for floating-point drift in a chaotic swing-up.
"""

from pathlib import Path

import numpy as np

from dexray.actors.envs import pendubot_leaderboard as lb
from dexray.learners.bundle import PolicyBundle

SHIPPED = Path(__file__).resolve().parents[1] / "assets" / "policies" / "pendubot_c1_tqc.npz"


def _controller():
    return PolicyBundle.load(SHIPPED).controller()


def test_layout_and_provenance():
    bundle = PolicyBundle.load(SHIPPED)
    assert bundle.meta["plant"] == "c1-torque" and bundle.meta["algorithm"] == "tqc"
    assert bundle.meta["env_id"] == "dexray/PendubotTorque-v0"
    # trained at 100 Hz, deployed at the leaderboard's 500 Hz behind a velocity low-pass
    assert bundle.meta["trained_hz"] == 100 and bundle.meta["control_hz"] == 500
    assert bundle.meta["velocity_filter_alpha"] == 0.7
    hold = bundle.meta["lqr_hold"]  # the baseline's Q with R = 100, in below eᵀSe = 150, out above 300
    assert hold["r"] == 100.0 and (hold["rho_in"], hold["rho_out"]) == (150.0, 300.0)
    assert list(bundle.action_low) == [-6.0] and list(bundle.action_high) == [6.0]
    assert bundle.meta["command"].startswith("dexray pendubot train")


def test_swings_up_on_the_leaderboard_simulation():
    """Called at every one of the leaderboard's 2 ms steps, as its bundle declares."""
    result = lb.evaluate_controller(_controller())
    assert result["control_hz"] == 500.0
    assert result["success"] and result["swingup_time"] < 1.5  # measured: 0.73 s
    assert result["max_tau"] <= 6.0 + 1e-9
    # measured: sim v1 0.848, v2 0.381 (without the hold 0.854 / 0.424: the hand-over's step costs smoothness;
    # the energy+LQR baseline: 0.851 / 0.402)
    assert result["score_v1"] > 0.83 and result["score_v2"] > 0.36


def test_full_robustness_battery():
    """The published battery (722 runs, seed 0; about 20 s), as the leaderboard table scores it."""
    rob = lb.robustness(_controller())
    # measured: v2 0.927 (seeds 1, 2: 0.931, 0.945), v1 0.965; without the hold 0.904, and the same weights
    # held at 100 Hz without the filter 0.808. Published best: AR-EAPO 0.913; dexray's energy+LQR 0.866
    assert rob["mode"] == "full" and rob["runs"] == 722
    assert rob["score_v2"] > 0.913 and rob["score_v1"] > 0.94
    assert rob["tests_v2"]["delay"] >= 0.95  # the hold's part: 20 of 21 delays to 40 ms (0.76 without it)
    assert rob["tests_v2"]["velocity_noise"] >= 0.95  # the low-pass's part: 0.52 held at 100 Hz unfiltered
    assert rob["tests_v2"]["torque_noise"] == 1.0 and rob["tests_v2"]["torque_response"] == 1.0


def test_actions_are_bounded_and_finite():
    x = np.random.default_rng(0).uniform([-np.pi, -np.pi, -20, -40], [np.pi, np.pi, 20, 40], (500, 4))
    u = _controller()(x, np.zeros(500))
    assert np.all(np.abs(u) <= 6.0) and np.isfinite(u).all()
