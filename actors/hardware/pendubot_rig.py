"""The simulated LW-RCP pendubot rig end to end: hub, plant and controller processes, operator, recorder.

:func:`run_hil_scenario` plays the paper's protocol (swing-up, −30°, +30°, 0°, push, recovery; see
:class:`Timeline`) against a controller or a PolicyBundle, with every node in its own process
talking only over Zenoh on loopback, records every channel to MCAP and scores the run.

Spawned processes re-import the caller's main module: call it under ``if __name__ == "__main__":``
in scripts. A controller object is pickled into the controller process.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from dexray.actors.hardware.node_process import NodeProcess, start_together
from dexray.actors.hardware.pendubot_controller import (
    ControllerConfig,
    PendubotControllerNode,
    load_controller,
)
from dexray.actors.hardware.pendubot_keys import PendubotKeys
from dexray.actors.hardware.pendubot_metrics import Timeline, scenario_metrics
from dexray.actors.hardware.pendubot_physics import RigGap
from dexray.actors.hardware.pendubot_plant import PendubotPlantNode, PlantConfig
from dexray.cluster.bus import Hub, Inbox, Outbox, open_session
from dexray.cluster.codecs import EncoderState, MotorStatus, Push, Target
from dexray.cluster.errors import UserError
from dexray.cluster.recorder import McapRecorder

__all__ = ["RigGap", "Timeline", "run_hil_scenario"]


class _StateLog:
    """Every state the operator station sees, as columns (for scoring)."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, float, float, float, float]] = []

    def __call__(self, m: EncoderState, _recv_ns: int) -> None:
        self.rows.append((m.stamp_ns, m.theta1, m.theta2, m.dtheta1, m.dtheta2))


def _operator(session, keys: PendubotKeys, timeline: Timeline, t0_ns: int, seconds: float) -> int:
    """Enter targets and the push at their times, re-sending the target periodically; returns pushes sent."""
    target_out = Outbox(session, keys.target, Target.codec)
    push_out = Outbox(session, keys.push, Push.codec)
    events = [(t, "target", deg) for t, deg in timeline.targets_deg if t < seconds]
    if timeline.push_at_s is not None and timeline.push_at_s < seconds:
        events.append((timeline.push_at_s, "push", timeline.push_torque_nm))
    events.sort(key=lambda e: e[0])
    current, next_repeat, pushes = None, 0.0, 0
    while True:
        now = (time.time_ns() - t0_ns) * 1e-9
        if now >= seconds:
            break
        while events and events[0][0] <= now:
            _, kind, value = events.pop(0)
            if kind == "target":
                current = value
                target_out.send(degrees=float(value))
                next_repeat = now + timeline.target_repeat_s
            else:
                push_out.send(torque_nm=float(value), duration_s=timeline.push_duration_s)
                pushes += 1
        if current is not None and now >= next_repeat:
            target_out.send(degrees=float(current))
            next_repeat = now + timeline.target_repeat_s
        wake = min([seconds, next_repeat] + [e[0] for e in events[:1]])
        time.sleep(max(0.0, min(0.05, wake - now)))
    target_out.close()
    push_out.close()
    return pushes


def _check_inputs(controller_or_policy_path: Any, record) -> None:
    """Fail fast, in the caller's process, on what the user can fix."""
    if record is not None and Path(record).is_dir():
        raise UserError(f"record path {record} is a directory; give a file name such as run.mcap")
    if isinstance(controller_or_policy_path, str | os.PathLike):
        if not Path(controller_or_policy_path).is_file():
            raise UserError(f"no policy bundle at {controller_or_policy_path}")
        load_controller(controller_or_policy_path)  # a malformed bundle: UserError here, not a crash there
    elif not (callable(controller_or_policy_path) and hasattr(controller_or_policy_path, "reset")):
        raise UserError("a controller needs reset(n) and __call__(x, target); or pass a PolicyBundle path")


def run_hil_scenario(
    controller_or_policy_path: Any,
    seconds: float | None = None,
    record: str | os.PathLike | None = None,
    rate_hz: float = 1000.0,
    gap: RigGap | None = None,
    seed: int = 0,
    *,
    timeline: Timeline | None = None,
    plant: PlantConfig | None = None,
    controller: ControllerConfig | None = None,
    rig: str = "pendubot",
) -> dict:
    """Run the HIL scenario for ``seconds`` (default: the timeline's end) and return its metrics.

    Metrics: ``swingup_time_s``, ``hold_error_rad`` (the worse of θ1 and θ1+θ2), ``hold_error_by_target``,
    ``recovered``, ``cmd_latency_p50_ms``/``p99`` (state sampled → command applied at the plant),
    ``missed_deadlines`` (plant ticks more than one period late), jitter, malformed/dropped
    counts, ``watchdog_trips``, the raw node statistics under ``plant`` and ``controller``, and two
    arrays for plots: ``measured`` ``[n, 5]`` (t, θ1, θ2, θ̇1, θ̇2 as the operator station received them)
    and ``truth`` (the plant's true state every ``PlantConfig.truth_every`` steps, same columns).
    """
    _check_inputs(controller_or_policy_path, record)
    timeline = timeline or Timeline()
    seconds = float(timeline.end_s if seconds is None else seconds)
    if seconds <= 0:
        raise UserError(f"seconds must be positive, got {seconds}")
    if not 1.0 <= rate_hz <= 2000.0:
        raise UserError(f"plant rate {rate_hz} Hz is outside 1..2000 Hz (LW-RCP samples at up to 2 kHz)")
    keys = PendubotKeys(rig)
    plant_cfg = replace(plant or PlantConfig(), rig=rig, rate_hz=rate_hz, x0=timeline.x0, seed=seed)
    ctrl_cfg = replace(controller or ControllerConfig(), rig=rig, plant_rate_hz=rate_hz)
    with Hub() as hub:
        session = open_session(hub.endpoint)
        log = _StateLog()
        states = Inbox(EncoderState.codec, log).subscribe(session, keys.state)
        status = Inbox(MotorStatus.codec).subscribe(session, keys.status)
        recorder = McapRecorder(session, rig, record) if record is not None else None
        ctrl_node = PendubotControllerNode(controller_or_policy_path, ctrl_cfg)
        nodes = [
            NodeProcess(PendubotPlantNode(plant_cfg, gap), hub.endpoint, "plant"),
            NodeProcess(ctrl_node, hub.endpoint, "controller"),
        ]
        try:
            t0_ns = start_together(nodes)
            pushes = _operator(session, keys, timeline, t0_ns, seconds)
            plant_stats, ctrl_stats = (n.stop() for n in nodes)
            time.sleep(0.1)  # the last messages in flight reach the recorder
        except BaseException:
            for n in nodes:
                n.kill()
            if recorder is not None:
                recorder.close(keep=False)
            session.close()
            raise
        rec_stats = recorder.stats() if recorder is not None else None
        record_path = recorder.close() if recorder is not None else None
        states.close()
        status.close()
        session.close()
    return _summarise(log, t0_ns, timeline, seconds, plant_stats, ctrl_stats, states, status, pushes) | {
        "record": str(record_path) if record_path else None,
        "recorder": rec_stats,
    }


def _summarise(log, t0_ns, timeline, seconds, plant, ctrl, states, status, pushes) -> dict:
    if not log.rows:
        raise RuntimeError("the operator station received no state from the plant")
    data = np.asarray(log.rows, dtype=float)
    t = (data[:, 0] - t0_ns) * 1e-9
    metrics = scenario_metrics(t, data[:, 1:], timeline, seconds)
    cmd, st_in, tg_in = plant["cmd_inbox"], ctrl["state_inbox"], ctrl["target_inbox"]
    last_status = status.latest()
    return metrics | {
        "seconds": seconds,
        "cmd_latency_p50_ms": plant["cmd_latency_p50_ms"],
        "cmd_latency_p99_ms": plant["cmd_latency_p99_ms"],
        "missed_deadlines": plant["missed_deadlines"],
        "plant_steps": plant["steps"],
        "plant_stalls": plant["stalls"],
        "plant_lateness_p50_us": plant["lateness_p50_us"],
        "plant_lateness_p99_us": plant["lateness_p99_us"],
        "plant_jitter_std_us": plant["lateness_std_us"],
        "plant_lateness_max_us": plant["lateness_max_us"],
        "cmd_interval_std_ms": plant["cmd_interval_std_ms"],
        "controller_missed_cycles": ctrl["missed_cycles"],
        "controller_compute_p99_us": ctrl["compute_p99_us"],
        "malformed": cmd["malformed"] + st_in["malformed"] + tg_in["malformed"],
        "out_of_order": cmd["out_of_order"] + st_in["out_of_order"] + tg_in["out_of_order"],
        "lost": {
            "commands": cmd["lost"],
            "states_at_controller": st_in["lost"],
            "states_at_operator": states.lost,
        },
        "watchdog_trips": plant["watchdog_trips"],
        "pushes": pushes,
        "last_status": vars(last_status[0]) if last_status else None,
        "rates": {
            "states_per_s": plant["states_published"] / seconds,
            "commands_per_s": plant["commands_applied"] / seconds,
            "max_abs_dtheta1": float(np.abs(data[:, 3]).max()),
        },
        "plant": {k: v for k, v in plant.items() if k not in ("cmd_latency_ms", "truth")},
        "controller": ctrl,
        "truth": plant["truth"],
        "measured": np.column_stack([t, data[:, 1:]]),
    }
