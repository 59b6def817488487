"""The piano plant node: the "real" hands and MIDI keyboard (``PianoRigPhysics``) on the bus.

Clock: the plant advances one 80 Hz tick per hand command it receives (*lockstep*), so rig time is counted
in ticks and a rig episode runs as fast as the nodes can exchange messages; ``pace`` > 0 additionally holds
each tick to at least 1/(80·pace) s of wall time (``pace=1``: real time). Interaction is budgeted in policy
steps (8 ticks), so the clock choice changes wall time, never the amount of interaction.

Per tick: apply the command (through the gap's latency line), integrate 1/80 s, send the keyboard's note
events (MIDI note on / off), then publish the joint state, whose ``midi_seq`` tells readers which MIDI
message was the last one before it. The keyboard also sends MIDI *active sensing* every 0.3 s of wall time,
as real keyboards do, so a listener can tell a silent keyboard from a dead one.

A ``stop`` command (from the safety node) holds its pose and the plant then ignores commands until the next
reset. Command watchdog: if an episode is running and no command arrives for ``watchdog_s`` of wall time,
the plant holds its measured pose and reports ``stopped``. ``RigControl('mute_midi')`` silences the keyboard
(a fault for tests: an unplugged MIDI cable).
"""

from __future__ import annotations

import queue
import time
from dataclasses import dataclass

import numpy as np

from dexray.actors.hardware.piano_messages import (
    MIDI_ACTIVE_SENSING,
    HandCommand,
    JointState,
    MidiEvent,
    PianoKeys,
    RigControl,
)
from dexray.actors.hardware.piano_physics import TICK_HZ, PianoGap, PianoRigPhysics
from dexray.cluster.bus import Inbox, Outbox


@dataclass(frozen=True)
class PlantConfig:
    rig: str = "piano"
    pace: float = 0.0  # 0: lockstep as fast as commands arrive; 1: no faster than real time
    active_sensing_s: float = 0.3
    watchdog_s: float = 5.0


def _floats(a) -> tuple[float, ...]:
    return tuple(float(x) for x in np.asarray(a).ravel())


class PianoPlantNode:
    """The plant as a node: ``setup(session)`` then ``run(stop)``; see the module docstring."""

    def __init__(self, config: PlantConfig = PlantConfig(), gap: PianoGap | None = None):
        self.config, self.gap = config, gap or PianoGap()

    def setup(self, session) -> None:
        keys = PianoKeys(self.config.rig)
        self.physics = PianoRigPhysics(self.gap)
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.state_out = Outbox(session, keys.joint_state, JointState.codec, realtime=True, block=True)
        self.midi_out = Outbox(session, keys.midi, MidiEvent.codec, realtime=True, block=True)
        self.cmd_in = Inbox(HandCommand.codec, lambda m, t: self.events.put(("command", m)))
        self.control_in = Inbox(RigControl.codec, lambda m, t: self.events.put(("control", m)))
        self.cmd_in.subscribe(session, keys.command)
        self.control_in.subscribe(session, keys.control)

    def _publish_state(self, tick: int) -> None:
        q, qd, wrist = self.physics.measure()
        self.state_out.send(
            episode=self.episode,
            tick=tick,
            q=_floats(q),
            qd=_floats(qd),
            wrist=_floats(wrist),
            midi_seq=self.midi_out.seq - 1,
            stopped=self.stopped,
        )

    def _midi(self, kind: str, note: int, velocity: int, tick: int) -> None:
        if not self.muted:
            self.midi_out.send(episode=self.episode, tick=tick, kind=kind, note=note, velocity=velocity)

    def _hold(self) -> None:
        q, _, wrist = self.physics.measure()
        self.hold = (q, wrist + self.physics.scene.home[:, :2].ravel())
        self.stopped = True

    def _on_command(self, msg: HandCommand) -> None:
        if msg.episode != self.episode:
            return
        if msg.stop:
            self.hold = (np.asarray(msg.fingers, float), np.asarray(msg.wrist, float))
            self.stopped = True
            self.stops += 1
            self._publish_state(self.tick)
            return
        if self.stopped:  # a stopped plant holds; commands wait for the next reset
            self.ignored += 1
            return
        if self.config.pace > 0:
            due = self.t_last + 1.0 / (TICK_HZ * self.config.pace)
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        self.t_last = time.monotonic()
        self.tick = msg.tick
        for kind, note, vel in self.physics.tick(np.asarray(msg.fingers), np.asarray(msg.wrist)):
            self._midi(kind, note, vel, msg.tick)
        self.ticks += 1
        self.last_cmd = time.monotonic()
        self._publish_state(msg.tick)

    def _on_control(self, msg: RigControl) -> None:
        if msg.command == "reset":
            self.episode, self.tick = msg.episode, -1
            self.physics.reset(np.asarray(msg.fingers), np.asarray(msg.wrist), seed=msg.seed)
            self.stopped, self.hold, self.running = False, None, True
            self.last_cmd = time.monotonic()
            self.resets += 1
            self._publish_state(-1)
        elif msg.command == "mute_midi":
            self.muted = True
        elif msg.command == "idle":
            self.running = False

    def run(self, stop) -> dict:
        cfg = self.config
        self.episode, self.tick = -1, -1
        self.stopped, self.hold, self.muted, self.running = False, None, False, False
        self.ticks = self.resets = self.stops = self.ignored = self.watchdog_trips = 0
        self.t_last = self.last_cmd = time.monotonic()
        next_sensing = time.monotonic()
        while not stop.is_set():
            try:
                kind, msg = self.events.get(timeout=0.02)
            except queue.Empty:
                kind = None
            if kind == "command":
                self._on_command(msg)
            elif kind == "control":
                self._on_control(msg)
            now = time.monotonic()
            if now >= next_sensing:
                self._midi(MIDI_ACTIVE_SENSING, 0, 0, self.tick)
                next_sensing = now + cfg.active_sensing_s
            if self.running and not self.stopped and now - self.last_cmd > cfg.watchdog_s:
                self._hold()
                self.watchdog_trips += 1
                self._publish_state(self.tick)
        return {
            "ticks": self.ticks,
            "resets": self.resets,
            "stops": self.stops,
            "ignored_commands": self.ignored,
            "watchdog_trips": self.watchdog_trips,
            "midi_sent": self.midi_out.seq,
            "command_inbox": self.cmd_in.stats(),
        }
