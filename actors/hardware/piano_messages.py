"""The piano rig's bus: where each stream lives and the typed messages on it (codecs also give MCAP schemas).

Data flow (one policy step t, 10 Hz; the hands run at 80 Hz, 8 ticks per step):

    controller ──PolicyTarget(step t)──▶ safety ──8 × HandCommand(tick 8t … 8t+7)──▶ plant
    plant ──JointState(every tick)──▶ controller, safety       plant's keyboard ──MidiEvent──▶ controller
    operator (the driver) ──RigControl(reset / fault injection)──▶ plant, safety
    safety ──SafetyStatus(on every change and every step)──▶ everyone

MIDI is the only task feedback, as on the real robot: the joint state carries proprioception and, for
synchronisation only, ``midi_seq`` (the seq of the last MIDI message the keyboard sent before that tick),
so a reader knows when it has every note event up to a tick without the state ever saying which keys sound.
"""

from __future__ import annotations

from dataclasses import dataclass

from dexray.cluster.bus import SafeRigKeys, key
from dexray.cluster.codecs import doc, message

MIDI_NOTE_ON, MIDI_NOTE_OFF, MIDI_ACTIVE_SENSING = "note_on", "note_off", "active_sensing"


@dataclass(frozen=True)
class PianoKeys(SafeRigKeys):
    """Keys of one piano rig; several rigs can share a bus under different names. `SafeRigKeys` gives
    ``command`` (HandCommand, 80 Hz), ``safety_status`` (SafetyStatus) and ``control`` (RigControl)."""

    rig: str = "piano"

    @property
    def target(self) -> str:  # PolicyTarget, 10 Hz, from the controller
        return key(self.rig, "controller", "target")

    @property
    def joint_state(self) -> str:  # JointState, every plant tick
        return key(self.rig, "plant", "joint_state")

    @property
    def midi(self) -> str:  # MidiEvent, from the keyboard
        return key(self.rig, "keyboard", "midi")


@message("dexray.piano.PolicyTarget")
class PolicyTarget:
    """Joint targets for the end of one policy step (10 Hz), before the safety layer."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time the target was computed, time.time_ns()", "ns")
    episode: int = doc("episode number the target belongs to (set by the last reset)")
    step: int = doc("policy step t; the hands reach the target at the end of step t")
    fingers: tuple[float, ...] = doc("30 finger joint targets: lateral, flex-1, flex-2 per finger", "rad")
    wrist: tuple[float, ...] = doc("wrist targets right x, y, left x, y (world)", "m")
    base: tuple[float, ...] = doc(
        "30 base-trajectory targets the residual is bounded around, or empty", "rad"
    )


@message("dexray.piano.HandCommand")
class HandCommand:
    """One 80 Hz hand command after the safety layer (linear interpolation between policy targets)."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time the command was sent, time.time_ns()", "ns")
    episode: int = doc("episode number")
    tick: int = doc("80 Hz tick the command is for (8 per policy step)")
    fingers: tuple[float, ...] = doc("30 finger joint position targets", "rad")
    wrist: tuple[float, ...] = doc("wrist targets right x, y, left x, y (world)", "m")
    stop: bool = doc("true: a protective stop, hold these positions and accept nothing until reset")


@message("dexray.piano.JointState")
class JointState:
    """Proprioception of both hands at the end of one plant tick."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("sampling time, time.time_ns()", "ns")
    episode: int = doc("episode number")
    tick: int = doc("plant tick that just ended (−1: the state right after a reset)")
    q: tuple[float, ...] = doc("30 finger joint positions (encoders)", "rad")
    qd: tuple[float, ...] = doc("30 finger joint velocities", "rad/s")
    wrist: tuple[float, ...] = doc("wrist positions right x, y, left x, y relative to home", "m")
    midi_seq: int = doc("seq of the last MIDI message sent before this state (−1: none), for sync only")
    stopped: bool = doc("true while the plant holds a protective stop or its command watchdog tripped")


@message("dexray.piano.MidiEvent")
class MidiEvent:
    """A MIDI message from the keyboard: note on / off (velocity 0 = off) or active sensing (heartbeat)."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time of the event, time.time_ns()", "ns")
    episode: int = doc("episode number")
    tick: int = doc("plant tick during which the event happened")
    kind: str = doc("'note_on', 'note_off' or 'active_sensing'")
    note: int = doc("MIDI note number 21–108 (0 for active sensing)")
    velocity: int = doc("MIDI velocity 1–127 for note_on, 0 otherwise")


@message("dexray.piano.RigControl")
class RigControl:
    """Operator requests: reset to a pose (starting an episode), or inject a fault for tests."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time of the request, time.time_ns()", "ns")
    command: str = doc("'reset', 'mute_midi' (the keyboard stops sending) or 'shutdown'")
    episode: int = doc("episode number that starts with this reset")
    fingers: tuple[float, ...] = doc("30 finger joint positions to reset to", "rad")
    wrist: tuple[float, ...] = doc("wrist positions right x, y, left x, y (world) to reset to", "m")
    seed: int = doc("seed of the plant's noise for this episode")


@message("dexray.piano.SafetyStatus")
class SafetyStatus:
    """What the safety layer did: counts of clipped / projected targets, watchdog and stop state."""

    seq: int = doc("per-publisher counter, strictly increasing")
    stamp_ns: int = doc("time of the status, time.time_ns()", "ns")
    episode: int = doc("episode number")
    step: int = doc("last policy step processed")
    state: str = doc("'ok' or 'stopped'")
    reason: str = doc("why the hands were stopped ('' while ok)")
    joint_limit_clips: int = doc("joint targets clipped to the joint limits, this episode")
    residual_clips: int = doc("joint targets clipped to the residual bound around the base, this episode")
    penetration_projections: int = doc("fingertips lifted onto the key-bed plane, this episode")
    collision_projections: int = doc("adjacent fingertips pushed apart (self-collision), this episode")
    hand_collisions: int = doc("steps where the two hands' fingertips came too close, this episode")
