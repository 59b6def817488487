"""The Contact Field: lookups find what forward kinematics can reach, with the right normals; cached."""

import mujoco
import numpy as np
import pytest
from grasp_models import TREE

from dexray.planners.grasp.contact_field import ContactField, FieldParams, Patch, cached_field, field_key
from dexray.planners.grasp.kinematics import HandKinematics
from dexray.planners.grasp.surface import body_mesh, sample_surface


@pytest.fixture(scope="module")
def hand():
    model = mujoco.MjModel.from_xml_string(TREE)
    kin = HandKinematics(model, "palm")
    rng = np.random.default_rng(0)
    patches = []
    for finger, body in enumerate(["f1_tip", "thumb_tip"]):
        mesh = body_mesh(model, kin.body_ids[kin.body_index(body)])
        pts, nrm = sample_surface(mesh, 24, rng, normal_axis=[0, 0, -1], min_cos=0.7)  # a pad
        patches.append(Patch(body, body, finger, pts, nrm))
    return model, kin, patches


def test_lookup_hits_reachable_points_with_opposing_normals(hand):
    model, kin, patches = hand
    params = FieldParams(n_configs=512, max_per_voxel=64)
    cf = ContactField.build(kin, patches, params)
    # fresh configurations, not those of the build: points there are reachable, up to the voxel size
    rng = np.random.default_rng(7)
    q = rng.uniform(kin.lower, kin.upper, (200, kin.nq))
    fk = kin.forward(q)
    body = np.full((200, 1), kin.body_index("f1_tip"))
    which = rng.integers(0, 24, 200)
    p = kin.points(fk, body, patches[0].points[which][:, None])[:, 0]
    n_hand = kin.vectors(fk, body, patches[0].normals[which][:, None])[:, 0]
    hits = cf.lookup(0, p, -n_hand, cos_hit=0.7)  # an object surface facing the finger's normal
    assert (hits >= 0).mean() > 0.8
    got = cf.sample(0, hits[hits >= 0])
    assert np.all(np.abs(np.floor(got["pos"] / 0.01) - np.floor(p[hits >= 0] / 0.01)) == 0)  # same voxel
    assert np.all(-(got["normal"] * -n_hand[hits >= 0]).sum(1) >= 0.7 - 1e-6)
    # the sample's configuration puts its patch point where the field says
    fk_s = kin.forward(cf.configs[got["config"]].astype(float))
    back = kin.points(fk_s, np.full((len(got["point"]), 1), kin.body_index("f1_tip")),
                      patches[0].points[got["point"]][:, None])[:, 0]  # fmt: skip
    np.testing.assert_allclose(back, got["pos"], atol=1e-5)
    # the same surface with its normal turned away, or a point far away: no hit
    assert (cf.lookup(0, p, n_hand, cos_hit=0.7) >= 0).mean() < 0.2
    assert np.all(cf.lookup(0, p + [1.0, 0, 0], -n_hand, cos_hit=0.7) == -1)


def test_cache_round_trip_and_key(hand, tmp_path, monkeypatch):
    model, kin, patches = hand
    monkeypatch.setenv("DEXRAY_CACHE", str(tmp_path))
    params = FieldParams(n_configs=128)
    a = cached_field(kin, patches, params, model_hash="m1", name="tree")
    files = list((tmp_path / "contact_fields").iterdir())
    assert len(files) == 1 and files[0].suffix == ".npz"
    b = cached_field(kin, patches, params, model_hash="m1", name="tree")  # loaded, not rebuilt
    np.testing.assert_array_equal(a.tables[1]["pos"], b.tables[1]["pos"])
    assert not b.tables[0]["keys"].flags.writeable
    assert field_key(kin, patches, params, "m1") != field_key(kin, patches, FieldParams(n_configs=64), "m1")
    assert field_key(kin, patches, params, "m1") != field_key(kin, patches, params, "m2")
