"""`dexray bench g1-render`: head-camera frames/s per core, and teacher vs vision env steps/s, in one run.

Configurations per image size: the scene model as built (shadows and multisampling off, MuJoCo's
28/16 tessellation), the vision env's renderer (16/8 tessellation), the same with the full visual
randomisation (model re-randomised every 10 frames, as episodes would, plus the per-frame image
augmentation), and MuJoCo's default shadows and multisampling (a copy compiled with shadowsize 4096,
offsamples 4). Then the plain teacher env against the vision env (full randomisation) at each size.
Rates are per CPU second of this process, Mesa's rasteriser threads included (what a core delivers on
a shared machine); wall-clock rates and the load average are reported beside them.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import typer


def _timed(fn, seconds: float, min_calls: int = 3) -> dict:
    fn()  # warm up (context, display lists)
    n, wall0, cpu0 = 0, time.perf_counter(), time.process_time()
    while time.process_time() - cpu0 < seconds or n < min_calls:
        n += fn()
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    return {"per_cpu_s": n / cpu, "per_wall_s": n / wall, "count": n, "cpu_ms_each": 1e3 * cpu / n}


def bench_g1_render(seconds: float = 2.0, sizes: tuple[int, ...] = (48, 64, 96)) -> dict:
    """The measurements of the module docstring, as a dict (see `write_result`)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco
    import numpy as np

    from dexray.actors.envs.g1_placepick import G1PlacePickEnv
    from dexray.actors.envs.g1_vision import G1VisionEnv, VisionConfig
    from dexray.actors.envs.g1_visual_dr import (
        VisualDRConfig,
        VisualRandomizer,
        augment,
        sample_image_params,
    )
    from dexray.assets.g1.render import FrameRenderer
    from dexray.assets.g1.robot import HEAD_CAMERA

    load_start = os.getloadavg()
    hold = np.zeros(31, dtype=np.float32)
    env = G1PlacePickEnv(obs_mode="dict")
    env.reset(seed=0)
    for _ in range(5):
        env.step(hold)
    model, data = env.model, env.data
    spec = env.scene.spec.copy()
    spec.visual.quality.shadowsize, spec.visual.quality.offsamples = 4096, 4
    shadow_model = spec.compile()
    shadow_data = mujoco.MjData(shadow_model)
    shadow_data.qpos[:] = data.qpos
    mujoco.mj_forward(shadow_model, shadow_data)
    slices = VisionConfig().tessellation
    rng = np.random.default_rng(0)
    frames: dict[str, dict] = {}
    for n in sizes:

        def render_with(m, d, tess=None, dr=None, image=False, n=n):
            if tess is not None:
                m.vis.quality.numslices, m.vis.quality.numstacks = tess
            r = FrameRenderer(m, n, n)
            count = [0]

            def one() -> int:
                if dr is not None and count[0] % 10 == 0:
                    dr.apply(rng)
                f = r.render(d, HEAD_CAMERA)
                if image:
                    augment(f, sample_image_params(rng, VisualDRConfig(), 1), rng)
                count[0] += 1
                return 1

            try:
                return _timed(one, seconds)
            finally:
                r.close()
                if dr is not None:
                    dr.restore()
                m.vis.quality.numslices, m.vis.quality.numstacks = 28, 16

        dr = VisualRandomizer(model, VisualDRConfig())
        frames[str(n)] = {
            "scene_default_tessellation": render_with(model, data),
            "vision_no_dr": render_with(model, data, tess=slices),
            "vision_full_dr": render_with(model, data, tess=slices, dr=dr, image=True),
            "mujoco_default_shadows": render_with(shadow_model, shadow_data),
        }
        r = FrameRenderer(model, n, n)
        frame = r.render(data)
        r.close()

        def aug_one(f=frame) -> int:
            augment(f, sample_image_params(rng, VisualDRConfig(), 1), rng)
            return 1

        frames[str(n)]["augment_only"] = _timed(aug_one, min(seconds, 0.5))

    def steps(e) -> int:
        for _ in range(5):
            _, _, term, trunc, _ = e.step(hold)
            if term or trunc:
                e.reset()
        return 5

    plain = G1PlacePickEnv()
    plain.reset(seed=1)
    envs = {"teacher_env": _timed(lambda: steps(plain), seconds)}
    for n in sizes:
        v = G1VisionEnv(vision={"image_size": n})
        v.reset(seed=1)
        envs[f"vision_env_{n}_full_dr"] = _timed(lambda v=v: steps(v), seconds)
        v.close()
    v = G1VisionEnv(vision={"image_size": VisionConfig().image_size, "dr": VisualDRConfig.off()})
    v.reset(seed=1)
    envs[f"vision_env_{VisionConfig().image_size}_no_dr"] = _timed(lambda: steps(v), seconds)
    teacher = envs["teacher_env"]["per_cpu_s"]
    return {
        "bench": "g1-render",
        "camera": HEAD_CAMERA,
        "seconds_per_config": seconds,
        "frames": frames,
        "env_steps": envs,
        "vision_slowdown_vs_teacher": {k: teacher / v["per_cpu_s"] for k, v in envs.items()},
        "default_image_size": VisionConfig().image_size,
        "vision_tessellation": list(slices),
        "llvmpipe_threads": os.environ.get("LP_NUM_THREADS", "default (one per core)"),
        "load_average_start": list(load_start),
        "load_average_end": list(os.getloadavg()),
    }


def bench_g1_render_cmd(
    seconds: float = typer.Option(2.0, help="CPU seconds measured per configuration."),
    sizes: str = typer.Option("48,64,96", help="Square image sizes, comma-separated."),
    json_out: Path = typer.Option(None, "--json", help="Write the result here as JSON."),
) -> None:
    """Head-camera frames/s per core (sizes × DR × shadows) and vision vs teacher env steps/s."""
    from dexray.cluster.bench import write_result
    from dexray.cluster.errors import UserError

    try:
        size_list = tuple(int(s) for s in sizes.split(",") if s.strip())
    except ValueError:
        raise UserError(f"--sizes must be integers separated by commas, not {sizes!r}") from None
    if not size_list or any(not 8 <= s <= 640 for s in size_list):
        raise UserError(f"--sizes must name sizes of 8–640 px, not {sizes!r}")
    write_result(bench_g1_render(seconds=seconds, sizes=size_list), json_out)
