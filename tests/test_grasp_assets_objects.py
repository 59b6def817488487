"""Objects for grasp synthesis: the procedural library (watertight, positive volume, stable hashes, MJCF),
the disk cache, and import of user meshes with an error for each kind of bad mesh."""

import os

import mujoco
import numpy as np
import pytest
import trimesh

from dexray.assets.hands import load_hand
from dexray.assets.objects import categories, import_mesh, list_objects, load_object
from dexray.assets.objects.cache import cache_dir, load_npz, save_npz
from dexray.assets.objects.library import build_mesh
from dexray.assets.objects.scene import build_scene, compile_scene
from dexray.cluster.errors import UserError

# Content hashes (first 16 hex digits) of the library meshes. A change here changes every dataset that
# names these objects: bump LIBRARY_VERSION in library.py and update the table on purpose.
GOLDEN = {
    "capsule_tiny": "2920df7159cc8a17",
    "sphere": "85899c19fc6c081b",
    "apple": "d644f66f8a6b750b",
    "box": "2a70f4d40af0739d",
    "can": "afa626ee6c52a79e",
    "banana": "2323469b92d1d792",
    "mug": "30c4bd9aa164520b",
    "bowl": "0c19b5194b3c7ee4",
    "screwdriver": "92b85c9cce99dd64",
    "hammer": "a4e86ad94e6e0729",
    "wrench": "08efda0b517cd871",
    "frame": "70451b247425e6fe",
}


def test_library_covers_the_paper_categories():
    cats = categories()
    assert set(cats.values()) == {"tiny", "regular", "non_convex", "tool", "thin"}
    for oid in (
        "capsule_tiny",
        "sphere",
        "apple",
        "box",
        "can",
        "banana",
        "mug",
        "bowl",
        "screwdriver",
        "hammer",
        "wrench",
        "frame",
    ):
        assert oid in cats
    assert list_objects("tool") == ["screwdriver", "hammer", "wrench"]


@pytest.mark.parametrize("oid", list_objects())
def test_every_object_is_watertight_with_positive_volume_mass_and_a_stable_hash(oid):
    obj = load_object(oid)
    m = obj.mesh
    assert m.is_watertight and m.is_winding_consistent
    assert obj.volume > 1e-6 and obj.mass > 0.005
    assert 0.02 < obj.extents.max() < 0.3  # metres
    np.testing.assert_allclose(obj.com, 0, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(obj.inertia) > 0)
    assert obj.content_hash[:16] == GOLDEN[oid]
    assert len(obj.collision) >= 1
    # the collision model covers the mesh: mesh vertices are on or inside it (to the visual mesh's grid step)
    assert obj.signed_distance(m.vertices).max() < 2.5e-3


@pytest.mark.parametrize("oid", ["hammer", "banana", "bowl"])
def test_hash_is_reproduced_by_rebuilding_the_mesh(oid):
    mesh = build_mesh(oid)
    mesh.apply_translation(-mesh.center_mass)
    from dexray.assets.objects import content_hash

    assert content_hash(mesh) == load_object(oid).content_hash


@pytest.mark.parametrize("oid", ["mug", "bowl", "frame"])
def test_surface_samples_of_non_convex_objects_lie_on_their_surface(oid):
    obj = load_object(oid)
    pts, nrm = obj.sample_surface(2000, rng=0)
    assert len(pts) > 1000
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1, atol=1e-6)
    closest, dist, _ = trimesh.proximity.closest_point(obj.mesh, pts[:300])
    assert np.median(dist) < 1e-3


@pytest.mark.parametrize("oid", list_objects())
def test_object_mjcf_compiles_with_a_free_joint_and_its_mass(oid):
    obj = load_object(oid)
    model = compile_scene(None, [(obj, (0, 0, 0.2), (1, 0, 0, 0))])
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "obj0")
    assert model.body_mass[body] == pytest.approx(obj.mass, rel=1e-6)
    assert model.njnt == 1 and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert sum(model.geom_contype[g] > 0 for g in range(model.ngeom)) == len(obj.collision)


def test_object_falls_onto_a_floor_and_rests_there():
    obj = load_object("box")
    model = compile_scene(None, [(obj, (0, 0, 0.1), (1, 0, 0, 0))], floor_z=0.0)
    d = mujoco.MjData(model)
    for _ in range(1500):
        mujoco.mj_step(model, d)
    assert d.qpos[2] == pytest.approx(0.045, abs=2e-3)  # half the box's 90 mm height


def test_scene_with_a_hand_and_an_object_compiles():
    hand = load_hand("allegro")
    xml, files = build_scene(hand.mjcf, [(load_object("mug"), (0.1, 0, 0), (1, 0, 0, 0))])
    model = mujoco.MjModel.from_xml_string(xml, files)
    assert model.nu == 16 and model.nq == 16 + 7


# --- cache -----------------------------------------------------------------------------------------------
def test_cache_dir_follows_dexray_cache_and_writes_atomically(tmp_path, monkeypatch):
    monkeypatch.setenv("DEXRAY_CACHE", str(tmp_path))
    d = cache_dir("objects", "x")
    assert d == tmp_path / "objects" / "x" and d.is_dir()
    save_npz(d / "a.npz", v=np.arange(3))
    assert [p.name for p in d.iterdir()] == ["a.npz"]  # no temporary file left behind
    assert load_npz(d / "a.npz")["v"].tolist() == [0, 1, 2]
    (d / "b.npz").write_bytes(b"half a file")
    assert load_npz(d / "b.npz") is None  # unreadable → rebuilt by the caller


# --- import --------------------------------------------------------------------------------------------
def _box_mesh(scale=1.0):
    return trimesh.creation.box(extents=(0.04 * scale, 0.05 * scale, 0.06 * scale))


def test_import_a_good_stl_decomposes_and_caches_by_content_hash(tmp_path, monkeypatch):
    monkeypatch.setenv("DEXRAY_CACHE", str(tmp_path / "cache"))
    path = tmp_path / "part.stl"
    torus = trimesh.creation.torus(major_radius=0.03, minor_radius=0.01, major_sections=32, minor_sections=16)
    torus.export(path)
    obj = load_object(str(path))
    assert obj.collision_kind == "coacd" and len(obj.collision) >= 3  # a torus is not convex
    assert obj.volume == pytest.approx(torus.volume, rel=1e-6)
    cached = list((tmp_path / "cache" / "objects" / "decomp").glob(f"{obj.content_hash}-coacd-*.npz"))
    assert len(cached) == 1
    mtime = cached[0].stat().st_mtime_ns
    again = import_mesh(path)
    assert again.content_hash == obj.content_hash and cached[0].stat().st_mtime_ns == mtime
    model = compile_scene(None, [(again, (0, 0, 0), (1, 0, 0, 0))])
    assert model.nmesh == len(again.collision) + 1


def _expect(tmp_path, mesh_or_bytes, message, suffix=".stl", **kw):
    path = tmp_path / f"bad{suffix}"
    if isinstance(mesh_or_bytes, bytes):
        path.write_bytes(mesh_or_bytes)
    else:
        mesh_or_bytes.export(path, file_type=suffix[1:])
    with pytest.raises(UserError, match=message):
        import_mesh(path, **kw)


def test_import_rejects_empty_meshes(tmp_path):
    _expect(tmp_path, b"# nothing here\n", "empty", suffix=".obj")


def test_import_rejects_a_mesh_in_millimetres(tmp_path):
    _expect(tmp_path, _box_mesh(1000.0), "absurd scale.*millimetres; pass scale=0.001")
    # and the same file imports with the scale given
    path = tmp_path / "mm.stl"
    _box_mesh(1000.0).export(path)
    assert import_mesh(path, scale=0.001).extents.max() == pytest.approx(0.06)


def test_import_rejects_a_microscopic_mesh(tmp_path):
    _expect(tmp_path, _box_mesh(0.01), "absurd scale.*smaller than 5 mm")


def test_import_rejects_open_meshes(tmp_path):
    m = _box_mesh()
    open_box = trimesh.Trimesh(m.vertices, m.faces[:-1], process=False)
    _expect(tmp_path, open_box, "not watertight: 3 open")


def test_import_rejects_non_manifold_meshes(tmp_path):
    a = _box_mesh()
    b = _box_mesh()
    b.apply_translation([0.04, 0.05, 0.0])  # shares one edge with a
    _expect(
        tmp_path, trimesh.util.concatenate([a, b]), "non-manifold: .* edges are shared by more than two faces"
    )


def test_import_rejects_degenerate_faces(tmp_path):
    m = _box_mesh()
    faces = np.vstack([m.faces, [[0, 1, 1]]])
    bad = trimesh.Trimesh(m.vertices, faces, process=False)
    _expect(tmp_path, bad, "1 degenerate faces", suffix=".ply")


def test_import_rejects_inconsistent_winding_and_fixes_inside_out(tmp_path):
    m = _box_mesh()
    faces = m.faces.copy()
    faces[0] = faces[0][::-1]
    _expect(
        tmp_path,
        trimesh.Trimesh(m.vertices, faces, process=False),
        "inconsistent face winding",
        suffix=".ply",
    )
    inverted = trimesh.Trimesh(m.vertices, m.faces[:, ::-1], process=False)
    path = tmp_path / "inv.ply"
    inverted.export(path)
    assert import_mesh(path).volume == pytest.approx(m.volume)


def test_import_rejects_unreadable_or_missing_files(tmp_path):
    with pytest.raises(UserError, match="mesh file not found"):
        import_mesh(tmp_path / "none.obj")
    with pytest.raises(UserError, match="unsupported mesh format"):
        import_mesh(tmp_path / "part.step")
    with pytest.raises(UserError, match="unknown object 'teapot'"):
        load_object("teapot")


def test_no_stray_temporary_files_in_the_cache():
    root = cache_dir()
    strays = [p for p in root.rglob("*.tmp")]
    assert not strays, strays
    assert os.access(root, os.W_OK)
