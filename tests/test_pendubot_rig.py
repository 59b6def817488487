"""The simulated LW-RCP pendubot: physics and actuator path, the plant's safety, a real HIL run over Zenoh."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
import zenoh
from scipy.linalg import expm, solve_discrete_are

from dexray.actors.envs.pendubot_dynamics import (
    OBS_NAMES,
    AccelParams,
    accel_derivative,
    rk4_step,
    target_state,
    wrap_angle,
)
from dexray.actors.hardware.node_process import NodeProcess
from dexray.actors.hardware.pendubot_controller import load_controller
from dexray.actors.hardware.pendubot_keys import PendubotKeys
from dexray.actors.hardware.pendubot_metrics import Timeline, scenario_metrics
from dexray.actors.hardware.pendubot_physics import PendubotRigPhysics, RigGap
from dexray.actors.hardware.pendubot_plant import PendubotPlantNode, PlantConfig
from dexray.actors.hardware.pendubot_rig import run_hil_scenario
from dexray.cluster.bus import Hub, Inbox, open_session
from dexray.cluster.codecs import Command, EncoderState, MotorStatus, Push
from dexray.cluster.errors import UserError
from dexray.cluster.recorder import list_channels, read_channel


class UprightLQR:
    """Discrete LQR on the seed's acceleration model, linearised at each upright target (test controller).

    The rig's gap (link-2 Coulomb friction, the PI speed loop) leaves the LQR a small θ1 limit cycle;
    weighting θ1 and ω1 heavily keeps it tight. On the offline rig (seeds 0–59, 4 and 8 ms transport)
    the scenario below gave a worst θ1 hold error of 0.076 rad and 120/120 push recoveries with these
    weights, against 0.099 rad and 56/60 with q = (100, 10, 1, 1); a real-time CI run of the latter
    once ended at 0.113 rad.
    """

    def __init__(self, taus=(-math.pi / 6, 0.0, math.pi / 6), dt=0.01, q=(1000.0, 10.0, 10.0, 1.0), r=0.02):
        p, eps, self.taus, gains = AccelParams(), 1e-6, np.asarray(taus), []
        for tau in taus:
            x0 = target_state(tau)
            f = [
                accel_derivative(x0 + eps * e, 0.0, p) - accel_derivative(x0 - eps * e, 0.0, p)
                for e in np.eye(4)
            ]
            A = np.stack(f, axis=1) / (2 * eps)
            B = ((accel_derivative(x0, eps, p) - accel_derivative(x0, -eps, p)) / (2 * eps))[:, None]
            M = expm(np.block([[A, B], [np.zeros((1, 5))]]) * dt)
            Ad, Bd = M[:4, :4], M[:4, 4:]
            P = solve_discrete_are(Ad, Bd, np.diag(q), np.array([[r]]))
            gains.append(np.linalg.solve(r + Bd.T @ P @ Bd, Bd.T @ P @ Ad)[0])
        self.K = np.asarray(gains)

    def reset(self, n: int) -> None:
        pass

    def __call__(self, x: np.ndarray, target: np.ndarray) -> np.ndarray:
        target = np.asarray(target, dtype=float)
        i = np.abs(self.taus[None, :] - target[:, None]).argmin(axis=1)
        e = np.asarray(x, dtype=float) - np.stack([target, -target, 0 * target, 0 * target], axis=1)
        e[:, :2] = wrap_angle(e[:, :2])
        return np.clip(-(self.K[i] * e).sum(axis=1), -100.0, 100.0)


# --- physics, no bus --------------------------------------------------------------------------------------


def test_ideal_gap_is_the_seed_model():
    """With no gap the rig integrates exactly the acceleration model the policy was trained on."""
    rng = np.random.default_rng(0)
    physics = PendubotRigPhysics(RigGap.ideal(), [0.3, -0.2, 0.5, -0.1], 1e-3)
    x = np.array([0.3, -0.2, 0.5, -0.1])
    for u in np.repeat(rng.uniform(-100, 100, 30), 10):
        physics.step(u)
        x = rk4_step(accel_derivative, x, u, 1e-3, AccelParams())
    np.testing.assert_allclose(physics.x, x, atol=1e-9)


def test_speed_loop_makes_link1_follow_u():
    """u → ∫ → PI speed loop → torque-limited motor → full two-link model: θ̈1 ≈ u (the seed's premise)."""
    rng = np.random.default_rng(1)
    physics = PendubotRigPhysics(RigGap(coulomb2=0.0), [math.pi, 0.0, 0.0, 0.0], 1e-3)
    x = np.array([math.pi, 0.0, 0.0, 0.0])
    speed_err, saturated = [], 0
    for u in np.repeat(rng.uniform(-100, 100, 100), 10):  # a new u every 10 ms, as the controller sends
        physics.step(u)
        x = rk4_step(accel_derivative, x, u, 1e-3, AccelParams())
        speed_err.append(physics.x[2] - x[2])
        saturated += physics.saturated
    assert saturated == 0
    assert np.abs(speed_err).max() < 0.5  # rad/s, against speed swings of ~10 rad/s
    assert abs(physics.x[0] - x[0]) < 0.01 and abs(physics.x[1] - x[1]) < 0.05


def test_encoders_quantise_and_filter():
    physics = PendubotRigPhysics(RigGap(velocity_noise=0.0), [0.123456, -0.5, 0.0, 0.0], 1e-3)
    q = 2 * math.pi / 4096
    th1, th2, w1, w2 = physics.measure()
    assert th1 / q == pytest.approx(round(th1 / q)) and th2 / q == pytest.approx(round(th2 / q))
    assert abs(th1 - 0.123456) <= q / 2
    for _ in range(200):  # link 1 spun at a constant 5 rad/s (ideal actuator): the estimate converges
        physics.x[2], physics.x[3] = 5.0, 0.0
        physics.x[0] += 5.0 * 1e-3
        _, _, w1, w2 = physics.measure()
    assert w1 == pytest.approx(5.0, abs=0.2) and abs(w2) < 0.2


def test_scenario_metrics_on_a_synthetic_run():
    tl = Timeline(targets_deg=((0.0, 0.0), (4.0, -30.0)), push_at_s=6.0, end_s=9.0, settle_s=0.5, hold_s=1.0)
    t = np.arange(0, 9.0, 0.001)
    tau = np.where(t < 4.0, 0.0, -math.pi / 6)
    x = np.zeros((len(t), 4))
    x[:, 0] = np.where(t < 1.5, math.pi, tau + 0.02)  # up at 1.5 s, 0.02 rad off in θ1
    x[:, 1] = -x[:, 0] + 0.01  # link 2 0.01 rad off vertical
    fallen = (t >= 6.0) & (t < 7.2)
    x[fallen, 1] += 2.0  # knocked over by the push, back up at 7.2 s
    m = scenario_metrics(t, x, tl, 9.0)
    assert m["swingup_time_s"] == pytest.approx(1.5, abs=0.002)
    assert m["hold_error_theta1_rad"] == pytest.approx(0.02, abs=1e-6)
    assert m["hold_error_theta1_plus_theta2_rad"] == pytest.approx(0.01, abs=1e-6)
    assert m["hold_error_rad"] == pytest.approx(0.02, abs=1e-6)
    assert [p["target_deg"] for p in m["hold_error_by_target"]] == [0.0, -30.0]
    assert m["hold_error_by_target"][1]["end_s"] == 6.0  # scoring stops at the push
    assert m["recovered"] and m["recovery_time_s"] == pytest.approx(1.2, abs=0.002)


def test_controller_loads_a_policy_bundle(tmp_path):
    from dexray.learners.bundle import PolicyBundle

    rng = np.random.default_rng(0)
    layers = [
        (rng.normal(size=(7, 8)).astype(np.float32), np.zeros(8)),
        (rng.normal(size=(8, 2)), np.zeros(2)),
    ]
    bundle = PolicyBundle(layers, OBS_NAMES, ["u"], np.array([-100.0]), np.array([100.0]))
    bundle.meta["observation"] = "pendubot"
    path = bundle.save(tmp_path / "policy.npz")
    controller = load_controller(str(path))
    controller.reset(1)
    u = controller(np.array([[math.pi, 0.0, 0.0, 0.0]]), np.array([0.0]))
    assert u.shape == (1,) and np.all(np.abs(u) <= 100.0)
    with pytest.raises(UserError):
        run_hil_scenario(str(tmp_path / "missing.npz"), seconds=1.0)
    with pytest.raises(UserError):
        run_hil_scenario(object(), seconds=1.0)
    (tmp_path / "broken.npz").write_bytes(b"not a bundle")
    with pytest.raises(UserError):
        run_hil_scenario(str(tmp_path / "broken.npz"), seconds=1.0)
    with pytest.raises(UserError):
        run_hil_scenario(UprightLQR(), seconds=1.0, record=tmp_path)


# --- the plant node over the bus ---------------------------------------------------------------------------


def _command(seq: int, u: float) -> bytes:
    now = time.time_ns()
    return Command.codec.encode(Command(seq, now, u, 0, now, 0.0, 1.0))


def test_plant_drops_bad_commands_and_watchdog_stops_the_motor():
    """Garbage and replayed commands are counted and never applied; the plant keeps its rate; when valid
    commands stop (garbage still arriving) the watchdog trips and the speed loop brings link 1 to rest."""
    keys = PendubotKeys("wd")
    rate = 2000.0
    bad = [b"garbage", b"\x00\xff", b'{"seq": 1}', json.dumps({"u": "fast"}).encode()]
    with Hub() as hub:
        plant = NodeProcess(PendubotPlantNode(PlantConfig(rig="wd", rate_hz=rate)), hub.endpoint).start()
        session = open_session(hub.endpoint)
        try:
            statuses: list[MotorStatus] = []
            status_in = Inbox(MotorStatus.codec, lambda m, _r: statuses.append(m)).subscribe(
                session, keys.status
            )
            states = Inbox(EncoderState.codec).subscribe(session, keys.state)
            pub = session.declare_publisher(
                keys.command,
                encoding=zenoh.Encoding(Command.codec.bus_encoding),
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            plant.wait_ready()
            time.sleep(0.3)
            plant.go()
            t0 = time.monotonic()
            push = Push(0, time.time_ns(), 1e300, 1e-3)  # absurd but finite: clipped, never a NaN state
            session.put(keys.push, Push.codec.encode(push), encoding=Push.codec.bus_encoding)
            n_bad = n_old = 0
            for i in range(
                40
            ):  # 0.4 s of u = +20 rad/s², with garbage and replays of old seqs carrying u = −100
                pub.put(_command(100 + i, 20.0))
                if i % 4 == 1:
                    pub.put(bad[i % len(bad)])
                    n_bad += 1
                if i % 4 == 3:
                    pub.put(_command(100 + i - 2, -100.0))
                    n_old += 1
                time.sleep(0.01)
            n_before_stop = len(statuses)
            for i in range(50):  # then only garbage: it must not keep the watchdog happy
                pub.put(bad[i % len(bad)])
                n_bad += 1
                time.sleep(0.01)
            elapsed = time.monotonic() - t0
            stats = plant.stop()
            time.sleep(0.1)
        finally:
            session.close()
    cmd = stats["cmd_inbox"]
    assert cmd["accepted"] == 40 and cmd["malformed"] == n_bad and cmd["out_of_order"] == n_old
    assert stats["commands_applied"] == 40 and stats["pushes_applied"] == 1
    assert all(s.u_applied in (0.0, 20.0) for s in statuses)  # a replayed −100 was never applied
    assert max(s.speed_ref for s in statuses[:n_before_stop]) > 4.0  # the valid commands were
    assert stats["watchdog_trips"] >= 1 and stats["watchdog_tripped_at_end"]
    assert statuses[-1].watchdog_tripped and statuses[-1].cmd_malformed == n_bad
    assert abs(stats["final_speed_ref"]) < 0.05 and abs(stats["final_state"][2]) < 0.5
    assert stats["steps"] >= 0.9 * rate * elapsed  # never stalled by the bad input
    assert states.accepted >= 0.8 * stats["steps"] and states.malformed == 0
    assert status_in.malformed == 0
    print(
        f"\nplant @ {rate:.0f} Hz: {stats['steps']} steps, missed deadlines {stats['missed_deadlines']}, "
        f"lateness p99 {stats['lateness_p99_us']:.0f} us, max {stats['lateness_max_us']:.0f} us"
    )


# --- the whole rig ----------------------------------------------------------------------------------------


def test_lqr_holds_the_rig_upright_over_the_bus(tmp_path):
    """Plant, controller and operator as separate processes on loopback Zenoh, with the default gap."""
    timeline = Timeline(
        x0=(0.1, -0.05, 0.0, 0.0),
        targets_deg=((0.0, 0.0), (2.0, -30.0)),
        push_at_s=3.5,
        push_torque_nm=0.05,  # knocks θ1 about 0.3 rad off; the LQR catches it within ~0.7 s
        # the LQR needs ~0.7 s to catch the push and recovery counts after 1 s up; on the offline rig
        # (the same physics, seeds 0–19) an end at 6.5 s recovered 19/20 times, at 7.5 s 20/20, and on
        # the real-time rig an end at 7.5 s failed 1 of 4 CI runs (late ticks), so it ends at 8.5 s
        end_s=8.5,
        settle_s=0.7,
    )
    out = run_hil_scenario(UprightLQR(), record=tmp_path / "hil.mcap", timeline=timeline, seed=3)
    print(
        f"\nHIL (LQR): hold {out['hold_error_rad']}, latency p50 {out['cmd_latency_p50_ms']:.2f} ms "
        f"p99 {out['cmd_latency_p99_ms']:.2f} ms,"
        f" missed deadlines {out['missed_deadlines']}/{out['plant_steps']},"
        f" lateness p99 {out['plant_lateness_p99_us']:.0f} us,"
        f" controller missed {out['controller_missed_cycles']}, "
        f"watchdog trips {out['watchdog_trips']}, lost {out['lost']}"
    )
    assert out["swingup_time_s"] is not None and out["swingup_time_s"] < 1.5
    assert [p["target_deg"] for p in out["hold_error_by_target"]] == [0.0, -30.0]
    for phase in out["hold_error_by_target"]:
        assert phase["theta1"] < 0.1 and phase["theta1_plus_theta2"] < 0.05, phase
    assert out["recovered"] and out["pushes"] == 1
    truth = out["truth"]
    assert np.abs(wrap_angle(truth[:, 1] + truth[:, 2])).max() < 0.3  # link 2 never left the top
    assert 0 < out["cmd_latency_p50_ms"] <= out["cmd_latency_p99_ms"] < 200
    assert out["malformed"] == 0 and out["out_of_order"] == 0
    assert out["rates"]["states_per_s"] > 800 and out["rates"]["commands_per_s"] > 80
    assert isinstance(out["missed_deadlines"], int)

    channels = list_channels(out["record"])
    keys = PendubotKeys()
    assert set(channels) == {keys.state, keys.command, keys.target, keys.push, keys.status}
    assert all(
        c["schema_encoding"] == "jsonschema" and c["message_encoding"] == "json" for c in channels.values()
    )
    state = read_channel(out["record"], keys.state)
    assert len(state["seq"]) >= 0.8 * out["plant"]["states_published"] and np.all(np.diff(state["seq"]) > 0)
    commands = read_channel(out["record"], keys.command)
    assert np.all(np.abs(commands["u"]) <= 100.0) and np.all(np.diff(commands["seq"]) > 0)


def test_offline_scenario_scores_the_baseline_like_the_rig():
    """The in-process replica of the full scenario: ideal gap ≈ the seed model, default gap ≈ the HIL run.

    Tolerances: the energy+LQR baseline's HIL runs (default gap) score hold_error 0.04–0.06 rad with
    recovery, and the replica 0.04–0.057 over seeds; with no gap its LQR holds to under 0.02 rad.
    """
    from dexray.actors.hardware.pendubot_offline import run_offline_scenario
    from dexray.planners.pendubot_control import EnergyLQRAccel

    ideal = run_offline_scenario(EnergyLQRAccel(), RigGap.ideal(), latency_s=0.001)
    assert ideal["swingup_time_s"] < 3.0 and ideal["recovered"] and ideal["hold_error_rad"] < 0.02
    assert [p["target_deg"] for p in ideal["hold_error_by_target"]] == [0.0, -30.0, 30.0, 0.0]
    rig = run_offline_scenario(EnergyLQRAccel(), RigGap(), seed=0)
    assert rig["swingup_time_s"] < 4.0 and rig["recovered"]
    assert 0.02 < rig["hold_error_rad"] < 0.1  # the gap (Coulomb friction on link 2 above all) costs accuracy
    assert rig["measured"].shape == (23_000, 5)
    again = run_offline_scenario(EnergyLQRAccel(), RigGap(), seed=0)
    assert again["hold_error_rad"] == rig["hold_error_rad"]  # deterministic for a seed
