"""The roadmap's graph logic (symmetry expansion, shortest paths, queries, persistence) on synthetic
class edges, the cube-trajectory rotation, and the driver's actor pool: a planner actor killed
mid-call is restarted by Ray and the call resubmitted; a failing call is a result, not a dead actor."""

import numpy as np
import pytest

from dexray.planners.ctr.roadmap import (
    Roadmap,
    RoadmapParams,
    cube_pose,
    edge_id,
    rotate_cube_trajectory,
    vertex_id,
    wrap,
    yaw_of,
)


def _synthetic(n_yaw=16, drop=()):
    p = RoadmapParams(n_yaw=n_yaw)
    configs = {cd: {"ok": True, "qa": [float(cd[0])] * 16, "cost": 0.0} for cd in Roadmap.class_vertices(p)}
    vertices = Roadmap.make_vertices(p, configs)
    class_edges = {}
    for (c, d), (k2, d2) in Roadmap.class_edge_list(p):
        u, v = vertex_id(c, d), vertex_id(k2, d2)
        qs = np.zeros((3, 23))
        qs[:, 16:23] = [cube_pose(c * p.delta + d * p.delta * f) for f in (0.0, 0.5, 1.0)]
        class_edges[edge_id(u, v)] = {
            "u": u,
            "v": v,
            "ok": edge_id(u, v) not in drop,
            "pos_err_m": 0.001,
            "rot_err_rad": 0.005,
            "mpc_qs": qs,
            "mpc_us": np.zeros((2, 16)),
            "reposition": np.zeros((4, 16)),
        }
    return Roadmap(p, vertices, class_edges)


def test_symmetry_expands_class_edges_to_the_whole_turn():
    rm = _synthetic(16)
    assert len(rm.vertices) == 32  # 16 yaws × 2 directions, from 4 × 2 synthesised classes
    assert len(rm.class_edges) == 16  # 4 classes × 2 directions × 2 target directions
    assert len(rm.edges) == 64  # every vertex has its two out-edges (to both directions at k ± 1)
    for e in rm.edges.values():
        u, v = rm.vertices[e["u"]], rm.vertices[e["v"]]
        assert abs(wrap(v["yaw"] - u["yaw"] - u["d"] * rm.p.delta)) < 1e-9
        # the vertex's hand joints are its class's (90° symmetry)
        assert u["qa"][0] == u["k"] % rm.p.n_classes


def test_edge_trajectory_is_the_class_edge_rotated_by_quarter_turns():
    rm = _synthetic(16)
    eid = edge_id(vertex_id(9, 1), vertex_id(10, 1))  # class 1, two quarter turns
    traj = rm.edge_trajectory(eid)
    yaws = [yaw_of(q[16:23]) for q in traj["qs"]]
    np.testing.assert_allclose(
        [wrap(y - 9 * rm.p.delta) for y in yaws], [0.0, rm.p.delta / 2, rm.p.delta], atol=1e-9
    )
    q = np.zeros((1, 23))
    q[0, 16:23] = np.concatenate([[0.01, 0.0, 0.03], cube_pose(0.2)[3:]])
    r = rotate_cube_trajectory(q, np.pi / 2, np.arange(16, 23))[0]
    np.testing.assert_allclose(r[16:19], [0.0, 0.01, 0.03], atol=1e-12)
    assert abs(wrap(yaw_of(r[16:23]) - (0.2 + np.pi / 2))) < 1e-12


def test_query_finds_the_short_way_round_and_avoids_failed_edges():
    rm = _synthetic(16)
    q = rm.query(0.0, -3 * rm.p.delta)
    assert q["found"] and len(q["edges"]) == 3  # three steps clockwise, not thirteen the other way
    assert all(rm.vertices[v]["d"] == -1 for v in q["path"][:-1])
    # knock out the clockwise class edges: the path goes the long way round
    drop = {edge_id(vertex_id(c, -1), vertex_id((c - 1) % 16, d2)) for c in range(4) for d2 in (1, -1)}
    rm2 = _synthetic(16, drop)
    q2 = rm2.query(0.0, -3 * rm2.p.delta)
    assert q2["found"] and len(q2["edges"]) == 13


def test_roadmap_round_trips_through_disk(tmp_path):
    rm = _synthetic(8)
    rm.save(tmp_path / "roadmap")
    back = Roadmap.load(tmp_path / "roadmap")
    assert back.edges == rm.edges and back.vertices == rm.vertices
    eid = next(iter(rm.edges))
    np.testing.assert_allclose(back.edge_trajectory(eid)["qs"], rm.edge_trajectory(eid)["qs"])


@pytest.fixture
def local_ray():
    import ray

    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
    yield
    ray.shutdown()


def test_actor_killed_mid_call_is_restarted_and_the_call_retried(local_ray, tmp_path):
    import ray

    from dexray.cluster.ctr import _pool_map

    class FlakyActor:  # defined here so that Ray ships it by value (the test module is not importable)
        """Stands in for PlannerActor in the pool: dies (process exit) on its first 'die' call."""

        def __init__(self, marker):
            self.marker = marker

        def ping(self):
            return True

        def work(self, key):
            import os

            if key == "die" and not os.path.exists(self.marker):
                open(self.marker, "w").close()
                os._exit(1)
            if key == "bad":
                return {"ok": False, "error": "infeasible"}  # a failed solve is a result
            return {"ok": True, "pid": os.getpid()}

    cls = ray.remote(num_cpus=0.5, max_restarts=-1, max_task_retries=0)(FlakyActor)
    actors = [cls.remote(str(tmp_path / "died")) for _ in range(2)]
    events = []
    calls = {k: (k,) for k in ("a", "die", "bad", "b", "c")}
    out = _pool_map(actors, calls, "work", max_attempts=3, log=events.append)
    assert (tmp_path / "died").exists()
    assert out["die"]["ok"] and out["die"]["attempts"] == 2
    assert out["bad"] == {"ok": False, "error": "infeasible", "attempts": 1}
    assert all(out[k]["ok"] for k in ("a", "b", "c"))
    assert [e["event"] for e in events] == ["actor_died"]


def test_cli_queries_a_saved_roadmap_and_names_a_bad_run_dir(tmp_path):
    import json

    from typer.testing import CliRunner

    from dexray.cluster.ctr_cli import app
    from dexray.cluster.errors import UserError
    from dexray.cluster.rundir import RunDir

    run = RunDir.create("ctr", "synthetic", tmp_path)
    _synthetic(16).save(run.path / "roadmap")
    res = CliRunner().invoke(app, ["roadmap", "query", str(run.path), "--start", "0", "--goal", "67.5deg"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["found"] and len(out["edges"]) == 3  # 67.5° = three 22.5° edges
    bad = CliRunner().invoke(app, ["roadmap", "query", str(tmp_path / "nope"), "--goal", "1"])
    assert isinstance(bad.exception, UserError) and "run directory not found" in str(bad.exception)


@pytest.mark.slow
def test_quick_roadmap_builds_with_planner_actors_and_executes_on_the_plant(tmp_path):
    """End to end (≈2–4 min on 2 cores): contact synthesis and edges on two planner actors, one of
    them killed mid-edge, then a query's path executed on the MuJoCo plant."""
    import ray

    from dexray.cluster.ctr import RoadmapConfig, build, execute

    cfg = RoadmapConfig.quick()
    kill = edge_id(vertex_id(0, 1), vertex_id(1, 1))
    try:
        s = build(cfg, tmp_path, chaos={"kill_edge": kill, "marker": str(tmp_path / "killed")})
    finally:
        ray.shutdown()
    assert (tmp_path / "killed").exists() and s["actor_restarts"] >= 1
    assert s["classes_ok"] == s["classes"] and s["class_edges_ok"] >= s["class_edges"] // 2
    out = execute(s["run_dir"], start_yaw=0.0, goal_yaw=np.pi / 4, stop_on_failure=False)
    assert out["edges_run"] >= 1 and out["median_pos_err_m"] < 0.02
