"""The simulated G1 rig end to end: hub, plant, safety and controller processes, the operator, MCAP.

``with G1Rig(policy_path, config, record=...) as rig: result = rig.run_cycles(n, seed)`` runs the paper's
protocol: n place-pick cycles attempted, over as many episodes as it takes. Each episode is a fresh start
(seeds seed, seed + 1, …) asked for the cycles still to attempt; it ends at its first failure (dropped,
knocked, a stage timeout, a fall the safety node did not catch first), and the next episode goes on. A
safety stop ends the run. ``max_episodes`` bounds it (the fresh start's bootstrap pick is not a cycle, so
a policy failing there attempts nothing).

One episode (`run_episode`): the operator arms the safety node for the episode (and waits for its status
to name it), starts the plant, then only watches: the referee's `TaskStatus` (simulation only) for cycles
and the end of the episode, the `SafetyStatus` for a stop. The episode ends when the plant's world ends
it (a failure, the cycle count, the time limit), when the safety node stops the robot (a fault or a
watchdog: the result names it), or when the plant stops reporting. ``inject`` sends an operator fault.

Scoring (`episode_row`, `summarize_cycles`): a cycle is attempted when it completes or fails; a cycle
cut off by the episode's time limit or by a safety stop failed. An episode that ends in the bootstrap
attempted no cycle (``bootstrap_failed``). ``consecutive_cycles`` is the longest run of successes with no
failure of any kind in between, across episodes; ``cycle_time_s`` the mean over successful cycles.

Spawned node processes re-import the caller's main module: call this under ``if __name__ == "__main__":``
in scripts.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from dexray.actors.hardware.g1_controller import G1ControllerNode, load_g1_controller
from dexray.actors.hardware.g1_messages import G1Keys, RigControl, SafetyStatus, TaskStatus
from dexray.actors.hardware.g1_plant import G1PlantNode, PlantConfig
from dexray.actors.hardware.g1_safety import G1SafetyNode, SafetyConfig
from dexray.actors.hardware.node_process import NodeProcess
from dexray.actors.hardware.rig_common import RigProcesses
from dexray.cluster.bus import Outbox
from dexray.cluster.errors import UserError


class RigStopped(UserError):
    """The rig stopped answering (no referee status from the plant)."""


@dataclass(frozen=True)
class RigConfig:
    rig: str = "g1"
    plant: PlantConfig = field(default_factory=PlantConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    status_timeout_s: float = 20.0  # wall time without a referee status from a running plant


class G1Rig(RigProcesses):
    """The rig's processes and the operator's session (module doc; lifecycle: `RigProcesses`)."""

    recorder_settle_s = 0.2  # wall time for the last messages in flight (camera frames too) to reach it

    def __init__(
        self,
        policy_path: str | Path,
        config: RigConfig = RigConfig(),
        record: str | Path | None = None,
        hand_dynamics: str | None = None,
    ):
        super().__init__(record)
        self.policy_path, self.config, self.hand_dynamics = str(policy_path), config, hand_dynamics
        self.controller = load_g1_controller(self.policy_path)  # a wrong file: one line, here, not in a child
        self.episodes = 0

    # --- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> G1Rig:
        cfg = self.config
        plant_cfg = replace(cfg.plant, rig=cfg.rig)
        if self.controller.image_size is not None:  # frames of the size the student was trained on
            plant_cfg = replace(plant_cfg, image_size=self.controller.image_size)
        self.plant_config = plant_cfg
        self.keys = G1Keys(cfg.rig)
        self._launch(cfg.rig, ready_timeout_s=120.0)
        return self

    def _connect(self, session) -> None:
        self._task: TaskStatus | None = None
        self._task_recv = 0.0
        self._safety: SafetyStatus | None = None
        self._inbox(TaskStatus.codec, self._on_task, self.keys.task)
        self._inbox(SafetyStatus.codec, self._on_safety, self.keys.safety_status)
        self._control_out = Outbox(session, self.keys.control, RigControl.codec, block=True)

    def _make_nodes(self, endpoint: str) -> list[NodeProcess]:
        cfg = self.config
        return [
            NodeProcess(G1PlantNode(self.plant_config, self.hand_dynamics), endpoint, "g1-plant"),
            NodeProcess(G1SafetyNode(replace(cfg.safety, rig=cfg.rig)), endpoint, "g1-safety"),
            NodeProcess(G1ControllerNode(self.policy_path, cfg.rig), endpoint, "g1-controller"),
        ]

    def inject(self, command: str) -> None:
        """An operator request to the nodes ('mute_camera': the camera falls silent, for tests)."""
        self._control_out.send(command=command, episode=self.episodes, seed=0, cycles=0)

    # --- callbacks ---------------------------------------------------------------------------------
    def _on_task(self, msg: TaskStatus, _recv: int) -> None:
        with self._cond:
            self._task, self._task_recv = msg, time.monotonic()
            self._cond.notify_all()

    def _on_safety(self, msg: SafetyStatus, _recv: int) -> None:
        with self._cond:
            self._safety = msg
            self._cond.notify_all()

    # --- one episode -------------------------------------------------------------------------------
    def _wait(self, pred, timeout_s: float, what: str):
        with self._cond:
            if not self._cond.wait_for(pred, timeout=timeout_s):
                raise RigStopped(f"the G1 rig did not {what} within {timeout_s:.0f} s")

    def run_cycles(self, cycles: int, seed: int = 0, max_episodes: int | None = None) -> dict:
        """Attempt ``cycles`` cycles over episodes of seeds seed, seed + 1, … (module doc); at most
        ``max_episodes`` episodes (default 2 × cycles + 3). The result: `summarize_cycles`."""
        episode = lambda s, n: self.run_episode(seed=s, cycles=n)  # noqa: E731
        return summarize_cycles(attempt_cycles(episode, cycles, seed, max_episodes), cycles)

    def run_episode(self, seed: int = 0, cycles: int = 1, inject_at: dict[float, str] | None = None) -> dict:
        """One episode from a fresh start with ``seed``, of at most ``cycles`` counted cycles;
        ``inject_at`` {plant time s: operator fault}. The result: `episode_row`."""
        self.episodes += 1
        ep, t_out = self.episodes, self.config.status_timeout_s
        pending = sorted((inject_at or {}).items())
        self._control_out.send(command="reset", episode=ep, seed=seed, cycles=cycles)
        self._wait(
            lambda: self._safety is not None and self._safety.episode == ep, t_out, "arm its safety node"
        )
        start = time.monotonic()
        self._control_out.send(command="start", episode=ep, seed=seed, cycles=cycles)
        self._wait(lambda: self._task is not None and self._task.episode == ep, t_out, "start the plant")
        stop_seen = None
        with self._cond:
            while True:
                task, safety = self._task, self._safety
                while pending and task.sim_time >= pending[0][0]:
                    self._cond.release()
                    try:
                        self.inject(pending.pop(0)[1])
                    finally:
                        self._cond.acquire()
                if task.done:
                    break
                if safety is not None and safety.episode == ep and safety.state == "stopped":
                    stop_seen = stop_seen or time.monotonic()
                    if task.stopped or time.monotonic() - stop_seen > 2.0:
                        break  # the plant holds the stop (or did not confirm it within 2 s)
                if time.monotonic() - self._task_recv > t_out:
                    raise RigStopped(
                        f"the G1 plant sent no status for {t_out:.0f} s (episode {ep}); it stopped answering"
                    )
                self._cond.wait(0.05)
        wall = time.monotonic() - start
        self._control_out.send(command="idle", episode=ep, seed=seed, cycles=0)
        safety = safety if safety is not None and safety.episode == ep else None
        return episode_row(task, safety, wall, cycles, seed)


def attempt_cycles(run_episode, cycles: int, seed: int = 0, max_episodes: int | None = None) -> list[dict]:
    """The protocol's loop: ``run_episode(seed, cycles_left) -> row`` (`episode_row`) for seeds seed,
    seed + 1, … until ``cycles`` cycles were attempted, a safety stop, or ``max_episodes`` (default
    2 × cycles + 3) episodes; returns the rows."""
    if cycles < 1:
        raise UserError(f"cycles must be at least 1, got {cycles}")
    limit = 2 * cycles + 3 if max_episodes is None else int(max_episodes)
    if limit < 1:
        raise UserError(f"max_episodes must be at least 1, got {max_episodes}")
    rows: list[dict] = []
    attempted = 0
    while attempted < cycles and len(rows) < limit:
        row = run_episode(seed + len(rows), cycles - attempted)
        rows.append(row)
        attempted += row["cycles_attempted"]
        if row["ended_by"] == "safety_stop":
            break
    return rows


def episode_row(task: TaskStatus, safety: SafetyStatus | None, wall_s: float, cycles: int, seed: int) -> dict:
    """One episode's row from its last referee status and safety status (scoring: module doc)."""
    stopped = safety is not None and safety.state == "stopped"
    limited = task.done and not task.failure and task.cycles < cycles  # the time limit cut a cycle off
    if stopped:
        ended_by = "safety_stop"
    elif task.failure:
        ended_by = "failure"
    else:
        ended_by = "time_limit" if limited else "cycles"
    if task.failure:
        failure = task.failure
    elif stopped and not task.done:
        failure = "safety_stop"
    else:
        failure = "time_limit" if limited else ""
    failed_cycle = bool(failure) and not task.bootstrap
    times = list(task.cycle_times)
    attempted = int(task.cycles) + int(failed_cycle)
    return {
        "seed": int(seed),
        "cycles_asked": int(cycles),
        "cycles_attempted": attempted,
        "cycles_succeeded": int(task.cycles),
        "cycle_time_s": float(np.mean(times)) if times else math.nan,
        "cycle_times_s": times,
        "ended_by": ended_by,
        "failure": failure,
        "bootstrap_failed": bool(failure) and bool(task.bootstrap),
        "stage": int(task.stage),
        "safety": {
            "state": safety.state if safety else "unknown",
            "fault": safety.fault if safety else "",
            "reason": safety.reason if safety else "",
            "commands": safety.commands if safety else 0,
            "clipped_entries": safety.clipped_entries if safety else 0,
            "rate_violations": safety.rate_violations if safety else 0,
            "max_tilt_rad": safety.max_tilt_rad if safety else math.nan,
        },
        "sim_time_s": task.sim_time,
        "wall_s": wall_s,
        "realtime_factor": task.realtime_factor,
        "frames": task.frames,
        "frame_rate_hz_sim": task.frames / task.sim_time if task.sim_time > 0 else math.nan,
        "frame_rate_hz_wall": task.frames / wall_s if wall_s > 0 else math.nan,
        "commands_applied": task.commands_applied,
    }


def summarize_cycles(rows: list[dict], cycles: int) -> dict:
    """The run's figures from its episodes' rows (`episode_row`), in order (scoring: module doc)."""
    attempted = sum(r["cycles_attempted"] for r in rows)
    succeeded = sum(r["cycles_succeeded"] for r in rows)
    best = run = 0
    for r in rows:  # an episode's successes come first; anything but its cycle count ends it in a failure
        run += r["cycles_succeeded"]
        best = max(best, run)
        if r["ended_by"] != "cycles":
            run = 0
    times = [t for r in rows for t in r["cycle_times_s"]]
    if rows and rows[-1]["ended_by"] == "safety_stop":
        ended_by = "safety_stop"
    else:
        ended_by = "cycles" if attempted >= cycles else "episode_limit"
    sim = sum(r["sim_time_s"] for r in rows)
    wall = sum(r["wall_s"] for r in rows)
    frames = sum(r["frames"] for r in rows)
    return {
        "cycles_requested": int(cycles),
        "cycles_attempted": int(attempted),
        "cycles_succeeded": int(succeeded),
        "consecutive_cycles": int(best),
        "cycle_time_s": float(np.mean(times)) if times else math.nan,
        "cycle_times_s": times,
        "cycle_success": succeeded / attempted if attempted else math.nan,
        "episodes": len(rows),
        "bootstrap_failures": sum(r["bootstrap_failed"] for r in rows),
        "failures": dict(Counter(r["failure"] for r in rows if r["failure"] and not r["bootstrap_failed"])),
        "ended_by": ended_by,
        "safety": rows[-1]["safety"] if rows else {"state": "unknown"},
        "sim_time_s": sim,
        "wall_s": wall,
        "realtime_factor": sim / wall if wall > 0 else math.nan,
        "frames": frames,
        "frame_rate_hz_sim": frames / sim if sim > 0 else math.nan,
        "frame_rate_hz_wall": frames / wall if wall > 0 else math.nan,
        "commands_applied": sum(r["commands_applied"] for r in rows),
        "per_episode": rows,
    }
