"""The G1 plant node: the student's world (`G1VisionEnv`) free-running on the bus with the rig's look.

Clock: the plant runs in WBC ticks (``control_dt`` = 0.02 s of plant time, 5 per 0.1 s policy step) and
holds each tick to at least ``control_dt / pace`` of wall time (``pace`` 1: real time; 0: as fast as it
can); a tick that overruns (a starved CPU) is counted and not caught up later, so the plant never runs in
bursts the controller cannot follow. It never waits for the controller: at the start of each tick it
applies the newest safe command that arrived (accumulated into the WBC command exactly as the env's delta
mode does) and otherwise keeps the WBC command it has (the robot holds its last command). Every tick it
publishes the proprioception; every 5th tick (the policy rate) also the task's bookkeeping (stages,
cycles, failures: the env's own code) and, simulation only, the privileged state and the referee's status.
The head camera renders at ``camera_hz`` and each frame is published ``latency_s`` of plant time after its
capture. A controller that answers a policy-tick observation within the rest of that tick's wall time gets
its action applied with no plant-time delay, as in the env; a later one, one or more ticks later (the
plant reports the command ages).

The rig differs from the training simulation where a real robot would: the held-out look
(`VisualDRConfig.rig()`: light, colours, camera offset, table size, image quality), the camera latency
(the rig look's 0.12 s; training draws U(0, 0.16) s), and optionally the hand (``hand_dynamics``: a
saved fit's path, or "rig" for `hand_dynamics.RIG_HAND`; the env's own option, as in training).

Episodes: each ``start`` from the operator resets the world (a fresh start from the message's seed)
for an episode of at most the message's ``cycles`` counted cycles; the episode ends at its first
failure, its cycle count or its time limit, and the plant then waits for the next ``start``.

A stop command (from the safety node) zeroes the base velocity, freezes the arm and finger targets and
ignores commands until the next reset; the WBC keeps balancing. ``RigControl('mute_camera')`` silences the
camera (a fault for tests: a pulled cable).
"""

from __future__ import annotations

import math
import queue
import time
from dataclasses import dataclass, replace

import numpy as np

from dexray.actors.hardware.g1_messages import (
    CameraFrame,
    G1Keys,
    Privileged,
    Proprio,
    RigCommand,
    RigControl,
    TaskStatus,
    encode_rgb,
)
from dexray.cluster.bus import Inbox, Outbox


@dataclass(frozen=True)
class PlantConfig:
    rig: str = "g1"
    pace: float = 1.0  # plant seconds per wall second at most (0: as fast as possible)
    camera_hz: float = 25.0  # must divide the 50 Hz WBC rate
    latency_s: float | None = None  # camera latency; None: the rig look's (g1_visual_dr.RIG_LOOK)
    image_size: int = 64
    look: str = "rig"  # "rig" (held-out), "train" (drawn per episode from its seed) or "off" (nominal)
    max_seconds: float | None = None  # per episode; None: 30 s per cycle + 30 s (the teacher evaluation's)
    scene_seed: int = 0


def _floats(a) -> tuple[float, ...]:
    return tuple(float(x) for x in np.asarray(a, dtype=np.float64).ravel())


class G1World:
    """The vision env's world (its look, camera and hand), stepped per WBC tick through the env's public
    tick API (`apply_action`, `tick`, `update_task`, `observe`: the code path of the env's own step).

    The hand is the env's ``hand_dynamics`` option (a saved fit's path or "rig"), as in training. Each
    episode's limits are the env's own options, set before its reset: ``cycles`` counted cycles (the
    operator asks for the cycles its run still has to attempt) and ``max_seconds``.
    """

    def __init__(self, cfg: PlantConfig, hand_dynamics: str | None = None):
        from dexray.actors.envs.g1_vision import G1VisionEnv, VisionConfig
        from dexray.actors.envs.g1_visual_dr import RIG_LOOK, VisualDRConfig

        self.cfg = cfg
        self.dr = replace(VisualDRConfig.from_dict(cfg.look), latency=False)  # the plant delays the frames
        vision = VisionConfig(image_size=cfg.image_size, dr=self.dr)
        self.vision = G1VisionEnv(vision, scene_seed=cfg.scene_seed, hand_dynamics=hand_dynamics)
        self.env = self.vision.base
        if cfg.latency_s is not None:
            self.latency_s = float(cfg.latency_s)
        else:
            self.latency_s = float(RIG_LOOK["latency_s"] if self.dr.look == "rig" else vision.latency_s)
        self.n_control = self.env.n_control
        self.control_dt = self.env.wbc.control_dt
        self.rng = np.random.default_rng(0)  # the image noise; reseeded per episode

    def reset(self, seed: int, cycles: int = 1) -> None:
        """A fresh start for an episode of at most ``cycles`` counted cycles; the look is set (rig: the
        fixed held-out one; train: drawn from ``seed``)."""
        cycles = max(1, int(cycles))
        max_seconds = self.cfg.max_seconds if self.cfg.max_seconds is not None else 30.0 * (cycles + 1)
        self.env.cfg = replace(self.env.cfg, max_cycles=cycles, max_seconds=float(max_seconds))
        obs, _ = self.vision.reset(seed=seed)
        self.obs = {"proprio": obs["proprio"], "privileged": obs["privileged"]}
        self.tick, self.done, self.metrics = 0, False, None
        self.rng = np.random.default_rng(seed)

    def apply(self, action: np.ndarray) -> None:
        """Accumulate one delta action into the WBC command (the env's `apply_action`)."""
        self.env.apply_action(action)

    def hold(self) -> None:
        """A protective stop: no walking; arm and finger targets stay where they are."""
        self.env.command[:3] = 0.0

    def step_tick(self) -> bool:
        """One WBC period; every `n_control` ticks the env's task bookkeeping. True on a policy tick."""
        env = self.env
        env.tick()
        self.tick += 1
        if self.tick % self.n_control:
            return False
        u = env.update_task()
        if u.terminated or u.truncated:
            self.done, self.metrics = True, env.episode_metrics()
        self.obs = env.observe()
        return True

    def proprio(self) -> np.ndarray:
        return self.env.observe()["proprio"] if self.tick % self.n_control else self.obs["proprio"]

    def frame(self) -> np.ndarray:
        """The head camera now, with the look's image quality (the rig look: fixed values, sensor noise)."""
        from dexray.actors.envs.g1_visual_dr import augment, sample_image_params

        rgb = self.vision.render_camera()
        if self.dr.image:
            rgb = augment(rgb, sample_image_params(self.rng, self.dr, 1), self.rng)
        return rgb

    def failure_name(self) -> str:
        from dexray.actors.envs.g1_placepick import FAILURES

        return FAILURES[self.env.failure - 1] if self.env.failure > 0 else ""


class G1PlantNode:
    """The plant as a node: ``setup(session)`` then ``run(stop)``; see the module docstring."""

    def __init__(self, config: PlantConfig = PlantConfig(), hand_dynamics: str | None = None):
        if config.camera_hz <= 0 or config.pace < 0:
            raise ValueError("camera_hz must be positive and pace non-negative")
        self.config, self.hand_dynamics = config, hand_dynamics

    def setup(self, session) -> None:
        from dexray.actors.envs.g1_obs import OBS_LAYOUT

        cfg = self.config
        self.layout = OBS_LAYOUT
        self.world = G1World(cfg, self.hand_dynamics)
        ticks = 1.0 / (cfg.camera_hz * self.world.control_dt)
        if abs(ticks - round(ticks)) > 1e-6 or round(ticks) < 1:
            raise ValueError(
                f"camera_hz {cfg.camera_hz} does not divide the {1 / self.world.control_dt} Hz WBC"
            )
        self.camera_every = round(ticks)
        self.latency_ticks = max(0, round(self.world.latency_s / self.world.control_dt))
        keys = G1Keys(cfg.rig)
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        out = lambda k, c: Outbox(session, k, c, realtime=True, block=True)  # noqa: E731
        self.frame_out = out(keys.frame, CameraFrame.codec)
        self.proprio_out = out(keys.proprio, Proprio.codec)
        self.priv_out = out(keys.privileged, Privileged.codec)
        self.task_out = out(keys.task, TaskStatus.codec)
        self.cmd_in = Inbox(RigCommand.codec, lambda m, t: self.events.put(("command", m)))
        self.control_in = Inbox(RigControl.codec, lambda m, t: self.events.put(("control", m)))
        self.cmd_in.subscribe(session, keys.command)
        self.control_in.subscribe(session, keys.control)

    # --- events ------------------------------------------------------------------------------------
    def _drain(self) -> None:
        while True:
            try:
                kind, msg = self.events.get_nowait()
            except queue.Empty:
                return
            if kind == "control":
                self._on_control(msg)
            elif msg.episode == self.episode and self.running:
                if msg.stop:
                    if not self.stopped:
                        self.stops += 1
                    self.stopped, self.pending = True, None
                    self.world.hold()
                elif self.stopped:
                    self.ignored += 1
                else:
                    if self.pending is not None:
                        self.overwritten += 1  # two commands within one tick: the newer one wins
                    self.pending = msg

    def _on_control(self, msg: RigControl) -> None:
        if msg.command == "start":
            self.world.reset(int(msg.seed), int(msg.cycles))
            self.episode, self.running = msg.episode, True
            self.stopped, self.muted, self.pending = False, False, None
            self.frames: list[tuple[int, int, float, np.ndarray]] = []  # (release tick, capture...)
            self.ep_frames = self.ep_applied = 0
            self.t0_wall = time.monotonic()
            self.t0_stamp = time.time_ns()
            self._capture()
            self._publish_policy_tick()
            self._publish_frames()
            self._publish_proprio()
        elif msg.command == "mute_camera":
            self.muted = True
        elif msg.command == "idle":
            self.running = False

    # --- publishing --------------------------------------------------------------------------------
    def _sim_time(self) -> float:
        return self.world.tick * self.world.control_dt

    def _capture(self) -> None:
        w = self.world
        t0 = time.process_time()
        rgb = w.frame()
        self.render_s += time.process_time() - t0
        self.frames.append((w.tick + self.latency_ticks, w.tick, time.time_ns(), rgb))

    def _publish_frames(self) -> None:
        w = self.world
        while self.frames and self.frames[0][0] <= w.tick:
            _, tick, stamp, rgb = self.frames.pop(0)
            if self.muted:
                continue
            h, wd = rgb.shape[:2]
            self.frame_out.send(
                stamp_ns=stamp,
                episode=self.episode,
                tick=tick,
                sim_time=tick * w.control_dt,
                latency_s=(w.tick - tick) * w.control_dt,
                width=wd,
                height=h,
                encoding="rgb8",
                step=3 * wd,
                data=encode_rgb(rgb),
            )
            self.ep_frames += 1
            self.frames_sent += 1

    def _publish_proprio(self) -> None:
        w = self.world
        p = np.asarray(w.proprio(), dtype=np.float64)
        valid = bool(np.all(np.isfinite(p)))
        self.proprio_out.send(
            episode=self.episode,
            tick=w.tick,
            sim_time=self._sim_time(),
            layout=self.layout,
            proprio=_floats(np.where(np.isfinite(p), p, 0.0)),
            valid=valid,
            stopped=self.stopped,
        )

    def _publish_policy_tick(self) -> None:
        w, env = self.world, self.world.env
        self.priv_out.send(
            episode=self.episode,
            tick=w.tick,
            sim_time=self._sim_time(),
            layout=self.layout,
            privileged=_floats(np.nan_to_num(w.obs["privileged"], nan=0.0, posinf=10.0, neginf=-10.0)),
        )
        wall = time.monotonic() - self.t0_wall
        attempted = env.cycles + int(env.failure > 0 and not env.task.bootstrap)
        self.task_out.send(
            episode=self.episode,
            tick=w.tick,
            sim_time=self._sim_time(),
            stage=int(env.task.stage),
            cycles=int(env.cycles),
            cycles_attempted=int(attempted),
            bootstrap=bool(env.task.bootstrap),
            cycle_times=_floats(env.cycle_times),
            done=bool(w.done),
            failure=w.failure_name(),
            stopped=self.stopped,
            realtime_factor=self._sim_time() / wall if wall > 0 else 0.0,
            frames=self.ep_frames,
            commands_applied=self.ep_applied,
        )

    # --- the loop ----------------------------------------------------------------------------------
    def _tick(self) -> None:
        w = self.world
        if self.pending is not None and not self.stopped:
            w.apply(np.asarray(self.pending.action))
            self.command_age_ticks.append(w.tick - self.pending.obs_tick)
            self.pending = None
            self.ep_applied += 1
            self.applied += 1
        elif not self.stopped:
            self.held += 1
        policy_tick = w.step_tick()
        self.ticks += 1
        if w.tick % self.camera_every == 0:
            self._capture()
        if policy_tick:
            self._publish_policy_tick()
        self._publish_frames()
        self._publish_proprio()
        if w.done:
            self.running = False
            self.episodes += 1

    def run(self, stop) -> dict:
        cfg = self.config
        self.episode, self.running, self.stopped, self.muted, self.pending = -1, False, False, False, None
        self.ticks = self.applied = self.held = self.ignored = self.overwritten = self.stops = 0
        self.frames_sent = self.episodes = self.overruns = 0
        self.render_s, self.command_age_ticks = 0.0, []
        self.frames = []
        period = self.world.control_dt / cfg.pace if cfg.pace > 0 else 0.0
        busy_s, wall_start = 0.0, time.monotonic()
        while not stop.is_set():
            self._drain()
            if not self.running:
                time.sleep(0.01)
                continue
            t_tick = time.monotonic()
            c0 = time.process_time()
            self._tick()
            busy_s += time.process_time() - c0
            if period > 0:  # each tick lasts at least a period; an overrun is not caught up (no bursts)
                if time.monotonic() - t_tick < period:
                    self._sleep_until(t_tick + period, stop)
                else:
                    self.overruns += 1
            elif time.monotonic() - t_tick < 1e-4:
                time.sleep(0)
        ages = np.asarray(self.command_age_ticks, dtype=float)
        wall = time.monotonic() - wall_start
        return {
            "ticks": self.ticks,
            "episodes": self.episodes,
            "commands_applied": self.applied,
            "ticks_without_command": self.held,
            "commands_ignored_stopped": self.ignored,
            "commands_overwritten": self.overwritten,
            "stops": self.stops,
            "frames_published": self.frames_sent,
            "tick_overruns": self.overruns,
            "cpu_s": busy_s,
            "render_cpu_s": self.render_s,
            "wall_s": wall,
            "command_age_ticks_mean": float(ages.mean()) if len(ages) else math.nan,
            "command_age_ticks_max": float(ages.max()) if len(ages) else math.nan,
            "command_inbox": self.cmd_in.stats(),
        }

    def _sleep_until(self, due: float, stop) -> None:
        """Sleep to the tick's deadline, but take commands as they come (they apply at the next tick)."""
        while True:
            left = due - time.monotonic()
            if left <= 0 or stop.is_set():
                return
            time.sleep(min(left, 0.005))
