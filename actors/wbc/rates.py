"""Throughput of the G1 scene on one core: plain mj_step, and physics with the WBC in the loop.

Both are measured on the same model in the same call, so their ratio is meaningful on a busy machine
too; rates per CPU second (process time) are reported beside the wall-clock ones for the same reason.
The controller run walks and turns (the costly case for the gait), the plain run steps the same scene
with the servo targets held. `measure_rates` returns a dict that a bench result can embed.
"""

from __future__ import annotations

import os
import time

import mujoco

from dexray.actors.wbc.assisted import AssistedWBC
from dexray.actors.wbc.command import WBCCommand
from dexray.actors.wbc.protocol import WholeBodyController, run_controlled, substeps
from dexray.assets.g1.scene import G1Scene, SceneConfig, build_scene


def _timed(fn) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this process) of `fn()`; on a shared machine the CPU time is
    closer to what the work costs on an idle core."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def measure_rates(
    scene: G1Scene | None = None, seconds: float = 4.0, controller: WholeBodyController | None = None
) -> dict[str, float]:
    """Steps per second of `scene` (default: seed 0, all objects) over `seconds` of simulated time."""
    scene = scene or build_scene(SceneConfig(seed=0))
    model = scene.model
    wbc = controller or AssistedWBC()
    n_sub = substeps(wbc, model)
    n_control = max(1, round(seconds / wbc.control_dt))
    data = scene.make_data()
    wbc.reset(model, data)
    run_controlled(wbc, WBCCommand(), model, data, 10)  # settle before timing
    plain, plain_cpu = _timed(lambda: mujoco.mj_step(model, data, nstep=n_control * n_sub))
    data = scene.make_data()
    wbc.reset(model, data)
    run_controlled(wbc, WBCCommand(), model, data, 10)
    walk = WBCCommand(vx=0.4, yaw_rate=0.3)
    looped, looped_cpu = _timed(lambda: run_controlled(wbc, walk, model, data, n_control))
    steps = n_control * n_sub
    return {
        "mj_step_per_s": steps / plain,
        "wbc_physics_steps_per_s": steps / looped,
        "wbc_control_steps_per_s": n_control / looped,
        "mj_step_per_cpu_s": steps / plain_cpu,
        "wbc_physics_steps_per_cpu_s": steps / looped_cpu,
        "realtime_factor_plain": steps * model.opt.timestep / plain,
        "realtime_factor_wbc": steps * model.opt.timestep / looped,
        "timestep_s": model.opt.timestep,
        "control_dt_s": wbc.control_dt,
        "nq": model.nq,
        "nv": model.nv,
        "nu": model.nu,
        "sleep": bool(model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP),
        "load_average_1min": os.getloadavg()[0],
    }
