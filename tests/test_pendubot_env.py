"""Pendubot envs: backend agreement, spaces, episode ends, reward, vector ≡ single, domain randomisation."""

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from dexray.actors.envs import register_envs
from dexray.actors.envs.pendubot import (
    AccelReward,
    DomainRandomization,
    PendubotEnv,
    PendubotTorqueEnv,
    PendubotTorqueVecEnv,
    PendubotVecEnv,
    TorqueReward,
)
from dexray.actors.envs.pendubot_dynamics import (
    AccelParams,
    TorqueParams,
    accel_derivative,
    accel_rk4,
    rk4_step,
    target_state,
    torque_derivative,
    torque_rk4,
)
from dexray.cluster.errors import UserError

TARGETS = (-np.pi / 6, 0.0, np.pi / 6)


def _rollout(env, x0, us):
    env.reset(seed=0, options={"state": x0, "target": 0.0})
    out = []
    for u in us:
        env.step([u])
        out.append(env.state)
    return np.array(out)


@pytest.mark.parametrize(
    ("cls", "umax"), [(PendubotEnv, 100.0), (PendubotTorqueEnv, 6.0)], ids=["accel", "torque"]
)
def test_mujoco_matches_analytic_open_loop(cls, umax):
    rng = np.random.default_rng(0)
    sequences = [0.6 * umax * np.sin(0.05 * np.arange(300)), np.repeat(rng.uniform(-0.5, 0.5, 15) * umax, 20)]
    for us in sequences:
        for x0 in ([np.pi, 0.0, 0.0, 0.0], [0.05, -0.05, 0.0, 0.0]):
            a = _rollout(cls(backend="analytic"), x0, us)
            m = _rollout(cls(backend="mujoco"), x0, us)
            assert np.ptp(a[:, 1]) > 1.0  # the sequences really swing link 2
            assert np.abs(a[:, :2] - m[:, :2]).max() < 1e-4
            assert np.abs(a[:, 2:] - m[:, 2:]).max() < 1e-3


def test_fused_integrators_match_reference_rk4():
    rng = np.random.default_rng(1)
    x, u = rng.normal(size=(8, 4)) * 2, rng.normal(size=8) * 40
    pa = AccelParams(c=1e-4, coulomb=1e-3)
    ref = x
    for _ in range(10):
        ref = rk4_step(accel_derivative, ref, u, 1e-3, pa)
    np.testing.assert_allclose(accel_rk4(x, u, 1e-3, pa, 10), ref, atol=1e-12)
    pt = TorqueParams(Ir=5e-5, b1=0.05, b2=-0.03, cf1=0.1, cf2=0.05)
    tau2 = rng.normal(size=8)
    ref = x
    for _ in range(5):
        ref = rk4_step(lambda x, u, p: torque_derivative(x, u, p, tau2), ref, u / 10, 2e-3, pt)
    np.testing.assert_allclose(torque_rk4(x, u / 10, 2e-3, pt, 5, tau2), ref, atol=1e-12)


def test_spaces_and_registration():
    register_envs()  # a second registration is a no-op
    env = gym.make("dexray/Pendubot-v0")
    assert env.observation_space.shape == (7,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (1,)
    assert env.action_space.low[0] == -100.0 and env.action_space.high[0] == 100.0
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert obs[6] in np.float32(TARGETS)
    tenv = gym.make("dexray/PendubotTorque-v0")
    assert tenv.action_space.high[0] == 6.0 and tenv.observation_space == env.observation_space
    obs, _ = tenv.reset(seed=3)
    assert obs[6] == 0.0 and tenv.observation_space.contains(obs)
    venv = gym.make_vec("dexray/Pendubot-v0", num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(venv.unwrapped, PendubotVecEnv)
    assert venv.observation_space.shape == (3, 7) and venv.action_space.shape == (3, 1)
    tvec = gym.make_vec("dexray/PendubotTorque-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(tvec.unwrapped, PendubotTorqueVecEnv)


def test_termination_and_truncation():
    env = PendubotEnv(max_episode_steps=1000)
    env.reset(seed=0, options={"state": [0.0, 0.0, 24.6, 0.0], "target": 0.0})
    _, _, term, trunc, info = env.step([0.0])  # θ̇1 stays 24.6
    assert not term and not trunc and info == {}
    _, _, term, trunc, info = env.step([100.0])  # +1 rad/s in 10 ms
    assert term and not trunc
    assert info["metrics"]["terminated"] and info["metrics"]["length"] == 2
    env.reset(seed=0, options={"target": 0.0})
    for k in range(1000):
        _, _, term, trunc, info = env.step([0.0])
        assert not term
        assert trunc == (k == 999)
    m = info["metrics"]
    assert m["length"] == 1000 and not m["success"] and np.isnan(m["swingup_time"])
    assert m["final_error"] > 2.0  # still hanging
    tenv = PendubotTorqueEnv()
    tenv.reset(seed=0, options={"state": [np.pi, 0.0, 0.0, 20.0]})
    assert tenv.step([0.0])[2] is False
    tenv.reset(seed=0, options={"state": [np.pi, 0.0, 0.0, 40.0]})
    assert tenv.step([0.0])[2] is True


def test_reward_bounds_and_peak():
    rng = np.random.default_rng(2)
    env = PendubotEnv()
    for tau in TARGETS:
        env.reset(seed=1, options={"state": target_state(tau), "target": tau})
        _, r, *_ = env.step([0.0])
        assert r == pytest.approx(1.0, abs=1e-12)  # an equilibrium: it stays put
        for _ in range(20):
            x0 = rng.uniform([-np.pi, -np.pi, -20, -30], [np.pi, np.pi, 20, 30])
            env.reset(options={"state": x0, "target": tau})
            _, r, *_ = env.step(rng.uniform(-100, 100, 1))
            assert 0.0 <= r < 1.0
    task = env.task
    x = rng.normal(size=(500, 4)) * [3, 3, 10, 10]
    r = task.reward(x, x, rng.uniform(-100, 100, 500), 0, rng.choice(TARGETS, 500))
    assert r.min() >= 0.0 and r.max() <= 1.0


def test_printed_reward_form_peaks_off_equilibrium():
    corrected, printed = PendubotEnv(), PendubotEnv(reward_form="printed")
    tau = np.pi / 6
    eq, off = target_state(tau), np.array([tau, tau, 0.0, 0.0])  # printed peak: θ2 = +τ
    for env, at_eq, at_off in ((corrected, 1.0, 0.75), (printed, 0.75, 1.0)):
        assert env.task.reward(eq[None], eq[None], np.zeros(1), 0, np.array([tau]))[0] == pytest.approx(at_eq)
        assert env.task.reward(off[None], off[None], np.zeros(1), 0, np.array([tau]))[0] == pytest.approx(
            at_off
        )
    x = np.random.default_rng(0).normal(size=(50, 4))
    zero = np.zeros(50)
    np.testing.assert_allclose(
        corrected.task.reward(x, x, zero, 0, zero), printed.task.reward(x, x, zero, 0, zero)
    )
    with pytest.raises(UserError):
        PendubotEnv(reward_form="typo")


def test_accel_reward_terms_price_link1_error_and_chatter():
    seed, sharp = PendubotEnv(), PendubotEnv(accel_reward=AccelReward(theta1_weight=3.0, rate_weight=0.3))
    tau = np.pi / 6
    eq = target_state(tau)[None]
    off = eq + [[0.2, 0.0, 0.0, 0.0]]  # link 1 off by 0.2 rad, θ2 (the seed's relative angle) on target
    zero, target = np.zeros(1), np.array([tau])
    assert sharp.task.reward(eq, eq, zero, zero, target)[0] == pytest.approx(1.0)
    r_seed = seed.task.reward(off, off, zero, zero, target)[0]
    r_sharp = sharp.task.reward(off, off, zero, zero, target)[0]
    assert r_seed == pytest.approx(0.5 + 0.5 * np.cos(0.2))  # the seed's factor: 0.990
    assert r_sharp == pytest.approx(r_seed * np.exp(-3.0 * 0.2))
    # bang-bang from −100 to +100 costs exp(−0.3·2) on top of the |u| term
    u, u_prev = np.array([100.0]), np.array([-100.0])
    ratio = sharp.task.reward(eq, eq, u, u_prev, target) / seed.task.reward(eq, eq, u, u_prev, target)
    assert ratio[0] == pytest.approx(np.exp(-0.6))


def test_torque_still_bonus_pays_for_balancing_not_for_wobbling_at_the_top():
    """TorqueReward.still: +still inside the battery's v2 success region only (both earn the height bonus)."""
    plain, still = PendubotTorqueEnv(), PendubotTorqueEnv(torque_reward=TorqueReward(still=2.0))
    upright = np.zeros((1, 4))
    wobble = np.array([[0.4, -0.4, 0.0, 2.0]])  # tip still above 0.9 (l1 + l2), link 1 off and moving
    edge = np.array([[0.34, -0.34, 0.99, -0.99]])  # just inside (0.35, 0.35, 1, 1)
    zero = np.zeros(1)
    for x, extra in ((upright, 2.0), (wobble, 0.0), (edge, 2.0)):
        r0 = plain.task.reward(x, x, zero, zero, zero)[0]
        r1 = still.task.reward(x, x, zero, zero, zero)[0]
        assert r1 - r0 == pytest.approx(extra), x
    assert plain.task.at_goal(wobble, zero, 0.1)[0]  # the height test alone cannot tell the two apart


def test_set_target_online():
    env = PendubotEnv(target=0.0)
    obs, _ = env.reset(seed=0)
    assert obs[6] == 0.0
    env.set_target(-np.pi / 6)
    obs, *_ = env.step([0.0])
    assert obs[6] == np.float32(-np.pi / 6)
    with pytest.raises(UserError):
        env.set_target(1.0)
    with pytest.raises(UserError):
        PendubotTorqueEnv().set_target(np.pi / 6)


DR = DomainRandomization(
    scale={"m2": (0.8, 1.2), "l2": (0.9, 1.1)},
    add={"c": (0.0, 1e-4), "coulomb": (0.0, 1e-3)},
    latency_steps=(0, 2),
    obs_noise=(0.01, 0.01, 0.05, 0.05),
)


@pytest.mark.parametrize("dr", [None, DR], ids=["nominal", "randomised"])
def test_vector_env_matches_single_envs(dr):
    n, steps, horizon = 3, 70, 25  # several episodes each, with next-step autoreset
    venv = PendubotVecEnv(n, domain_randomization=dr, max_episode_steps=horizon)
    singles = [PendubotEnv(domain_randomization=dr, max_episode_steps=horizon) for _ in range(n)]
    vobs, _ = venv.reset(seed=10)
    sobs = np.stack([e.reset(seed=10 + i)[0] for i, e in enumerate(singles)])
    np.testing.assert_array_equal(vobs, sobs)
    rng = np.random.default_rng(0)
    pending = np.zeros(n, dtype=bool)
    ends = 0
    for _ in range(steps):
        a = rng.uniform(-100, 100, (n, 1)).astype(np.float32)
        vobs, vr, vterm, vtrunc, vinfo = venv.step(a)
        for i, e in enumerate(singles):
            if pending[i]:
                obs, _ = e.reset()
                r, term, trunc, info = 0.0, False, False, {}
            else:
                obs, r, term, trunc, info = e.step(a[i])
            np.testing.assert_array_equal(vobs[i], obs)
            assert vr[i] == r and vterm[i] == term and vtrunc[i] == trunc
            if "metrics" in info:
                ends += 1
                assert vinfo["_metrics"][i]
                for k, v in info["metrics"].items():
                    np.testing.assert_array_equal(vinfo["metrics"][k][i], v)
            else:
                assert "_metrics" not in vinfo or not vinfo["_metrics"][i]
            pending[i] = term or trunc
    assert ends >= n * 2


def test_same_step_autoreset_reports_final_obs():
    venv = PendubotTorqueVecEnv(2, autoreset_mode="SameStep", max_episode_steps=5)
    single = PendubotTorqueEnv(max_episode_steps=5)
    venv.reset(seed=4)
    single.reset(seed=4)
    total = np.zeros(2)
    for _ in range(5):
        obs, reward, _, trunc, info = venv.step(np.ones((2, 1)))
        total += reward
        sobs, *_ = single.step([1.0])
    assert trunc.all() and info["_final_obs"].all()
    np.testing.assert_array_equal(info["final_obs"][0], sobs)
    np.testing.assert_array_equal(obs[0], single.reset()[0])
    metrics = info["final_info"]["metrics"]
    assert metrics["length"].tolist() == [5, 5] and "tau_cost" in metrics
    # the finished episodes' statistics, not the fresh ones the autoreset just started
    np.testing.assert_allclose(metrics["return"], total)
    assert (metrics["tau_cost"] > 0).all()


def test_domain_randomisation_is_seeded():
    def draw(seed):
        env = PendubotEnv(domain_randomization=DR)
        env.reset(seed=seed)
        b = env.unwrapped._batch
        return np.array([b._par[k][0] for k in ("m2", "l2", "c", "coulomb")]), int(b.latency[0])

    (p1, l1), (p2, l2), (p3, _) = draw(7), draw(7), draw(8)
    np.testing.assert_array_equal(p1, p2)
    assert l1 == l2 and not np.allclose(p1, p3)
    base = AccelParams()
    assert 0.8 * base.m2 <= p1[0] <= 1.2 * base.m2 and 0.0 <= p1[3] <= 1e-3
    nominal = PendubotEnv()
    nominal.reset(seed=7)
    assert nominal._batch._par["m2"][0] == base.m2 and nominal._batch.latency[0] == 0
    assert DomainRandomization.coerce({"latency_steps": (0, 1)}).latency_steps == (0, 1)
    assert not DomainRandomization().enabled and DomainRandomization.rig().enabled
    with pytest.raises(UserError):
        DomainRandomization.coerce({"scales": {}})
    with pytest.raises(UserError):
        PendubotEnv(domain_randomization={"scale": {"mass": (0.9, 1.1)}})


def test_latency_delays_the_applied_action():
    dr = DomainRandomization(latency_steps=(2, 2))
    env = PendubotEnv(domain_randomization=dr)
    env.reset(seed=0, options={"state": [0.0, 0.0, 0.0, 0.0], "target": 0.0})
    env.step([50.0])
    env.step([0.0])
    assert env.state[2] == 0.0  # the 50 rad/s² command has not arrived yet
    env.step([0.0])
    assert env.state[2] == pytest.approx(0.5)


RENDER_SCRIPT = """
import numpy as np
from dexray.actors.envs.pendubot import PendubotEnv
env = PendubotEnv(render_mode="rgb_array", width=64, height=48)
env.reset(seed=0)
frame = env.render()
print(frame.shape, float(frame.std()))
"""


def test_rgb_render_offscreen_with_egl():
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
    proc = subprocess.run(
        [sys.executable, "-c", RENDER_SCRIPT], env=env, capture_output=True, text=True, timeout=120
    )
    if proc.returncode != 0 and ("EGL" in proc.stderr or "OpenGL" in proc.stderr):
        pytest.skip(f"no EGL on this machine: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    shape, std = proc.stdout.strip().rsplit(" ", 1)
    assert shape == "(48, 64, 3)" and float(std) > 1.0


def test_replay_relabelling_reproduces_the_env_reward():
    from dexray.cluster.pendubot import PendubotEnvConfig, relabel_rewards

    def rollout(accel_reward):
        env = PendubotVecEnv(num_envs=8, accel_reward=accel_reward)
        rng = np.random.default_rng(3)
        obs, _ = env.reset(seed=5, options={"state": target_state(0.0)})
        rows = {"obs": [], "actions": [], "rewards": [], "next_obs": []}
        for _ in range(60):
            a = rng.uniform(-1, 1, (8, 1)).astype(np.float32)
            nxt, r, *_ = env.step(100 * a)
            for k, v in zip(rows, (obs, a, r, nxt)):
                rows[k].append(v)
            obs = nxt
        return {k: np.concatenate(v) for k, v in rows.items()}

    seed_run, sharp_run = rollout(None), rollout(AccelReward(theta1_weight=3.0))
    np.testing.assert_allclose(relabel_rewards(seed_run, PendubotEnvConfig()), seed_run["rewards"], atol=1e-5)
    relabelled = relabel_rewards(seed_run, PendubotEnvConfig(theta1_weight=3.0))
    np.testing.assert_allclose(relabelled, sharp_run["rewards"], atol=1e-5)
    assert relabelled.mean() < seed_run["rewards"].mean()
    with pytest.raises(UserError):
        relabel_rewards(seed_run, PendubotEnvConfig(rate_weight=0.3))


def test_torque_plant_at_500_hz_earns_the_100_hz_return():
    """The reward is a rate: the same 10 ms-held torque sequence at 100 and at 500 Hz gives the same states
    and the same return up to sampling one time integral 5× finer (0.5 % on this swing; 1 % allowed).
    smooth = 0: a step in u is priced per 10 ms, so it costs more at the faster rate."""
    reward = TorqueReward(smooth=0.0, still=1.0)
    slow = PendubotTorqueEnv(torque_reward=reward, reset_noise=0.0)
    fast = PendubotTorqueEnv(torque_reward=reward, reset_noise=0.0, control_hz=500)
    assert fast.task.default_steps == 5000 and slow.task.default_steps == 1000
    slow.reset(seed=0)
    fast.reset(seed=0)
    u = 4.0 * np.sin(np.linspace(0.0, 12.0, 300))
    r_slow = sum(slow.step([a])[1] for a in u)
    r_fast = sum(fast.step([a])[1] for a in np.repeat(u, 5))
    np.testing.assert_allclose(fast.state, slow.state, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r_fast, r_slow, rtol=0.01)
    with pytest.raises(UserError, match="control_hz"):
        PendubotTorqueEnv(control_hz=300)


def test_a_500_hz_config_keeps_the_latency_in_seconds():
    from dexray.cluster.pendubot import PendubotEnvConfig

    kw = PendubotEnvConfig(plant="c1-torque", randomize="leaderboard", control_hz=500).env_kwargs()
    assert kw["control_hz"] == 500
    assert kw["domain_randomization"].latency_steps == (0, 10)  # 0–20 ms, as (0, 2) at 100 Hz
    env = gym.make("dexray/PendubotTorque-v0", control_hz=500)
    env.reset(seed=0)
    steps = 0
    while True:
        steps += 1
        *_, term, trunc, _ = env.step([0.0])
        if term or trunc:
            break
    assert trunc and steps == 5000  # a 10 s episode, ended by the env itself (no TimeLimit at 1000)
