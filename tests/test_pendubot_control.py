"""Energy + LQR baselines swing up and hold in the analytic sims (acceleration plant: all three targets)."""

import numpy as np
import pytest

from dexray.actors.envs.pendubot import PendubotVecEnv
from dexray.actors.envs.pendubot_dynamics import TorqueParams, target_state, torque_derivative
from dexray.planners.pendubot_control import EnergyLQRAccel, EnergyLQRTorque, linearise, state_error

TARGETS = np.array([-np.pi / 6, 0.0, np.pi / 6])


def _run_env(controller, env, target, steps, schedule=None):
    """Drive a vec env with the controller on the true state; returns per-step angle errors [T, n]."""
    errors = []
    controller.reset(env.num_envs)
    for k in range(steps):
        if schedule and k in schedule:
            target = np.full(env.num_envs, schedule[k])
            env.set_target(target)
        u = controller(env.state, target)
        _, _, term, _, _ = env.step(u[:, None])
        assert not term.any()
        e = state_error(env.state, target)
        errors.append(np.hypot(e[:, 0], e[:, 1]))
    return np.array(errors)


def test_accel_baseline_swings_up_and_holds_all_targets():
    m = 2  # two noisy hanging starts per target
    target = np.repeat(TARGETS, m)
    env = PendubotVecEnv(len(target), reset_noise=0.05, max_episode_steps=1000)
    env.reset(seed=0, options={"target": target})
    err = _run_env(EnergyLQRAccel(), env, target, 1000)
    at_goal = err < 0.1
    last_off = np.where(~at_goal.all(0), 1000 - np.argmax(~at_goal[::-1], axis=0), 0)
    swingup_time = last_off * 0.01
    assert at_goal[-1].all()
    assert swingup_time.max() < 4.0, swingup_time
    assert err[-200:].mean(0).max() < 1e-3  # hold error over the last 2 s


def test_accel_baseline_transitions_between_targets_online():
    env = PendubotVecEnv(1, max_episode_steps=2000)
    env.reset(seed=1, options={"target": 0.0})
    err = _run_env(EnergyLQRAccel(), env, np.zeros(1), 1500, {500: -np.pi / 6, 1000: np.pi / 6})
    for start in (500, 1000):
        assert err[start + 1] > 0.3  # the target really moved
        assert err[start + 200 : start + 500].max() < 0.02  # settled within 2 s


def test_torque_baseline_lqr_stabilises_upright():
    A, B = linearise(torque_derivative, TorqueParams(), target_state(0.0))
    assert np.linalg.eigvals(A).real.max() > 1.0  # open-loop unstable
    c = EnergyLQRTorque()
    K, _ = c.lqr(0.0)
    assert np.linalg.eigvals(A - B @ K).real.max() < 0.0  # the discrete gain also stabilises the ODE
    c.reset(2)
    u = c(np.array([[0.05, -0.05, 0.0, 0.0], [np.pi, 0.0, 0.0, 0.0]]), np.zeros(2))
    assert c.balancing.tolist() == [True, False] and np.abs(u).max() <= 6.0


@pytest.mark.parametrize("plant", ["accel", "c1-torque"])
def test_lqr_bc_teacher_is_the_baselines_balancing_law_inside_its_region(plant):
    """The TQC regulariser's teacher (torch, on observations) equals the baseline's LQR where it balances."""
    import torch

    from dexray.actors.envs.pendubot_dynamics import observation
    from dexray.cluster.pendubot import PendubotTrainConfig, bc_teacher_for

    cfg = PendubotTrainConfig()
    cfg.env.plant = plant
    teacher = bc_teacher_for(cfg)
    ctrl, targets = (EnergyLQRAccel(), TARGETS) if plant == "accel" else (EnergyLQRTorque(dt=0.01), [0.0])
    rng = np.random.default_rng(0)
    tau = np.repeat(targets, 600 // len(targets))
    x = np.stack([tau, -tau, 0 * tau, 0 * tau], 1) + rng.normal(0, [0.05, 0.05, 0.3, 0.3], (600, 4))
    x[::2] = np.stack([np.pi + 0 * tau[::2], 0 * tau[::2], 0 * tau[::2], 0 * tau[::2]], 1)  # hanging
    action, gate = teacher(torch.tensor(observation(x, tau), dtype=torch.float32))
    e = state_error(x, tau)
    u_lqr, cost = np.empty(600), np.empty(600)
    for i in range(600):
        K, S = ctrl.lqr(tau[i])
        u_lqr[i], cost[i] = -(K @ e[i])[0], e[i] @ S @ e[i]
    inside = cost < ctrl.gains.rho_in
    assert inside[1::2].mean() > 0.8 and not inside[::2].any()  # both sides of the gate are sampled
    assert np.array_equal(gate.numpy() > 0, inside)
    expected = np.clip(u_lqr, -ctrl.u_max, ctrl.u_max) / ctrl.u_max
    assert np.allclose(action[:, 0].numpy()[inside], expected[inside], atol=1e-4)


def test_lqr_bc_teacher_takes_the_configured_weights_and_gate():
    """``teacher_q`` and ``teacher_bc_gate`` reach the torque plant's teacher (once accel only)."""
    from dexray.cluster.pendubot import PendubotTrainConfig, bc_teacher_for

    cfg = PendubotTrainConfig(teacher_q=[10.0, 10.0, 1.0, 1.0], teacher_bc_gate=8.0)
    cfg.env.plant = "c1-torque"
    teacher = bc_teacher_for(cfg)
    K, _ = EnergyLQRTorque(dt=0.01, Q=np.diag([10.0, 10.0, 1.0, 1.0])).lqr(0.0)
    assert np.allclose(teacher.K.numpy()[0], K[0], rtol=1e-5) and teacher.gate_cost == 8.0
    assert teacher.u_max == 6.0 and teacher.targets.tolist() == [0.0]


@pytest.mark.parametrize("plant", ["accel", "c1-torque"])
def test_lqr_bc_teacher_with_swing_up_targets_the_whole_baseline(plant):
    """``teacher_bc_swingup``: outside the LQR's gate the target is the baseline's swing-up law, gate 1."""
    import torch

    from dexray.actors.envs.pendubot_dynamics import observation
    from dexray.cluster.pendubot import PendubotTrainConfig, bc_teacher_for

    cfg = PendubotTrainConfig(teacher_bc_swingup=True)
    cfg.env.plant = plant
    ctrl = EnergyLQRAccel() if plant == "accel" else EnergyLQRTorque(dt=0.01)
    rng = np.random.default_rng(1)
    x = rng.uniform(-np.pi, np.pi, (500, 4)) * [1.0, 1.0, 2.0, 2.0]
    x[:100] = rng.normal(0.0, [0.02, 0.02, 0.1, 0.1], (100, 4))  # near the upright: inside the gate
    tau = np.zeros(500)
    action, gate = bc_teacher_for(cfg)(torch.tensor(observation(x, tau), dtype=torch.float32))
    e = state_error(x, tau)
    K, S = ctrl.lqr(0.0)
    inside = np.einsum("ni,ij,nj->n", e, S, e) < ctrl.gains.rho_in
    expected = np.where(inside, -(e @ K[0]), ctrl.swing_up(x, e))
    expected = np.clip(expected, -ctrl.u_max, ctrl.u_max) / ctrl.u_max
    assert inside[:100].all() and not inside[100:].all() and (gate.numpy() == 1.0).all()
    assert np.allclose(action[:, 0].numpy(), expected, atol=1e-4)


def test_lqr_hold_hands_over_inside_its_gate_with_hysteresis():
    """u = −K e once eᵀSe < rho_in, kept until eᵀSe > rho_out; outside it, and for another target, the
    caller's u."""
    from dexray.planners.pendubot_control import LQRHold

    hold = LQRHold.design(r=100.0, rho_in=150.0)
    assert hold.rho_out == 300.0 and hold.r == 100.0
    np.testing.assert_allclose(hold.K, EnergyLQRTorque(R=100.0).lqr(0.0)[0][0])
    d = np.array([1.0, -1.0, 0.0, 0.0])  # a lean of link 1 with link 2 upright
    unit = d @ hold.S @ d

    def at(cost):
        return np.sqrt(cost / unit) * d

    caller = np.full(1, 9.0)
    assert hold(at(400.0), 0.0, caller)[0] == 9.0  # far: the caller's
    u = hold(at(100.0), 0.0, caller)[0]
    np.testing.assert_allclose(u, -(at(100.0) @ hold.K))  # inside rho_in: the LQR
    assert hold(at(200.0), 0.0, caller)[0] != 9.0  # between the bounds: still the LQR (hysteresis)
    assert hold(at(400.0), 0.0, caller)[0] == 9.0  # past rho_out: handed back
    assert hold(at(200.0), 0.0, caller)[0] == 9.0  # and not retaken until below rho_in
    assert hold(at(100.0)[None], np.array([0.3]), caller)[0] == 9.0  # designed for the upright only
    same = LQRHold.from_meta(hold.to_meta())
    np.testing.assert_array_equal(same.K, hold.K)
    np.testing.assert_array_equal(same.S, hold.S)
    with pytest.raises(ValueError, match="rho_in"):
        LQRHold(hold.K, hold.S, 10.0, 5.0)
