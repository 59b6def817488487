"""The simulated piano rig end to end: hub, plant and safety processes, the operator's session, MCAP.

``with PianoRig(gap) as rig: result = rig.run_episode(song, controller)`` plays one episode: the operator
resets the plant to the song's starting pose, then for each 10 Hz step asks the controller for joint
targets, publishes them, and waits until the plant has run the step's 8 ticks and every MIDI message up to
the step's end has arrived. The key state the controller sees and the F1 is scored on is rebuilt from MIDI
note events alone (note on sets a key, note off clears it), as the public code reads its MIDI keyboard.

Interaction is counted in rig (policy) steps in ``rig.steps``; a ``budget`` makes ``run_episode`` refuse an
episode that would exceed it. When the rig stops (the safety node's protective stop, or a plant that stops
answering) ``run_episode`` raises ``RigStopped`` (a UserError: one line, nonzero exit from the CLI).

Spawned node processes re-import the caller's main module: call this under ``if __name__ == "__main__":``
in scripts.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from dexray.actors.envs.piano import episode_metrics
from dexray.actors.hardware.node_process import NodeProcess
from dexray.actors.hardware.piano_messages import (
    MIDI_NOTE_OFF,
    MIDI_NOTE_ON,
    JointState,
    MidiEvent,
    PianoKeys,
    PolicyTarget,
    RigControl,
    SafetyStatus,
)
from dexray.actors.hardware.piano_physics import TICKS_PER_STEP, PianoGap
from dexray.actors.hardware.piano_plant import PianoPlantNode, PlantConfig
from dexray.actors.hardware.piano_safety import PianoSafetyNode, SafetyConfig
from dexray.actors.hardware.rig_common import RigProcesses
from dexray.assets.piano.keyboard import MIDI_LOW, NUM_KEYS
from dexray.assets.piano.songs import Song, wrist_path
from dexray.cluster.bus import Outbox
from dexray.cluster.errors import UserError


class RigStopped(UserError):
    """The rig stopped the hands (or stopped answering) in the middle of an episode."""


class BudgetExceeded(UserError):
    """An episode would take the rig past its interaction budget."""


@dataclass(frozen=True)
class RigConfig:
    rig: str = "piano"
    plant: PlantConfig = field(default_factory=PlantConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    step_timeout_s: float = 10.0  # wall time to wait for one step's joint state and MIDI


@dataclass
class RigView:
    """What a controller may see on the rig before step t: encoders, the wrist, the MIDI key state."""

    t: int
    q: np.ndarray  # (30,) encoder angles
    qd: np.ndarray  # (30,)
    wrist: np.ndarray  # (4,) slides relative to home, as the sim env reports them
    keys: np.ndarray  # (88,) bool, rebuilt from MIDI


class RigController(Protocol):
    def reset(self, song: Song, view: RigView) -> None: ...

    def act(self, view: RigView) -> tuple[np.ndarray, np.ndarray | None]:
        """Finger targets (30,) for the end of step ``view.t``; the base they are a residual on, or None."""

    def observe(self, view: RigView, next_view: RigView) -> None:
        """Called after each step with the state before and after it (residual RL collects transitions)."""


@dataclass
class RigEpisode:
    pressed: np.ndarray  # (T, 88) MIDI key state at the end of each step
    targets: np.ndarray  # (T, 30) finger targets the controller sent (before safety)
    q: np.ndarray  # (T + 1, 30) encoder angles before each step and after the last
    metrics: dict[str, float]
    safety: dict
    midi_events: int
    wall_s: float


def _initial_fingers(song: Song, scene) -> np.ndarray:
    return scene.finger_nominal.copy()


class PianoRig(RigProcesses):
    """The rig's processes and the operator's session (module doc; lifecycle: `RigProcesses`)."""

    def __init__(
        self,
        gap: PianoGap | None = None,
        config: RigConfig = RigConfig(),
        record: str | Path | None = None,
        budget: int | None = None,
    ):
        super().__init__(record)
        self.gap, self.config = gap or PianoGap(), config
        self.budget = budget
        self.steps = 0
        self.episodes = 0

    # --- lifecycle ---------------------------------------------------------------------------------

    def start(self) -> PianoRig:
        from dexray.assets.piano.scene import build_scene

        self.keys = PianoKeys(self.config.rig)
        self.scene = build_scene(self.gap.scene_params())
        self._launch(self.config.rig, ready_timeout_s=60.0)
        return self

    def _connect(self, session) -> None:
        self._state: JointState | None = None
        self._midi: deque = deque()
        self._midi_last_seq = -1
        self._status: SafetyStatus | None = None
        self._inbox(JointState.codec, self._on_state, self.keys.joint_state)
        self._inbox(MidiEvent.codec, self._on_midi, self.keys.midi)
        self._inbox(SafetyStatus.codec, self._on_status, self.keys.safety_status)
        self._target_out = Outbox(session, self.keys.target, PolicyTarget.codec, realtime=True, block=True)
        self._control_out = Outbox(session, self.keys.control, RigControl.codec, block=True)

    def _make_nodes(self, endpoint: str) -> list[NodeProcess]:
        cfg = self.config
        plant_cfg = PlantConfig(**{**vars(cfg.plant), "rig": cfg.rig})
        safety_cfg = SafetyConfig(**{**vars(cfg.safety), "rig": cfg.rig})
        return [
            NodeProcess(PianoPlantNode(plant_cfg, self.gap), endpoint, "piano-plant"),
            NodeProcess(PianoSafetyNode(safety_cfg), endpoint, "piano-safety"),
        ]

    def inject(self, command: str) -> None:
        """Send an operator request to the nodes ('mute_midi': the keyboard falls silent, for tests)."""
        self._control_out.send(command=command, episode=self.episodes, fingers=(), wrist=(), seed=0)

    # --- callbacks ---------------------------------------------------------------------------------

    def _on_state(self, msg: JointState, _recv: int) -> None:
        with self._cond:
            self._state = msg
            self._cond.notify_all()

    def _on_midi(self, msg: MidiEvent, _recv: int) -> None:
        with self._cond:
            if msg.kind in (MIDI_NOTE_ON, MIDI_NOTE_OFF):
                self._midi.append(msg)
            self._midi_last_seq = msg.seq
            self._cond.notify_all()

    def _on_status(self, msg: SafetyStatus, _recv: int) -> None:
        with self._cond:
            self._status = msg
            self._cond.notify_all()

    # --- one episode -------------------------------------------------------------------------------

    def _wait_state(self, episode: int, tick: int) -> JointState:
        deadline = time.monotonic() + self.config.step_timeout_s
        with self._cond:
            while True:
                s, st = self._state, self._status
                if st is not None and st.episode == episode and st.state == "stopped":
                    held = self._cond.wait_for(
                        lambda: (
                            self._state is not None and self._state.episode == episode and self._state.stopped
                        ),
                        timeout=2.0,
                    )
                    what = "the hands hold their pose" if held else "the plant did not confirm the stop"
                    raise RigStopped(f"the rig's safety node stopped the hands ({what}): {st.reason}")
                if (
                    s is not None
                    and s.episode == episode
                    and s.tick >= tick
                    and self._midi_last_seq >= s.midi_seq
                ):
                    if s.stopped and tick >= 0:
                        raise RigStopped(
                            "the rig's plant holds a protective stop (its command watchdog tripped)"
                        )
                    return s
                left = deadline - time.monotonic()
                if left <= 0:
                    what = "joint state" if s is None or s.tick < tick else "MIDI"
                    raise RigStopped(
                        f"the rig sent no {what} for {self.config.step_timeout_s:.0f} s (episode {episode}, "
                        f"tick {tick}); the plant or its keyboard stopped publishing"
                    )
                self._cond.wait(min(left, 0.05))

    def _wait_safety_reset(self, episode: int) -> None:
        """Targets travel at real-time priority and can overtake the (data-priority) reset on its way to the
        safety node, which drops targets of an episode it has not been reset to: the plant would then wait
        for commands that never come. So the first target waits until the node's status names the episode."""
        with self._cond:
            ok = self._cond.wait_for(
                lambda: self._status is not None and self._status.episode >= episode,
                timeout=self.config.step_timeout_s,
            )
        if not ok:
            raise RigStopped(
                f"the rig's safety node did not confirm the reset of episode {episode} within "
                f"{self.config.step_timeout_s:.0f} s"
            )

    def _apply_midi(self, keys: np.ndarray, up_to_tick: int) -> int:
        n = 0
        with self._cond:
            while self._midi and self._midi[0].tick <= up_to_tick:
                m = self._midi.popleft()
                if m.episode == self.episodes:
                    keys[m.note - MIDI_LOW] = m.kind == MIDI_NOTE_ON and m.velocity > 0
                    n += 1
        return n

    def _view(self, t: int, s: JointState, keys: np.ndarray) -> RigView:
        return RigView(t, np.asarray(s.q), np.asarray(s.qd), np.asarray(s.wrist), keys.copy())

    def run_episode(self, song: Song, controller: RigController, seed: int = 0) -> RigEpisode:
        """Play ``song`` once with ``controller`` (module doc); counts ``song.horizon`` rig steps."""
        T = song.horizon
        if self.budget is not None and self.steps + T > self.budget:
            raise BudgetExceeded(
                f"an episode of {T} steps would exceed the rig's budget ({self.steps}/{self.budget} used)"
            )
        self.episodes += 1
        ep = self.episodes
        path = wrist_path(song, self.scene.layout)
        start = time.monotonic()
        q0 = _initial_fingers(song, self.scene)
        with self._cond:
            self._midi.clear()
        self._control_out.send(
            command="reset",
            episode=ep,
            fingers=tuple(map(float, q0)),
            wrist=tuple(map(float, path[0].ravel())),
            seed=seed,
        )
        s = self._wait_state(ep, -1)
        self._wait_safety_reset(ep)
        keys = np.zeros(NUM_KEYS, dtype=bool)
        n_midi = 0
        view = self._view(0, s, keys)
        controller.reset(song, view)
        pressed = np.zeros((T, NUM_KEYS), dtype=bool)
        targets = np.zeros((T, 30))
        qs = np.zeros((T + 1, 30))
        qs[0] = view.q
        for t in range(T):
            fingers, base = controller.act(view)
            fingers = np.asarray(fingers, dtype=float)
            targets[t] = fingers
            self._target_out.send(
                episode=ep,
                step=t,
                fingers=tuple(map(float, fingers)),
                wrist=tuple(map(float, path[t].ravel())),
                base=() if base is None else tuple(map(float, base)),
            )
            last_tick = TICKS_PER_STEP * t + TICKS_PER_STEP - 1
            s = self._wait_state(ep, last_tick)
            n_midi += self._apply_midi(keys, last_tick)
            pressed[t] = keys
            nxt = self._view(t + 1, s, keys)
            qs[t + 1] = nxt.q
            controller.observe(view, nxt)
            view = nxt
            self.steps += 1
        self._control_out.send(command="idle", episode=ep, fingers=(), wrist=(), seed=0)
        status = vars(self._status) if self._status is not None and self._status.episode == ep else {}
        return RigEpisode(
            pressed=pressed,
            targets=targets,
            q=qs,
            metrics=episode_metrics(pressed, song.goal()),
            safety={k: v for k, v in status.items() if k not in ("seq", "stamp_ns")},
            midi_events=n_midi,
            wall_s=time.monotonic() - start,
        )
