"""The simulated G1 rig on a real Zenoh bus (127.0.0.1): codecs, the safety node, the watchdog, MCAP, hil."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dexray.actors.hardware.g1_controller import load_g1_controller
from dexray.actors.hardware.g1_messages import (
    CameraFrame,
    G1Keys,
    PolicyAction,
    Proprio,
    RigCommand,
    RigControl,
    SafetyStatus,
    TaskStatus,
    decode_rgb,
    encode_rgb,
)
from dexray.actors.hardware.g1_safety import G1SafetyNode, SafetyConfig
from dexray.actors.hardware.node_process import NodeProcess
from dexray.cluster.bus import Hub, Inbox, Outbox, open_session
from dexray.cluster.codecs import MalformedMessage, codec_for_schema
from dexray.cluster.errors import UserError

DEV_TEACHER = Path("/work/runs_g1/g1/20261215-140011-bc-v2-dart16/teacher.npz")
DEXRAY = str(Path(sys.executable).parent / "dexray")
CHANNELS = (
    "camera/rgb",
    "robot/proprio",
    "sim_only/privileged",
    "sim_only/task",
    "controller/action",
    "safety/command",
    "safety/status",
    "operator/control",
)


def _still_student(tmp_path: Path) -> Path:
    """A real student file (H2's format) whose action is zero: the robot stands while frames flow."""
    import torch

    from dexray.learners.student_nets import StudentNetConfig, StudentPolicy, save_student

    torch.manual_seed(0)
    policy = StudentPolicy(StudentNetConfig(history="stack", history_len=2, channels=[8, 8], hidden=[32]))
    last = [m for m in policy.head.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
    return save_student(tmp_path / "student.npz", policy, {"command": "tests/test_g1_rig.py"})


def _proprio(tilt: float = 0.0) -> tuple[float, ...]:
    from dexray.actors.envs.g1_obs import PROPRIO_DIM, PROPRIO_LAYOUT, slices

    p = np.zeros(PROPRIO_DIM)
    p[slices(PROPRIO_LAYOUT)["projected_gravity"]] = [math.sin(tilt), 0.0, -math.cos(tilt)]
    return tuple(p)


# --- no bus ---------------------------------------------------------------------------------------------


def test_frame_codec_round_trips_and_refuses_a_wrong_size():
    rgb = np.random.default_rng(0).integers(0, 256, (64, 48, 3), dtype=np.uint8)
    msg = CameraFrame(
        seq=3,
        stamp_ns=1,
        episode=1,
        tick=10,
        sim_time=0.2,
        latency_s=0.12,
        width=48,
        height=64,
        encoding="rgb8",
        step=144,
        data=encode_rgb(rgb),
    )
    back = CameraFrame.codec.decode(CameraFrame.codec.encode(msg))
    np.testing.assert_array_equal(decode_rgb(back), rgb)
    with pytest.raises(MalformedMessage, match="bytes"):
        decode_rgb(CameraFrame(**{**vars(back), "height": 63}))
    assert len(CameraFrame.codec.encode(msg)) < 20_000  # base64: 4/3 of 9216 bytes, plus the fields
    for name in ("CameraFrame", "Proprio", "Privileged", "PolicyAction", "RigCommand", "SafetyStatus"):
        assert codec_for_schema(f"dexray.g1.{name}") is not None
    assert G1Keys().privileged.startswith("dexray/g1/sim_only/")


def test_policy_files_of_another_kind_are_one_line(tmp_path):
    from dexray.actors.envs.g1_files import write_npz

    text = tmp_path / "notes.txt"
    text.write_text("not a policy")
    with pytest.raises(UserError, match="is not a dexray G1 policy file"):
        load_g1_controller(text)
    other = write_npz(tmp_path / "demos.npz", {"format": "dexray-g1-rsi-demos/1"}, {"x": np.zeros(3)})
    with pytest.raises(UserError, match="format 'dexray-g1-rsi-demos/1' is not a G1 policy"):
        load_g1_controller(other)
    wrong = write_npz(
        tmp_path / "teacher.npz",
        {"format": "dexray-g1-teacher/1", "obs_layout": "dexray-g1-placepick-obs-v0"},
        {"w0": np.zeros((200, 31), np.float32), "b0": np.zeros(31, np.float32)},
    )
    with pytest.raises(UserError, match="observation layout"):
        load_g1_controller(wrong)
    out = subprocess.run(
        [DEXRAY, "g1", "hil", "--policy", str(other), "--cycles", "1", "--json", str(tmp_path / "r.json")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = [ln for ln in out.stderr.strip().splitlines() if not ln.startswith("[")]
    assert out.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), out.stderr
    assert "is not a G1 policy" in lines[0] and "Traceback" not in out.stderr
    assert not (tmp_path / "r.json").exists()


def test_the_plant_world_steps_like_the_env_and_takes_the_rig_look_and_hand():
    """Split into WBC ticks with the action applied at the policy tick, the plant's world is the env."""
    from dexray.actors.envs.g1_placepick import G1PlacePickEnv
    from dexray.actors.hardware.g1_plant import G1World, PlantConfig
    from dexray.assets.g1.hand_dynamics import RIG_HAND, HandIndex

    world = G1World(PlantConfig(look="off"))
    world.reset(3, cycles=1)  # the episode's limits: 1 cycle, 30 s per cycle + 30 s
    env = G1PlacePickEnv(obs_mode="dict", max_cycles=1, max_seconds=60.0)
    obs, _ = env.reset(seed=3)
    np.testing.assert_array_equal(world.obs["proprio"], obs["proprio"])
    rng = np.random.default_rng(0)
    for _ in range(6):
        a = rng.uniform(-0.5, 0.5, 31)
        world.apply(a)
        ticks = [world.step_tick() for _ in range(world.n_control)]
        obs, *_ = env.step(a)
        assert ticks == [False] * (world.n_control - 1) + [True]
        np.testing.assert_array_equal(world.obs["proprio"], obs["proprio"])
        np.testing.assert_array_equal(world.obs["privileged"], obs["privileged"])
    assert world.env.cfg.max_cycles == 1 and world.env.cfg.max_seconds == 60.0
    world.env.tick()
    with pytest.raises(RuntimeError, match="after 1 WBC periods"):  # the task steps once per policy step
        world.env.update_task()
    plain = world.frame()
    world.reset(4, cycles=3)
    assert world.env.cfg.max_cycles == 3 and world.env.cfg.max_seconds == 120.0 and world.env.elapsed == 0
    rig = G1World(PlantConfig(look="rig"), hand_dynamics="rig")  # the env's own option, as in training
    rig.reset(3)
    assert rig.env.cfg.hand_dynamics == "rig"
    np.testing.assert_allclose(HandIndex.of(rig.env.model).read(rig.env.model)[0], RIG_HAND.array())
    assert not np.allclose(HandIndex.of(env.model).read(env.model)[0], RIG_HAND.array())
    frame = rig.frame()
    assert frame.shape == plain.shape == (64, 64, 3) and rig.latency_s == pytest.approx(0.12)
    assert np.abs(frame.astype(float) - plain).mean() > 10  # the held-out look is not the nominal one


def _status(cycles: int, *, failure: str = "", bootstrap: bool = False, done: bool = True) -> TaskStatus:
    """A referee's last status of an episode: ``cycles`` completed (18 s each), then how it ended."""
    t = 15.0 + 18.0 * cycles + (5.0 if failure or not done else 0.0)
    return TaskStatus(
        seq=0,
        stamp_ns=1,
        episode=1,
        tick=round(t / 0.02),
        sim_time=t,
        stage=2,
        cycles=cycles,
        cycles_attempted=cycles + int(bool(failure) and not bootstrap),
        bootstrap=bootstrap,
        cycle_times=(18.0,) * cycles,
        done=done,
        failure=failure,
        stopped=False,
        realtime_factor=1.0,
        frames=round(25 * t),
        commands_applied=round(10 * t),
    )


def _safety(stopped: bool = False) -> SafetyStatus:
    return SafetyStatus(
        seq=0,
        stamp_ns=1,
        episode=1,
        state="stopped" if stopped else "ok",
        reason="the camera sent no frame for 1.6 s" if stopped else "",
        fault="camera_watchdog" if stopped else "",
        commands=100,
        clipped_entries=0,
        rate_violations=0,
        max_tilt_rad=0.05,
        frame_age_s=0.0,
        command_age_s=0.0,
    )


def test_a_run_goes_on_after_failed_cycles_until_n_were_attempted():
    """The protocol's bookkeeping driven by a scripted sequence of episode outcomes (no bus)."""
    from dexray.actors.hardware.g1_rig import attempt_cycles, episode_row, summarize_cycles

    script = [  # (status, safety stopped)
        (_status(3, failure="dropped"), False),  # 3 cycles, the 4th dropped: 4 attempted
        (_status(0, failure="knocked", bootstrap=True), False),  # failed in the bootstrap: none attempted
        (_status(2), False),  # done, no failure, 2 of 6 asked: the time limit cut the 3rd off
        (_status(3), False),  # the 3 cycles left
    ]
    asked: list[tuple[int, int]] = []

    def episode(seed: int, cycles: int) -> dict:
        asked.append((seed, cycles))
        task, stopped = script[len(asked) - 1]
        return episode_row(task, _safety(stopped), task.sim_time * 1.25, cycles, seed)

    rows = attempt_cycles(episode, 10, seed=7)
    assert asked == [(7, 10), (8, 6), (9, 6), (10, 3)]  # the next seed, the cycles still to attempt
    assert [r["ended_by"] for r in rows] == ["failure", "failure", "time_limit", "cycles"]
    assert [r["failure"] for r in rows] == ["dropped", "knocked", "time_limit", ""]
    assert [r["cycles_attempted"] for r in rows] == [4, 0, 3, 3]
    assert [r["bootstrap_failed"] for r in rows] == [False, True, False, False]
    r = summarize_cycles(rows, 10)
    assert (r["cycles_attempted"], r["cycles_succeeded"], r["consecutive_cycles"]) == (10, 8, 3)
    assert r["episodes"] == 4 and r["ended_by"] == "cycles" and r["bootstrap_failures"] == 1
    assert r["failures"] == {"dropped": 1, "time_limit": 1} and r["cycle_success"] == pytest.approx(0.8)
    assert r["cycle_time_s"] == pytest.approx(18.0) and len(r["cycle_times_s"]) == 8
    assert r["realtime_factor"] == pytest.approx(0.8) and r["per_episode"] == rows
    assert r["frames"] == sum(x["frames"] for x in rows)

    # a safety stop ends the run, the cycle it interrupted failed; it ends nothing else early
    script[:] = [(_status(5, failure="timeout"), False), (_status(1, done=False), True)]
    asked.clear()
    r = summarize_cycles(attempt_cycles(episode, 10, seed=0), 10)
    assert asked == [(0, 10), (1, 4)] and r["ended_by"] == "safety_stop"
    assert (r["cycles_attempted"], r["cycles_succeeded"], r["consecutive_cycles"]) == (8, 6, 5)
    assert r["per_episode"][-1]["failure"] == "safety_stop" and r["safety"]["fault"] == "camera_watchdog"
    # a policy that never gets past the bootstrap attempts nothing: the episode limit ends the run
    script[:] = [(_status(0, failure="timeout", bootstrap=True), False)] * 9
    asked.clear()
    r = summarize_cycles(attempt_cycles(episode, 3, seed=0), 3)
    assert len(asked) == 2 * 3 + 3 and r["ended_by"] == "episode_limit" and r["cycles_attempted"] == 0
    assert r["bootstrap_failures"] == 9 and math.isnan(r["cycle_success"]) and math.isnan(r["cycle_time_s"])
    assert r["consecutive_cycles"] == 0 and r["failures"] == {}
    with pytest.raises(UserError, match="at least 1"):
        attempt_cycles(episode, 0)


# --- the safety node on the bus ---------------------------------------------------------------------------


def test_safety_node_clips_drops_floods_and_stops_on_a_fall_nan_or_silence():
    # 3 s of silence: long enough that a starved test process (2 busy cores) does not trip it by itself
    cfg = SafetyConfig(max_rate_violations=2, frame_timeout_s=30.0, command_timeout_s=3.0)
    keys = G1Keys()
    with Hub() as hub:
        node = NodeProcess(G1SafetyNode(cfg), hub.endpoint, "safety").start()
        session = open_session(hub.endpoint)
        cmds = Inbox(RigCommand.codec).subscribe(session, keys.command)
        got: list[RigCommand] = []
        cmds.on_message = lambda m, t: got.append(m)
        status = Inbox(SafetyStatus.codec).subscribe(session, keys.safety_status)
        control = Outbox(session, keys.control, RigControl.codec, block=True)
        actions = Outbox(session, keys.action, PolicyAction.codec, block=True)
        proprio = Outbox(session, keys.proprio, Proprio.codec, block=True)
        try:
            node.wait_ready(60.0)
            time.sleep(0.3)
            node.go()

            def arm(episode: int) -> None:
                control.send(command="reset", episode=episode, seed=0, cycles=0)
                deadline = time.monotonic() + 10
                while time.monotonic() < deadline:
                    if status.latest() is not None and status.latest()[0].episode == episode:
                        return
                    time.sleep(0.02)

            def act(t: float, a, episode: int = 1, valid: bool = True) -> None:
                actions.send(
                    episode=episode,
                    obs_tick=round(t / 0.02),
                    obs_sim_time=t,
                    obs_stamp_ns=1,
                    frame_seq=-1,
                    action=tuple(a),
                    valid=valid,
                    compute_us=1.0,
                )

            def wait_commands(n: int) -> None:
                deadline = time.monotonic() + 15
                while sum(not c.stop for c in got) < n and time.monotonic() < deadline:
                    time.sleep(0.02)

            def wait_stop(n: int) -> None:
                deadline = time.monotonic() + 15
                while sum(c.stop for c in got) < n and time.monotonic() < deadline:
                    time.sleep(0.02)
                time.sleep(0.3)

            arm(1)
            big = np.zeros(31)
            big[:3] = [3.0, -2.0, 0.5]
            act(0.0, big)  # clipped to ±1
            act(0.1, np.zeros(31))
            act(0.12, np.zeros(31))  # 0.02 s after the last: a rate violation, dropped
            act(0.2, np.zeros(31))
            # Zenoh orders messages per publisher, not across them: wait for the actions' commands
            wait_commands(3)
            state = dict(layout="x", valid=True, stopped=False)
            proprio.send(episode=1, tick=11, sim_time=0.22, proprio=_proprio(0.2), **state)
            act(0.3, np.zeros(31))
            wait_commands(4)
            proprio.send(episode=1, tick=16, sim_time=0.32, proprio=_proprio(0.7), **state)
            wait_stop(1)
            act(0.4, np.zeros(31))  # after the stop: ignored
            time.sleep(0.3)
            fall = status.latest()[0]
            arm(2)
            act(0.0, np.zeros(31), episode=2)
            act(0.1, np.zeros(31), episode=2, valid=False)  # the policy's output was NaN
            wait_stop(2)
            arm(3)
            t_last = time.monotonic()
            act(0.0, np.zeros(31), episode=3)  # then the controller falls silent
            wait_stop(3)
            silent_s = time.monotonic() - t_last
        finally:
            stats = node.stop()
            for box in (cmds, status):
                box.close()
            session.close()
    first = [c for c in got if c.episode == 1]
    normal = [c for c in first if not c.stop]
    assert [c.obs_tick for c in normal] == [0, 5, 10, 15], (got, cmds.stats(), stats)
    assert normal[0].action[:3] == (1.0, -1.0, 0.5)
    assert first[-1].stop and "tilted 0.70 rad" in first[-1].reason and len(first) == 5
    assert fall.state == "stopped" and fall.fault == "fall" and fall.rate_violations == 1
    assert fall.clipped_entries == 2 and fall.commands == 4
    second = [c for c in got if c.episode == 2]
    assert [c.stop for c in second] == [False, True] and "non-finite" in second[-1].reason
    third = [c for c in got if c.episode == 3]
    assert [c.stop for c in third] == [False, True] and "no action for 3." in third[-1].reason
    assert 3.0 <= silent_s < 8.0 and status.latest()[0].fault == "command_watchdog"
    faults = [e["fault"] for e in stats["events"]]
    assert stats["stops"] == 3 and faults == ["fall", "nan", "command_watchdog"]


# --- the whole rig ----------------------------------------------------------------------------------------


def test_rig_records_every_channel_and_a_silent_camera_stops_the_robot(tmp_path):
    """A student (zero action) on the rig, its camera pulled at 1.5 s of plant time: the controller stops
    acting on stale frames and the safety node's camera watchdog stops the robot; MCAP has every channel."""
    from dexray.actors.hardware.g1_plant import PlantConfig
    from dexray.actors.hardware.g1_rig import G1Rig, RigConfig
    from dexray.cluster.recorder import list_channels, read_channel

    cfg = RigConfig(
        plant=PlantConfig(pace=1.0, camera_hz=10.0),
        safety=SafetyConfig(frame_timeout_s=1.0, command_timeout_s=5.0),
    )
    record = tmp_path / "rig.mcap"
    with G1Rig(_still_student(tmp_path), cfg, record=record) as rig:
        result = rig.run_episode(seed=0, inject_at={1.5: "mute_camera"})
    stats = rig.node_stats
    assert result["ended_by"] == "safety_stop" and result["safety"]["fault"] == "camera_watchdog"
    assert "no frame" in result["safety"]["reason"] and result["cycles_succeeded"] == 0
    assert stats["g1-plant"]["stops"] == 1 and stats["g1-safety"]["stops"] == 1
    ctrl = stats["g1-controller"]
    assert ctrl["policy"] == "student" and ctrl["actions"] >= 10 and ctrl["no_frame"] >= 1
    # frames stopped at 1.5 s of plant time (+ latency); what came before was 10 Hz
    frames = result["frames"]
    assert 1.4 * 10 - 3 <= frames <= 1.7 * 10
    ch = list_channels(record)
    n = {topic.split("/", 2)[2]: v["messages"] for topic, v in ch.items()}
    assert set(CHANNELS) <= set(n), n
    assert ch["dexray/g1/camera/rgb"]["schema"] == "dexray.g1.CameraFrame"
    assert n["camera/rgb"] == frames == stats["g1-plant"]["frames_published"]
    assert n["controller/action"] == ctrl["actions"]
    assert n["safety/command"] == stats["g1-safety"]["action_inbox"]["accepted"] + 1  # + the stop
    assert n["robot/proprio"] == stats["g1-plant"]["ticks"] + 1  # + the state right after the reset
    from mcap.reader import make_reader

    seqs: dict[str, list[tuple[int, int]]] = {}
    with open(record, "rb") as f:
        for _, channel, m in make_reader(f).iter_messages(log_time_order=False):
            seqs.setdefault(channel.topic, []).append((m.sequence, json.loads(m.data)["seq"]))
    for stream in CHANNELS:
        mcap_seq, msg_seq = np.asarray(seqs[f"dexray/g1/{stream}"]).T
        assert np.array_equal(mcap_seq, msg_seq), stream
        assert msg_seq[0] == 0 and np.all(np.diff(msg_seq) == 1), stream  # monotonic, none lost
    cam = read_channel(record, "dexray/g1/camera/rgb")
    assert set(cam["width"]) == {64} and set(cam["encoding"]) == {"rgb8"}
    assert np.all(np.diff(cam["tick"]) == 5)  # 10 Hz of the 50 Hz plant
    assert np.allclose(cam["latency_s"], 0.12)
    with open(record, "rb") as f:
        _, _, m = next(iter(make_reader(f).iter_messages(topics=["dexray/g1/camera/rgb"])))
    frame = decode_rgb(CameraFrame.codec.decode(m.data))
    assert frame.shape == (64, 64, 3) and frame.std() > 5  # a picture, not a blank


def test_rig_starts_a_fresh_episode_after_each_failure_until_the_episode_limit(tmp_path):
    """A standing student never leaves the bootstrap: each 2 s episode ends at its time limit and the
    operator starts the next (next seed, the safety node and the controller re-armed) until the limit."""
    from dexray.actors.hardware.g1_plant import PlantConfig
    from dexray.actors.hardware.g1_rig import G1Rig, RigConfig

    cfg = RigConfig(plant=PlantConfig(pace=1.0, camera_hz=10.0, max_seconds=2.0))
    with G1Rig(_still_student(tmp_path), cfg) as rig:
        result = rig.run_cycles(2, seed=5, max_episodes=3)
    rows, stats = result["per_episode"], rig.node_stats
    assert result["episodes"] == 3 and result["ended_by"] == "episode_limit", result
    assert [r["seed"] for r in rows] == [5, 6, 7] and [r["cycles_asked"] for r in rows] == [2, 2, 2]
    assert all(r["ended_by"] == "time_limit" and r["bootstrap_failed"] for r in rows)
    assert result["cycles_attempted"] == result["cycles_succeeded"] == result["consecutive_cycles"] == 0
    assert all(r["sim_time_s"] == pytest.approx(2.0) for r in rows)
    # every episode was driven: the safety node passed the controller's actions on in each (10 Hz)
    assert all(r["safety"]["state"] == "ok" and r["safety"]["commands"] >= 10 for r in rows)
    assert stats["g1-plant"]["episodes"] == 3 and stats["g1-safety"]["stops"] == 0
    # 100 ticks an episode; a frame every 5 ticks, published 6 ticks (0.12 s) after it: 19 before the end
    assert stats["g1-plant"]["ticks"] == 3 * 100 and result["frames"] == 3 * 19


@pytest.mark.slow
@pytest.mark.skipif(not DEV_TEACHER.is_file(), reason="the development teacher file is not on this machine")
def test_teacher_completes_a_cycle_on_the_rig_via_the_cli(tmp_path):
    """`dexray g1 hil` with the dev teacher (privileged channel, sim only): one counted cycle, as in sim."""
    out_json = tmp_path / "hil.json"
    out = subprocess.run(
        [DEXRAY, "g1", "hil", "--policy", str(DEV_TEACHER), "--cycles", "1", "--json", str(out_json)]
        + ["--seed", "0", "--pace", "2", "--camera-hz", "10"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    r = json.loads(out_json.read_text())
    assert r["cycles_attempted"] == 1 and r["cycles_succeeded"] == 1 and r["consecutive_cycles"] == 1
    assert 10.0 < r["cycle_time_s"] < 30.0 and r["safety"]["state"] == "ok" and r["ended_by"] == "cycles"
    assert r["episodes"] == len(r["per_episode"]) >= 1 and r["safety_events"] == []
    assert r["channels"]["dexray/g1/camera/rgb"] == r["frames"] > 200
    assert r["commands_applied"] >= 0.95 * r["sim_time_s"] * 10
    assert Path(r["record"]).is_file()
