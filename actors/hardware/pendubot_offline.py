"""The rig scenario without processes, bus or clock: the same physics, sensing and protocol, in a loop.

:func:`run_hil_scenario` is the real thing, but it takes 23 s of wall-clock time and its numbers move with
the machine's load (missed deadlines perturb the loop). For tuning and regression checks this replica
runs the same :class:`PendubotRigPhysics`, the plant node's tick order (sample → publish after the
sensor delay; command applied a fixed transport latency after the state it answers was sampled), the
controller's state trigger at 100 Hz and the operator's :class:`Timeline`, and scores the run with the
same :func:`scenario_metrics`. The transport latency stands for the bus plus the command delay; the rig
measures p50 ≈ 4 ms under the default gap, so that is the default.
"""

from __future__ import annotations

import math

import numpy as np

from dexray.actors.envs.pendubot_dynamics import wrap_angle
from dexray.actors.hardware.pendubot_controller import load_controller
from dexray.actors.hardware.pendubot_metrics import Timeline, scenario_metrics
from dexray.actors.hardware.pendubot_physics import PendubotRigPhysics, RigGap


def run_offline_scenario(
    controller_or_policy_path,
    gap: RigGap | None = None,
    timeline: Timeline | None = None,
    seconds: float | None = None,
    rate_hz: float = 1000.0,
    control_hz: float = 100.0,
    latency_s: float = 0.004,
    seed: int = 0,
) -> dict:
    """Scenario metrics (as :func:`run_hil_scenario` reports them) plus ``measured`` ``[n, 5]`` (t, state)."""
    gap = gap or RigGap()
    tl = timeline or Timeline()
    seconds = float(tl.end_s if seconds is None else seconds)
    ctrl = load_controller(controller_or_policy_path)
    ctrl.reset(1)
    dt = 1.0 / rate_hz
    decimation = max(1, round(rate_hz / control_hz))
    sensor_steps = round(gap.sensor_delay_s * rate_hz)
    apply_steps = max(1, round(latency_s * rate_hz))  # sampled at tick k → applied at tick k + apply_steps
    ph = PendubotRigPhysics(gap, tl.x0, dt, seed)
    n = round(seconds * rate_hz)
    push_start = None if tl.push_at_s is None else round(tl.push_at_s * rate_hz)
    push_end = None if push_start is None else push_start + max(1, round(tl.push_duration_s * rate_hz))
    pending: dict[int, float] = {}
    u_hold = 0.0
    rows = np.zeros((n, 5))
    for k in range(n):
        u_hold = pending.pop(k, u_hold)
        th1, th2, w1, w2 = ph.measure()
        rows[k] = (k * dt, th1, th2, w1, w2)
        # the controller answers the first state of each control period, once it is published
        if k % decimation == 0:
            x = np.array([[th1, th2, w1, w2]])
            x[:, :2] = wrap_angle(x[:, :2])
            tau = float(tl.target_at(np.array([k * dt]))[0])
            u = float(np.asarray(ctrl(x, np.array([tau])), dtype=float).reshape(-1)[0])
            u = min(max(u if math.isfinite(u) else 0.0, -gap.u_limit), gap.u_limit)
            pending[k + max(apply_steps, sensor_steps + 1)] = u
        push = tl.push_torque_nm if push_start is not None and push_start <= k < push_end else 0.0
        ph.step(u_hold, push)
    metrics = scenario_metrics(rows[:, 0], rows[:, 1:], tl, seconds)  # stamped at sampling, as on the rig
    return metrics | {"seconds": seconds, "measured": rows}
