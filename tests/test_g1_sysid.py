"""Finger SysID of the G1 hands (issue 7, VIRAL §4.1): apply(), recovery of the rig's hand, bad records."""

import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from dexray.assets.g1.hand_dynamics import RIG_HAND, HandDynamics, HandIndex, apply, nominal_hand
from dexray.assets.g1.layout import HAND_JOINT_NAMES
from dexray.assets.g1.scene import SceneConfig, build_scene
from dexray.cluster.errors import UserError
from dexray.cluster.g1_sysid import ENCODER_NOISE, Bench, Record, primitive_targets, run_sysid

DEXRAY = str(Path(sys.executable).parent / "dexray")
FIELDS = ("dof_armature", "dof_damping", "dof_frictionloss", "actuator_gainprm", "actuator_biasprm")


def test_apply_round_trip_on_the_training_scene(tmp_path):
    m = build_scene(SceneConfig(seed=0)).model
    before = {k: getattr(m, k).copy() for k in (*FIELDS, "dof_invweight0")}
    nominal = HandDynamics.from_model(m)
    # servo kv comes from the compiler's critical damping at qpos0: equal to ~1e-6 across models
    np.testing.assert_allclose(nominal.array(), nominal_hand().array(), rtol=1e-5)

    apply(m, RIG_HAND)
    np.testing.assert_allclose(HandDynamics.from_model(m).array(), RIG_HAND.array(), rtol=1e-12)
    fingers = set(HandIndex.of(m).dof.ravel().tolist())
    for k in ("dof_armature", "dof_damping"):
        assert set(np.flatnonzero(getattr(m, k) != before[k]).tolist()) == fingers, k
    finger_dofs = sorted(fingers)  # mj_setConst refreshed the constraint weights of the heavier fingers
    assert np.all(m.dof_invweight0[finger_dofs] < 0.5 * before["dof_invweight0"][finger_dofs])

    apply(m, nominal)
    for k, v in before.items():
        np.testing.assert_allclose(getattr(m, k), v, rtol=1e-9, atol=1e-12, err_msg=k)

    data = mujoco.MjData(m)  # applying to a running sim keeps its state (mj_setConst works at qpos0)
    data.qpos[7:] += 0.05
    data.qvel[:] = 0.1
    q, v = data.qpos.copy(), data.qvel.copy()
    apply(m, RIG_HAND, data)
    np.testing.assert_array_equal(data.qpos, q)
    np.testing.assert_array_equal(data.qvel, v)

    loaded = HandDynamics.load(RIG_HAND.save(tmp_path / "hand.json", extra={"note": 1}))
    np.testing.assert_array_equal(loaded.array(), RIG_HAND.array())


def test_bench_has_the_training_scene_hands_and_the_rig_differs():
    """The fit's model carries the same finger dynamics as the training scene; the rig's hand does not."""
    bench = Bench("free")
    np.testing.assert_allclose(
        HandDynamics.from_model(bench.model).array(), nominal_hand().array(), rtol=1e-5
    )
    ratio = RIG_HAND.array()[:, :2] / nominal_hand().array()[:, :2]
    assert np.all(ratio[:, 0] >= 2.0) and np.all(ratio[:, 1] <= 0.75)  # heavier rotor, softer servo
    assert np.all(RIG_HAND.array()[:, 2] > 0.05) and np.all(nominal_hand().array()[:, 2] == 0.0)


def test_the_env_trains_on_a_fitted_hand(tmp_path):
    """`hand_dynamics` puts a saved fit (or the rig's hand) into the teacher env's fingers."""
    from dexray.actors.envs.g1_placepick import G1PlacePickEnv

    fitted = RIG_HAND.scaled(armature=0.9)
    path = fitted.save(tmp_path / "hand_dynamics.json")
    for spec, expected in ((str(path), fitted), ("rig", RIG_HAND)):
        env = G1PlacePickEnv(hand_dynamics=spec)
        got = HandDynamics.from_model(env.model).array()
        np.testing.assert_allclose(got, expected.array(), rtol=1e-9)
        assert not np.allclose(got, nominal_hand().array())
        env.close()


def test_fit_recovers_the_rig_hand(tmp_path):
    """Free-air grasp–release: every fitted value within 5 % (measured ≤ 1.7 %), RMSE down ≥ 20×
    (measured 0.128 → 0.0020 rad) to within 1.5× the encoder noise."""
    s = run_sysid(tmp_path, fixtures=("free",), seed=0)
    assert s["max_rel_error"] < 0.05, s["fitted_over_rig"]
    assert s["rmse_after_rad"] < s["rmse_before_rad"] / 20.0
    assert s["rmse_after_rad"] < 1.5 * ENCODER_NOISE
    fitted = HandDynamics.load(tmp_path / "hand_dynamics.json")
    rel = np.abs(fitted.array()[:, :3] / RIG_HAND.array()[:, :3] - 1.0)  # armature, stiffness, damping
    assert rel.max() == pytest.approx(s["max_rel_error"])
    assert (tmp_path / "sysid.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rec = Record.load(tmp_path / "record.npz")
    assert rec.fixtures == ["free"] and rec.q[0].shape == primitive_targets().shape


def _npz(path, **arrays):
    np.savez(path, **arrays)
    return path


def test_malformed_records_are_one_line_user_errors(tmp_path):
    good = dict(
        format=np.array("dexray-g1-hand-record/1"),
        joint_names=np.array(HAND_JOINT_NAMES),
        dt=np.array(0.004),
        fixtures=np.array(["free"]),
        target_0=np.zeros((50, 14)),
        q_0=np.zeros((50, 14)),
    )
    Record.load(_npz(tmp_path / "ok.npz", **good))
    cases = {
        "format is": dict(good, format=np.array("something/1")),
        "equal shape": dict(good, q_0=np.zeros((50, 13))),
        "HAND_JOINT_NAMES order": dict(good, joint_names=np.array(HAND_JOINT_NAMES[::-1])),
        "finite samples": dict(good, q_0=np.full((50, 14), np.nan)),
        "fixtures in": dict(good, fixtures=np.array(["moon"])),
    }
    for message, arrays in cases.items():
        with pytest.raises(UserError, match=message):
            Record.load(_npz(tmp_path / "bad.npz", **arrays))
    with pytest.raises(UserError, match="not a multiple of the sim timestep"):
        rec = Record.load(_npz(tmp_path / "odd.npz", **dict(good, dt=np.array(0.005))))
        Bench("free").simulate(nominal_hand(), rec.targets[0], rec.q[0][0], rec.dt)

    text = tmp_path / "log.npz"
    text.write_text("t,q\n0,0\n")
    out = subprocess.run(
        [DEXRAY, "g1", "sysid", "--record", str(text), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: cannot read hand record"), out.stderr


@pytest.mark.slow
def test_fitting_friction_recovers_a_rig_with_unmodelled_friction(tmp_path):
    """Rig with twice the dry friction: the 3-value fit is biased (measured ≤ 33 % off with both fixtures),
    fitting friction too recovers all four values within 5 % (measured ≤ 0.8 % with both fixtures) at the
    noise floor."""
    s = run_sysid(tmp_path, fixtures=("free",), rig_friction=2.0, fit_friction=True)
    assert s["fitted"] == ["armature", "stiffness", "damping", "frictionloss"]
    assert s["max_rel_error"] < 0.05, s["fitted_over_rig"]
    assert s["rmse_after_rad"] < 1.5 * ENCODER_NOISE
