"""The G1 rig's bus: where each stream lives and its typed messages (the codecs also give the MCAP schemas).

Data flow (the plant's clock: WBC ticks of 0.02 s; the policy acts every 5 ticks, 10 Hz):

    plant ──CameraFrame (camera rate, after the camera latency)──▶ controller, safety
    plant ──Proprio (every tick)──▶ controller, safety
    plant ──Privileged (every policy tick; SIMULATION ONLY)──▶ a teacher controller checking the rig
    controller ──PolicyAction (10 Hz)──▶ safety ──RigCommand (clipped, or a stop)──▶ plant
    safety ──SafetyStatus (on every change and every 0.5 s)──▶ everyone
    plant ──TaskStatus (every policy tick; SIMULATION ONLY: the referee)──▶ the operator
    operator ──RigControl (reset, start, idle, fault injection)──▶ plant, safety

A run of N cycles is a sequence of episodes (fresh starts, seeds seed, seed + 1, …): after a failed
cycle the operator starts the next episode with the cycles still to attempt (`g1_rig.G1Rig.run_cycles`).

Everything under ``dexray/<rig>/sim_only/`` exists because the plant is a simulation: a real G1 has no
privileged object state and no referee. A deployed (student) controller never subscribes to it.

Camera frames are Foxglove-style raw images in JSON: ``encoding`` "rgb8", ``step`` bytes per row and the
pixels base64-encoded in ``data`` (a 64×64 frame is 16 KiB of text, far under the codec's 1 MiB cap).
"""

from __future__ import annotations

import base64
from dataclasses import dataclass

import numpy as np

from dexray.cluster.bus import SafeRigKeys, key
from dexray.cluster.codecs import MalformedMessage, doc, message

RIG = "g1"
SIM_ONLY = "sim_only"


@dataclass(frozen=True)
class G1Keys(SafeRigKeys):
    """Keys of one G1 rig; several rigs can share a bus under different names. `SafeRigKeys` gives
    ``command`` (RigCommand), ``safety_status`` (SafetyStatus) and ``control`` (RigControl)."""

    rig: str = RIG

    @property
    def frame(self) -> str:  # CameraFrame, head camera
        return key(self.rig, "camera", "rgb")

    @property
    def proprio(self) -> str:  # Proprio, every WBC tick
        return key(self.rig, "robot", "proprio")

    @property
    def privileged(self) -> str:  # Privileged, simulation only
        return key(self.rig, SIM_ONLY, "privileged")

    @property
    def task(self) -> str:  # TaskStatus, simulation only (the referee)
        return key(self.rig, SIM_ONLY, "task")

    @property
    def action(self) -> str:  # PolicyAction, from the controller
        return key(self.rig, "controller", "action")


@message("dexray.g1.CameraFrame")
class CameraFrame:
    """One RGB frame of the head camera (raw rgb8, base64), published after the camera's latency."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("capture time (when the scene was rendered), time.time_ns()", "ns")
    episode: int = doc("episode number (set by the last reset)")
    tick: int = doc("plant tick at capture")
    sim_time: float = doc("plant time at capture", "s")
    latency_s: float = doc("plant time between capture and publication", "s")
    width: int = doc("image width", "px")
    height: int = doc("image height", "px")
    encoding: str = doc("pixel encoding, 'rgb8'")
    step: int = doc("bytes per row (width × 3)")
    data: str = doc("the pixels, row-major, base64")


@message("dexray.g1.Proprio")
class Proprio:
    """What the robot measures itself (IMU, joint encoders, its last command): the deployable observation."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("sampling time, time.time_ns()", "ns")
    episode: int = doc("episode number")
    tick: int = doc("plant tick that just ended (0: right after the reset)")
    sim_time: float = doc("plant time", "s")
    layout: str = doc("observation layout id (dexray.actors.envs.g1_obs.OBS_LAYOUT)")
    proprio: tuple[float, ...] = doc("the proprio vector, g1_obs.PROPRIO_LAYOUT order, scaled and clipped")
    valid: bool = doc("false: the measurement had non-finite entries (sent as 0; JSON has no NaN)")
    stopped: bool = doc("true while the plant holds a protective stop")


@message("dexray.g1.Privileged")
class Privileged:
    """SIMULATION ONLY: the privileged state a teacher sees (object and table poses, stage, forces)."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("sampling time, time.time_ns()", "ns")
    episode: int = doc("episode number")
    tick: int = doc("plant tick (the Proprio of the same tick carries the rest of the teacher observation)")
    sim_time: float = doc("plant time", "s")
    layout: str = doc("observation layout id")
    privileged: tuple[float, ...] = doc("g1_obs.PRIVILEGED_LAYOUT order, scaled and clipped")


@message("dexray.g1.PolicyAction")
class PolicyAction:
    """The controller's output: one delta action of the WBC command (g1_obs.ACTION_NAMES), before safety."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time the action was computed, time.time_ns()", "ns")
    episode: int = doc("episode number")
    obs_tick: int = doc("plant tick of the Proprio the action was computed from")
    obs_sim_time: float = doc("plant time of that Proprio", "s")
    obs_stamp_ns: int = doc("stamp_ns of that Proprio (for observation-to-command latency)", "ns")
    frame_seq: int = doc("seq of the CameraFrame used (−1: none)")
    action: tuple[float, ...] = doc("31 delta entries, nominally in [−1, 1]")
    valid: bool = doc("false: the policy output had non-finite entries (sent as 0; JSON has no NaN)")
    compute_us: float = doc("policy compute time", "us")


@message("dexray.g1.RigCommand")
class RigCommand:
    """The safe delta action for the WBC (after the safety node), or a protective stop."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time the command was sent, time.time_ns()", "ns")
    episode: int = doc("episode number")
    obs_tick: int = doc("plant tick of the observation behind it (−1 for a stop)")
    action: tuple[float, ...] = doc("31 delta entries in [−1, 1] (empty for a stop)")
    stop: bool = doc("true: stop walking, hold the arms and hands, accept nothing until reset")
    reason: str = doc("why the robot was stopped ('' otherwise)")


@message("dexray.g1.SafetyStatus")
class SafetyStatus:
    """What the safety node did: clipped entries, faults, watchdog, and whether the robot is stopped."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time of the status, time.time_ns()", "ns")
    episode: int = doc("episode number")
    state: str = doc("'ok' or 'stopped'")
    reason: str = doc("why the robot was stopped ('' while ok)")
    fault: str = doc("'', 'fall', 'nan', 'rate', 'camera_watchdog' or 'command_watchdog'")
    commands: int = doc("commands passed to the plant, this episode")
    clipped_entries: int = doc("action entries clipped to the limits, this episode")
    rate_violations: int = doc("actions closer than the minimum interval, this episode")
    max_tilt_rad: float = doc("largest pelvis tilt seen in the proprio, this episode", "rad")
    frame_age_s: float = doc("wall time since the last camera frame (−1: none yet)", "s")
    command_age_s: float = doc("wall time since the last action (−1: none yet)", "s")


@message("dexray.g1.TaskStatus")
class TaskStatus:
    """SIMULATION ONLY: the referee's view of the loop (stage, cycles, failure) and the plant's pace."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time of the status, time.time_ns()", "ns")
    episode: int = doc("episode number")
    tick: int = doc("plant tick")
    sim_time: float = doc("plant time since the reset", "s")
    stage: int = doc("stage index (g1_task: walk, preplace, place, grasp, turn)")
    cycles: int = doc("completed counted cycles")
    cycles_attempted: int = doc("counted cycles completed or failed")
    bootstrap: bool = doc("true during the first (uncounted) visit of a fresh start")
    cycle_times: tuple[float, ...] = doc("duration of each completed cycle", "s")
    done: bool = doc("true on the episode's last status (failure, cycle count or time limit)")
    failure: str = doc("'' or the failure (g1_placepick.FAILURES)")
    stopped: bool = doc("true while the plant holds a protective stop")
    realtime_factor: float = doc("plant time / wall time since the reset")
    frames: int = doc("camera frames published, this episode")
    commands_applied: int = doc("WBC commands applied, this episode")


@message("dexray.g1.RigControl")
class RigControl:
    """Operator requests: reset (the safety node arms for an episode), start (the plant resets its world and
    runs an episode of at most ``cycles`` counted cycles), idle (it is over) or a fault for tests. The
    operator starts the plant only once the safety node's status names the episode, so no action of a new
    episode can reach a safety node still in the old one."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time of the request, time.time_ns()", "ns")
    command: str = doc("'reset', 'start', 'idle' or 'mute_camera' (the camera stops sending: a pulled cable)")
    episode: int = doc("episode number that starts with this reset")
    seed: int = doc("seed of the episode's fresh start (start)")
    cycles: int = doc("counted cycles the episode may complete (start; the run's cycles left to attempt)")


def encode_rgb(frame: np.ndarray) -> str:
    """base64 of an [H, W, 3] uint8 frame, row-major."""
    a = np.ascontiguousarray(frame, dtype=np.uint8)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"an RGB frame is [H, W, 3], got {a.shape}")
    return base64.b64encode(a.tobytes()).decode("ascii")


def decode_rgb(msg: CameraFrame) -> np.ndarray:
    """The [height, width, 3] uint8 frame of a CameraFrame; a size mismatch is a MalformedMessage."""
    if msg.encoding != "rgb8" or msg.step != 3 * msg.width:
        raise MalformedMessage(f"camera frame encoding {msg.encoding!r}, step {msg.step}: expected rgb8")
    try:
        raw = base64.b64decode(msg.data, validate=True)
    except ValueError as e:
        raise MalformedMessage(f"camera frame data is not base64 ({e})") from None
    if len(raw) != msg.height * msg.step:
        raise MalformedMessage(f"camera frame has {len(raw)} bytes, {msg.height}×{msg.step} declared")
    return np.frombuffer(raw, dtype=np.uint8).reshape(msg.height, msg.width, 3).copy()  # writable
