"""The place-and-pick scene: seeded table heights in range, the tray and ten objects, a stable start."""

import mujoco
import numpy as np
import pytest

from dexray.actors.wbc.assisted import AssistedWBC
from dexray.actors.wbc.command import WBCCommand
from dexray.actors.wbc.protocol import run_controlled
from dexray.assets.g1.objects import OBJECT_NAMES, OBJECTS
from dexray.assets.g1.scene import (
    SCENE_VERSION,
    TABLE_HEIGHT_RANGE,
    SceneConfig,
    build_scene,
    sample_layout,
    set_table_height,
)
from dexray.cluster.errors import UserError


@pytest.fixture(scope="module")
def scene():
    return build_scene(SceneConfig(seed=7))


def test_table_heights_are_seeded_and_in_the_randomisation_range():
    heights = np.array([sample_layout(SceneConfig(seed=s)).table_heights for s in range(200)])
    lo, hi = TABLE_HEIGHT_RANGE
    assert (lo, hi) == (0.68, 0.81)
    assert heights.min() >= lo and heights.max() <= hi
    assert heights.min() < lo + 0.01 and heights.max() > hi - 0.01  # the whole range is used
    assert sample_layout(SceneConfig(seed=3)) == sample_layout(SceneConfig(seed=3))
    assert (
        sample_layout(SceneConfig(seed=3)).table_heights != sample_layout(SceneConfig(seed=4)).table_heights
    )


def test_table_tops_stand_at_the_sampled_heights(scene):
    data = mujoco.MjData(scene.model)
    mujoco.mj_kinematics(scene.model, data)
    for i, name in enumerate(("table_a", "table_b")):
        top = scene.model.geom(f"{name}_top")
        assert data.geom_xpos[top.id][2] + top.size[2] == pytest.approx(
            scene.layout.table_heights[i], abs=1e-9
        )
    front = [data.geom_xpos[scene.model.geom(f"{n}_top").id][0] for n in ("table_a", "table_b")]
    assert front[0] > 0.9 and front[1] < -0.9  # facing each other across the robot's start


def test_the_scene_holds_a_tray_the_cylinder_and_nine_other_objects(scene):
    assert SCENE_VERSION.startswith("g1-placepick-v")
    assert len(OBJECTS) == 10 and OBJECT_NAMES[0] == "cylinder"
    assert set(scene.object_bodies) == set(OBJECT_NAMES)
    masses = {n: scene.model.body_subtreemass[b] for n, b in scene.object_bodies.items()}
    assert len({round(m, 3) for m in masses.values()}) >= 8 and min(masses.values()) >= 0.05
    assert max(masses.values()) <= 0.6
    shapes = {
        int(scene.model.geom_type[g])
        for b in scene.object_bodies.values()
        for g in range(scene.model.ngeom)
        if scene.model.geom_bodyid[g] == b
    }
    assert len(shapes) >= 5  # cylinders, boxes, a sphere, an ellipsoid, a mesh
    assert scene.tray_body > 0 and scene.model.body_jntnum[scene.tray_body] == 1
    assert scene.model.neq == 0  # nothing welded: objects move by contacts only


def test_objects_and_tray_rest_on_the_tables_while_the_robot_stands(scene):
    data = scene.make_data()
    start = {n: data.xpos[b].copy() for n, b in scene.object_bodies.items()}
    tray = data.xpos[scene.tray_body].copy()
    wbc = AssistedWBC()
    wbc.reset(scene.model, data)
    run_controlled(wbc, WBCCommand(), scene.model, data, 50)
    for name, body in scene.object_bodies.items():
        assert np.linalg.norm(data.xpos[body] - start[name]) < 0.01, name
    assert np.linalg.norm(data.xpos[scene.tray_body] - tray) < 0.01


def test_table_height_can_be_re_randomised_without_recompiling(scene):
    set_table_height(scene, 0, 0.70)
    data = mujoco.MjData(scene.model)
    mujoco.mj_kinematics(scene.model, data)
    top = scene.model.geom("table_a_top")
    assert data.geom_xpos[top.id][2] + top.size[2] == pytest.approx(0.70)
    set_table_height(scene, 0, scene.layout.table_heights[0])
    with pytest.raises(ValueError):
        set_table_height(scene, 0, 0.9)


def test_object_subsets_and_unknown_objects():
    only = build_scene(SceneConfig(seed=1, objects=("cylinder",)))
    assert set(only.object_bodies) == {"cylinder"}
    with pytest.raises(UserError, match="teapot"):
        build_scene(SceneConfig(objects=("cylinder", "teapot")))


def test_extra_cylinders_are_their_own_bodies_in_a_wider_back_row():
    """`cylinder#2` and `cylinder#3` (the cylinder-only study's loop) are further cylinders under their own
    names: own bodies, same parts, each back-row object on its own spot."""
    from dexray.assets.g1.objects import PRIMARY_COPIES, object_spec

    assert object_spec("cylinder#2").parts == object_spec("cylinder").parts
    assert object_spec("cylinder#2").name == "cylinder#2"
    wide = sample_layout(SceneConfig(seed=3, objects=OBJECT_NAMES + PRIMARY_COPIES))
    assert set(wide.object_poses) == set(OBJECT_NAMES + PRIMARY_COPIES)
    xy = np.array([p[:2] for p in wide.object_poses.values()])
    gaps = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy))
    assert gaps.min() > 0.1  # no two objects share a spot (12 objects, 6 back-row spots a table)
    scene = build_scene(SceneConfig(seed=3, objects=("cylinder", *PRIMARY_COPIES)))
    bodies = [scene.object_bodies[n] for n in ("cylinder", *PRIMARY_COPIES)]
    assert len(set(bodies)) == 3
    with pytest.raises(UserError, match="cylinder#4"):
        build_scene(SceneConfig(objects=("cylinder", "cylinder#4")))
