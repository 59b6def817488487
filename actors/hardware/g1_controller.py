"""The G1 rig's controller node: a policy file driving the robot from what the bus brings it.

`load_g1_controller(path)` is the one seam: it reads the file's format and returns

- a student (`learners.student_nets`, "dexray-g1-student/1"): acts on the newest camera frame and the
  proprioception, keeping its history (frame stack / LSTM state) across steps, reset per episode; or
- the privileged teacher (`cluster.g1.TeacherPolicy`, "dexray-g1-teacher/1"), for checking the rig before a
  student exists: it needs the SIMULATION-ONLY privileged channel, which a real robot does not have.

Any other file is one `UserError` line. The node acts on every policy tick of the plant's proprioception
(every 5th WBC tick); when it falls behind it acts on the newest one and counts the ones it skipped. A
student does not act on a frame older than ``max_frame_age_s`` of plant time (it never drives blind).
"""

from __future__ import annotations

import math
import queue
import time
from pathlib import Path

import numpy as np

from dexray.actors.hardware.g1_messages import (
    CameraFrame,
    G1Keys,
    PolicyAction,
    Privileged,
    Proprio,
    decode_rgb,
)
from dexray.cluster.bus import Inbox, Outbox
from dexray.cluster.errors import UserError

TEACHER_FORMAT, STUDENT_FORMAT = "dexray-g1-teacher/1", "dexray-g1-student/1"


class TeacherController:
    """The privileged teacher on the rig (sim only): proprio ‖ privileged → action."""

    kind, needs_privileged, needs_rgb, image_size = "teacher", True, False, None

    def __init__(self, path: str | Path):
        from dexray.cluster.g1 import TeacherPolicy

        self.policy = TeacherPolicy.load(path)

    def reset(self) -> None:
        pass

    def act(self, rgb, proprio: np.ndarray, privileged: np.ndarray) -> np.ndarray:
        return self.policy.act(np.concatenate([proprio, privileged]).astype(np.float32))


class StudentController:
    """A VIRAL student: newest RGB frame + proprio → action, its history kept between steps."""

    kind, needs_privileged, needs_rgb = "student", False, True

    def __init__(self, path: str | Path):
        import torch

        from dexray.learners.student_nets import load_student

        torch.set_num_threads(1)
        self.torch = torch
        self.policy = load_student(path)
        self.image_size = int(self.policy.cfg.image_size)
        self.state = None

    def reset(self) -> None:
        self.state = self.policy.initial_state(1)

    def act(self, rgb: np.ndarray, proprio: np.ndarray, privileged) -> np.ndarray:
        with self.torch.no_grad():
            a, self.state = self.policy.step(
                np.ascontiguousarray(rgb)[None], np.asarray(proprio, dtype=np.float32)[None], self.state
            )
        return a[0].numpy().astype(np.float64)


def policy_format(path: str | Path) -> str:
    """The ``format`` of a dexray .npz policy file, or a UserError naming what is wrong with it."""
    import json

    path = Path(path)
    if not path.is_file():
        raise UserError(f"no policy file at {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
    except (OSError, ValueError, KeyError, json.JSONDecodeError, EOFError):
        raise UserError(f"{path} is not a dexray G1 policy file (a teacher.npz or a student file)") from None
    return str(meta.get("format") if isinstance(meta, dict) else None)


def load_g1_controller(path: str | Path):
    """A `StudentController` or `TeacherController` for the file at ``path`` (module doc)."""
    fmt = policy_format(path)
    if fmt == STUDENT_FORMAT:
        return StudentController(path)
    if fmt == TEACHER_FORMAT:
        return TeacherController(path)
    raise UserError(
        f"{path}: format {fmt!r} is not a G1 policy the rig runs ({STUDENT_FORMAT!r} or {TEACHER_FORMAT!r})"
    )


class G1ControllerNode:
    """The policy on the bus; ``setup(session)`` then ``run(stop)`` (module doc)."""

    def __init__(
        self, policy_path: str | Path, rig: str = "g1", ticks_per_step: int = 5, max_frame_age_s: float = 0.5
    ):
        """``max_frame_age_s``: plant time after which a frame is too old to act on (a stalled camera)."""
        self.policy_path, self.rig, self.ticks_per_step = str(policy_path), rig, ticks_per_step
        self.max_frame_age_s = max_frame_age_s

    def setup(self, session) -> None:
        self.ctrl = load_g1_controller(self.policy_path)
        keys = G1Keys(self.rig)
        self.obs: queue.SimpleQueue = queue.SimpleQueue()
        self.privileged: dict[int, Privileged] = {}
        self.frame: CameraFrame | None = None
        self.episode = -1
        self.action_out = Outbox(session, keys.action, PolicyAction.codec, realtime=True, block=True)
        self.proprio_in = Inbox(Proprio.codec, self._on_proprio).subscribe(session, keys.proprio)
        self.frame_in = None
        if self.ctrl.needs_rgb:
            self.frame_in = Inbox(CameraFrame.codec, self._on_frame).subscribe(session, keys.frame)
        self.priv_in = None
        if self.ctrl.needs_privileged:  # SIMULATION ONLY (module doc)
            self.priv_in = Inbox(Privileged.codec, self._on_privileged).subscribe(session, keys.privileged)

    def _on_proprio(self, msg: Proprio, _recv: int) -> None:
        if msg.tick % self.ticks_per_step == 0:
            self.obs.put(msg)

    def _on_frame(self, msg: CameraFrame, _recv: int) -> None:
        self.frame = msg

    def _on_privileged(self, msg: Privileged, _recv: int) -> None:
        self.privileged[msg.tick] = msg
        for t in [t for t in self.privileged if t < msg.tick - 10 * self.ticks_per_step]:
            del self.privileged[t]

    def _privileged_for(self, msg: Proprio, timeout_s: float = 0.2) -> Privileged | None:
        deadline = time.monotonic() + timeout_s
        while True:
            p = self.privileged.get(msg.tick)
            if p is not None and p.episode == msg.episode:
                return p
            if time.monotonic() > deadline:
                return None
            time.sleep(0.0005)

    def _act(self, msg: Proprio) -> None:
        priv = rgb = None
        frame_seq = -1
        if self.ctrl.needs_privileged:
            priv = self._privileged_for(msg)
            if priv is None:
                self.no_privileged += 1
                return
        if self.ctrl.needs_rgb:
            f = self.frame
            if f is None or f.episode != msg.episode or msg.sim_time - f.sim_time > self.max_frame_age_s:
                self.no_frame += 1  # no (fresh) frame: no action; the safety node's watchdog sees the silence
                return
            rgb, frame_seq = decode_rgb(f), f.seq
            self.frame_age_s.append(msg.sim_time - f.sim_time)
        t0 = time.perf_counter()
        action = self.ctrl.act(
            rgb,
            np.asarray(msg.proprio, dtype=np.float32),
            None if priv is None else np.asarray(priv.privileged),
        )
        compute_us = (time.perf_counter() - t0) * 1e6
        self.compute_us.append(compute_us)
        action = np.asarray(action, dtype=np.float64).ravel()
        valid = bool(np.all(np.isfinite(action)))
        self.action_out.send(
            episode=msg.episode,
            obs_tick=msg.tick,
            obs_sim_time=msg.sim_time,
            obs_stamp_ns=msg.stamp_ns,
            frame_seq=frame_seq,
            action=tuple(float(x) for x in np.where(np.isfinite(action), action, 0.0)),
            valid=valid,
            compute_us=compute_us,
        )
        self.actions += 1

    def run(self, stop) -> dict:
        self.actions = self.skipped = self.no_frame = self.no_privileged = self.stale = 0
        self.compute_us: list[float] = []
        self.frame_age_s: list[float] = []
        while not stop.is_set():
            try:
                msg = self.obs.get(timeout=0.02)
            except queue.Empty:
                continue
            while not self.obs.empty():  # behind: act on the newest observation only
                msg = self.obs.get()
                self.skipped += 1
            if msg.episode > self.episode:  # a new episode: the plant's first observation of it
                self.episode = msg.episode
                self.ctrl.reset()
            if msg.episode != self.episode or msg.stopped:
                self.stale += 1
                continue
            self._act(msg)
        c = np.asarray(self.compute_us)
        ages = np.asarray(self.frame_age_s)
        return {
            "policy": self.ctrl.kind,
            "actions": self.actions,
            "skipped_observations": self.skipped,
            "no_frame": self.no_frame,
            "no_privileged": self.no_privileged,
            "compute_p50_us": float(np.percentile(c, 50)) if len(c) else math.nan,
            "compute_p99_us": float(np.percentile(c, 99)) if len(c) else math.nan,
            "frame_age_mean_s": float(ages.mean()) if len(ages) else math.nan,
            "proprio_inbox": self.proprio_in.stats(),
        }
