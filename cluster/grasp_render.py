"""Contact sheets of dataset grasps: MuJoCo offscreen renders (EGL on the CPU) of hand + object."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def render_grasps(table, n: int, out_png: str | Path, seed: int = 0, size: int = 320) -> Path:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mujoco

    from dexray.cluster.rundir import atomic_path
    from dexray.planners.grasp.registry import grasp_hand, grasp_object
    from dexray.planners.grasp.validate import ValidationParams, build_scene

    rng = np.random.default_rng(seed)
    pick = rng.choice(table.num_rows, size=min(n, table.num_rows), replace=False)
    cols = max(1, min(4, len(pick)))
    rows = -(-len(pick) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 3 * rows), squeeze=False)
    scenes = {}
    for ax, i in zip(axes.ravel(), pick):
        keys = ("hand", "object_id", "q", "object_pos", "object_quat", "sim_success", "penetration_mm")
        row = {k: table.column(k)[int(i)].as_py() for k in keys}
        key = (row["hand"], row["object_id"])
        if key not in scenes:
            hand, asset = grasp_hand(row["hand"])
            obj = grasp_object(row["object_id"])
            model = build_scene(asset.mjcf, obj.parts, ValidationParams())
            model.vis.quality.shadowsize = 0
            model.vis.quality.offsamples = 0
            scenes[key] = (hand, model, mujoco.MjData(model), mujoco.Renderer(model, size, size))
        hand, model, data, renderer = scenes[key]
        mujoco.mj_resetData(model, data)
        jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in hand.kin.joint_names]
        data.qpos[model.jnt_qposadr[jid]] = row["q"]
        obj_adr = model.jnt_qposadr[
            model.body_jntadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")]
        ]
        data.qpos[obj_adr : obj_adr + 3] = row["object_pos"]
        data.qpos[obj_adr + 3 : obj_adr + 7] = row["object_quat"]
        mujoco.mj_forward(model, data)
        cam = mujoco.MjvCamera()
        cam.lookat[:] = row["object_pos"]
        cam.distance, cam.azimuth, cam.elevation = 0.35, 150.0, -25.0
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = 1
        renderer.update_scene(data, camera=cam, scene_option=opt)
        ax.imshow(renderer.render())
        ax.set_title(f"{row['hand']} · {row['object_id']}\nsim {'ok' if row['sim_success'] else 'fail'}, "
                     f"pen {row['penetration_mm']:.1f} mm", fontsize=8)  # fmt: skip
    for ax in axes.ravel():
        ax.axis("off")
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    for *_, r in scenes.values():
        r.close()
    return Path(out_png)
