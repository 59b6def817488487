"""The simulated piano rig: the gap, the safety layer, the bus loop with MIDI feedback, watchdog, MCAP."""

import mujoco
import numpy as np
import pytest

from dexray.actors.envs.piano import PianoEnv, ScriptedPianist
from dexray.actors.hardware.piano_controllers import OpenLoop
from dexray.actors.hardware.piano_physics import TICKS_PER_STEP, PianoGap, PianoRigPhysics, lateral_reach
from dexray.actors.hardware.piano_plant import PlantConfig
from dexray.actors.hardware.piano_rig import BudgetExceeded, PianoRig, RigConfig, RigStopped
from dexray.actors.hardware.piano_safety import FingerKinematics, SafetyConfig, SafetyLayer, interpolate
from dexray.assets.piano import hands
from dexray.assets.piano.keyboard import WHITE_KEY_HEIGHT, WHITE_PITCH
from dexray.assets.piano.scene import build_scene
from dexray.cluster.errors import UserError


@pytest.fixture(scope="module")
def scene():
    return build_scene()


@pytest.fixture(scope="module")
def scripted():
    """The scripted pianist's servo targets for Hot Cross Buns in simulation, and its sim F1."""
    env = PianoEnv(song="hot_cross_buns")
    pianist = ScriptedPianist(env.scene, env.song)
    env.reset(seed=0)
    traj, done = [], False
    while not done:
        _, _, term, trunc, info = env.step(pianist(env))
        traj.append(env.data.ctrl[env.scene.finger_ctrl].copy())
        done = term or trunc
    return env.song, np.array(traj), info["metrics"]["f1"]


def test_gap_offsets_move_the_fingertips_by_the_stated_key_widths(scene):
    gap = PianoGap(seed=3)
    keys = gap.offsets_keys()
    playing = [hands.finger_id(s, f) for s in hands.SIDES for f in ("index", "middle", "ring")]
    assert np.all((np.abs(keys[playing]) >= 0.65) & (np.abs(keys[playing]) <= 0.9))
    assert np.count_nonzero(keys) == 6
    ph = PianoRigPhysics(gap)
    wrist = ph.scene.home[:, :2].ravel()
    ph.reset(ph.scene.finger_nominal, wrist)
    for _ in range(20):
        ph.tick(ph.scene.finger_nominal, wrist)
    d = mujoco.MjData(scene.model)
    scene.reset_data(d, scene.home[:, :2])
    mujoco.mj_forward(scene.model, d)
    dy = ph.data.site_xpos[ph.scene.tip_sites, 1] - d.site_xpos[scene.tip_sites, 1]
    assert dy == pytest.approx(keys * WHITE_PITCH, abs=1e-3)
    # the encoders do not see it: the reported angles are the commanded ones
    q, _, _ = ph.measure()
    assert q[0::3] == pytest.approx(ph.scene.finger_nominal[0::3], abs=5e-3)
    assert lateral_reach("middle") == pytest.approx(0.1, abs=0.03)
    ideal = PianoGap.ideal().scene_params()
    assert ideal.hands.finger_kp == hands.HandParams().finger_kp and ideal.keys.stiffness == 2.0


def test_finger_kinematics_match_mujoco(scene):
    rng = np.random.default_rng(0)
    kin = FingerKinematics(scene)
    d = mujoco.MjData(scene.model)
    for _ in range(3):
        scene.reset_data(d, scene.home[:, :2] + rng.uniform(-0.05, 0.05, (2, 2)))
        q = np.clip(
            scene.finger_nominal + rng.uniform(-0.3, 0.3, 30),
            scene.finger_range[:, 0],
            scene.finger_range[:, 1],
        )
        d.qpos[scene.finger_qpos] = q
        mujoco.mj_forward(scene.model, d)
        wrist = (d.qpos[scene.wrist_qpos] + scene.home[:, :2]).ravel()
        assert kin.tips(q, wrist) == pytest.approx(d.site_xpos[scene.tip_sites], abs=1e-6)


def test_safety_layer_clips_bounds_projects(scene):
    layer = SafetyLayer(scene, SafetyConfig())
    wrist = scene.home[:, :2].ravel()
    q = scene.finger_nominal.copy()
    assert layer.safe(q, wrist) == pytest.approx(q) and layer.counts.joint_limit_clips == 0
    # joint limits
    bad = q.copy()
    bad[4] = 5.0
    out = layer.safe(bad, wrist)
    assert out[4] <= scene.finger_range[4, 1] and layer.counts.joint_limit_clips == 1
    # residual bound around a base
    far = q.copy()
    far[3] += 0.5
    out = layer.safe(far, wrist, base=q)
    assert out[3] == pytest.approx(q[3] + 0.15) and layer.counts.residual_clips == 1
    # planar non-penetration: a fingertip driven deep into the keyboard is lifted onto the plane
    deep = q.copy()
    deep[3 * 2 + 1] = 1.0  # right middle flex-1 far down
    z_before = layer.kin.tips(deep, wrist)[2, 2]
    out = layer.safe(deep, wrist)
    z_after = layer.kin.tips(out, wrist)[2, 2]
    plane = scene.layout.base_z + WHITE_KEY_HEIGHT - SafetyConfig().plane_depth
    assert z_before < plane - 0.004 and z_after == pytest.approx(plane, abs=2e-4)
    assert layer.counts.penetration_projections >= 1
    # self-collision: two adjacent fingertips turned into each other are pushed apart
    clash = q.copy()
    clash[3 * 1] -= 0.11  # right index towards −y (the middle finger)
    clash[3 * 2] += 0.11  # right middle towards +y
    tips = layer.kin.tips(clash, wrist)
    assert np.linalg.norm(tips[1, :2] - tips[2, :2]) < 2 * hands.FINGER_RADIUS
    out = layer.safe(clash, wrist)
    tips = layer.kin.tips(out, wrist)
    assert np.linalg.norm(tips[1, :2] - tips[2, :2]) >= 2 * hands.FINGER_RADIUS
    assert layer.counts.collision_projections >= 1
    # 80 Hz interpolation: eight commands ending on the target
    cmds = interpolate(np.zeros(3), np.array([8.0, 0.0, -8.0]))
    assert cmds.shape == (TICKS_PER_STEP, 3) and cmds[-1].tolist() == [8, 0, -8] and cmds[0, 0] == 1.0


def test_rig_plays_a_trajectory_over_the_bus_and_the_gap_costs_f1(tmp_path, scripted):
    from dexray.cluster.recorder import list_channels

    song, traj, sim_f1 = scripted
    with PianoRig(PianoGap.ideal(), record=tmp_path / "ideal.mcap") as rig:
        ideal = rig.run_episode(song, OpenLoop(traj))
        assert rig.steps == song.horizon
    with PianoRig(PianoGap()) as rig:
        gapped = rig.run_episode(song, OpenLoop(traj))
    assert sim_f1 > 0.95
    assert ideal.metrics["f1"] > 0.9  # the rig reproduces the simulation without the gap
    assert gapped.metrics["f1"] < ideal.metrics["f1"] - 0.05
    assert ideal.midi_events > 20 and ideal.pressed.shape == (song.horizon, 88)
    ch = list_channels(tmp_path / "ideal.mcap")
    n = {k.split("/", 2)[2]: v["messages"] for k, v in ch.items()}
    assert n["safety/command"] == TICKS_PER_STEP * song.horizon  # 80 Hz hand commands
    assert n["controller/target"] == song.horizon  # 10 Hz policy targets
    assert n["plant/joint_state"] >= TICKS_PER_STEP * song.horizon
    assert n["keyboard/midi"] >= ideal.midi_events
    assert ch["dexray/piano/keyboard/midi"]["schema"] == "dexray.piano.MidiEvent"


def test_silent_keyboard_stops_the_hands_and_the_budget_holds(scripted):
    song, traj, _ = scripted

    class MuteAfter(OpenLoop):
        def __init__(self, trajectory, rig, at):
            super().__init__(trajectory)
            self.rig, self.at = rig, at

        def act(self, view):
            if view.t == self.at:
                self.rig.inject("mute_midi")
            return super().act(view)

    # real time: in lockstep the 140 steps after the mute can end inside the 1 s timeout on a fast machine
    cfg = RigConfig(plant=PlantConfig(pace=1.0), safety=SafetyConfig(midi_timeout_s=1.0), step_timeout_s=10.0)
    with PianoRig(PianoGap(), cfg) as rig, pytest.raises(RigStopped, match="no MIDI"):
        rig.run_episode(song, MuteAfter(traj, rig, 20))
    stats = rig.node_stats
    assert stats["piano-safety"]["stops"] == 1 and stats["piano-plant"]["stops"] == 1
    assert issubclass(RigStopped, UserError)
    with PianoRig(PianoGap(), budget=song.horizon + 10) as rig:
        rig.run_episode(song, OpenLoop(traj))
        with pytest.raises(BudgetExceeded, match="budget"):
            rig.run_episode(song, OpenLoop(traj))
        assert rig.steps == song.horizon


def test_first_target_waits_until_the_safety_node_names_the_episode():
    """Targets (real-time priority) can overtake the reset on the bus; the safety node drops targets of an
    episode it has not been reset to, so the rig waits for its status to name the new episode first."""
    import threading
    import time
    from types import SimpleNamespace

    rig = SimpleNamespace(
        _cond=threading.Condition(), _status=SimpleNamespace(episode=2), config=RigConfig(step_timeout_s=0.2)
    )
    with pytest.raises(RigStopped, match="did not confirm the reset of episode 3"):
        PianoRig._wait_safety_reset(rig, 3)

    def reset_arrives():
        time.sleep(0.1)
        with rig._cond:
            rig._status = SimpleNamespace(episode=3)
            rig._cond.notify_all()

    rig.config = RigConfig(step_timeout_s=10.0)
    threading.Thread(target=reset_arrives).start()
    t0 = time.monotonic()
    PianoRig._wait_safety_reset(rig, 3)
    assert 0.05 < time.monotonic() - t0 < 5.0
