"""`dexray ctr roadmap ...`: build the Allegro-cube roadmap with planner actors, query it, execute it.

* ``build``: a pool of planner actors (``planners/ctr/actor.py``) synthesises the contact
  configuration of every vertex class, then computes every class edge (local MPC + collision-free
  repositioning) in parallel; the graph (symmetry-expanded) and the edge trajectories are saved in
  ``<run>/roadmap/`` (graph.json, edges.npz) with the merged config and a report. A planner actor
  killed mid-call is restarted by Ray and its call resubmitted (at most ``max_attempts`` times);
  failed solves are results (``ok: false``), logged in ``<run>/build_log.jsonl``.
* ``query``: nearest vertices of a start and a goal yaw, the shortest path between them.
* ``execute``: a query's path, or a seeded random tour of ``n`` edges, run edge by edge on the
  second-order MuJoCo plant; each edge's outcome goes to ``<run>/executions/<name>.jsonl`` and the
  run of consecutive successes is counted.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from dexray.cluster.errors import UserError
from dexray.planners.ctr.roadmap import Roadmap, RoadmapParams, edge_id, vertex_id, wrap
from dexray.planners.ctr.synthesis import SynthesisParams


@dataclass
class RoadmapConfig:
    roadmap: RoadmapParams = field(default_factory=RoadmapParams)
    workers: int = 2
    actor_cpus: float = 1.0
    max_attempts: int = 3  # per actor call lost to a dead actor
    name: str = "allegro-cube"

    @staticmethod
    def quick() -> RoadmapConfig:
        """A small roadmap for smoke tests: 16 vertices per turn (4 classes), few synthesis samples."""
        return RoadmapConfig(
            roadmap=RoadmapParams(
                n_yaw=16, mpc_steps=25, synthesis=SynthesisParams(n_samples=6, value_iters=2)
            )
        )


QUICK_OVERRIDES = [
    "roadmap.n_yaw=16",
    "roadmap.mpc_steps=25",
    "roadmap.synthesis.n_samples=6",
    "roadmap.synthesis.value_iters=2",
]


# ---- build -----------------------------------------------------------------------------------------
def _pool_map(
    actors,
    calls,
    method: str,
    max_attempts: int,
    on_result=None,
    log=None,
    ready: str = "ping",
    restart_timeout_s: float = 120.0,
) -> dict:
    """Run ``calls`` {key: args} over the actors, every actor busy; a call lost with its actor (the
    actor died: Ray restarts it) is resubmitted once the actor answers ``ready`` again, up to
    ``max_attempts`` times in all."""
    import ray

    queue = list(calls.items())
    attempts = {k: 0 for k in calls}
    running, results = {}, {}

    def submit(actor):
        key, args = queue.pop(0)
        attempts[key] += 1
        running[getattr(actor, method).remote(*args)] = (actor, key)

    def wait_restarted(actor) -> bool:
        deadline = time.monotonic() + restart_timeout_s
        while time.monotonic() < deadline:
            try:
                ray.get(getattr(actor, ready).remote(), timeout=30)
                return True
            except (ray.exceptions.RayActorError, ray.exceptions.GetTimeoutError):
                time.sleep(0.5)
        return False

    for a in actors:
        if queue:
            submit(a)
    while running:
        done, _ = ray.wait(list(running), num_returns=1)
        actor, key = running.pop(done[0])
        try:
            out = ray.get(done[0])
            out["attempts"] = attempts[key]
            results[key] = out
        except ray.exceptions.RayActorError as exc:
            if log:
                log({"event": "actor_died", "call": method, "key": str(key), "attempt": attempts[key]})
            if attempts[key] < max_attempts:
                queue.insert(0, (key, calls[key]))
            else:
                results[key] = {
                    "ok": False,
                    "attempts": attempts[key],
                    "error": f"{method} {key}: its actor died {attempts[key]} times ({type(exc).__name__})",
                }
            if not wait_restarted(actor):
                raise RuntimeError(
                    f"a planner actor did not come back within {restart_timeout_s:g} s"
                ) from exc
        else:
            if on_result:
                on_result(key, out)
        if queue:
            submit(actor)
    return results


def build(
    cfg: RoadmapConfig,
    runs_root: str | Path = "runs",
    address: str | None = None,
    run_dir: str | Path | None = None,
    chaos: dict | None = None,
) -> dict:
    """Build the roadmap into a new run directory (or ``run_dir``); returns the build summary."""
    import ray

    from dexray.cluster.config import save_config
    from dexray.cluster.progress import progress
    from dexray.cluster.rundir import RunDir
    from dexray.cluster.runtime import Demand, check_fits, connect
    from dexray.planners.ctr.actor import remote_planner_actor

    p = cfg.roadmap
    if p.n_yaw % 4 or p.n_yaw < 4:
        raise UserError(
            f"roadmap.n_yaw must be a positive multiple of 4 (the cube's symmetry), got {p.n_yaw}"
        )
    run = RunDir.open(run_dir) if run_dir else RunDir.create("ctr", cfg.name, runs_root)
    save_config(cfg, run.config_path)
    log_path = run.path / "build_log.jsonl"

    def log(row):
        with open(log_path, "a") as f:
            f.write(json.dumps(row, default=float) + "\n")

    t0 = time.perf_counter()
    connect(address)
    check_fits([Demand("planner actor", {"CPU": cfg.actor_cpus}, cfg.workers)])
    cls = remote_planner_actor(num_cpus=cfg.actor_cpus)
    params = asdict(p)
    actors = [cls.remote(params, chaos) for _ in range(cfg.workers)]
    ray.get([a.ping.remote() for a in actors])
    setup_s = time.perf_counter() - t0
    classes = Roadmap.class_vertices(p)
    class_edges = Roadmap.class_edge_list(p)
    with progress(len(classes) + len(class_edges), "ctr roadmap") as bar:

        def done(key, out):
            log(
                {
                    "event": "result",
                    "key": str(key),
                    **{
                        k: v
                        for k, v in out.items()
                        if k not in ("mpc_qs", "mpc_us", "reposition", "qa", "socp_cpu_ms")
                    },
                }
            )
            bar.advance(1, ok=bool(out.get("ok")))

        t1 = time.perf_counter()
        synth = _pool_map(actors, {cd: cd for cd in classes}, "synthesize_class", cfg.max_attempts, done, log)
        synth_s = time.perf_counter() - t1
        vertices = Roadmap.make_vertices(p, synth)
        calls = {}
        for (c, d), (k2, d2) in class_edges:
            u, v = vertex_id(c, d), vertex_id(k2, d2)
            if u in vertices and v in vertices:
                calls[edge_id(u, v)] = (_vertex_arg(vertices[u]), _vertex_arg(vertices[v]))
            else:
                bar.advance(1, ok=False)
        t2 = time.perf_counter()
        edges = _pool_map(actors, calls, "compute_edge", cfg.max_attempts, done, log)
        edges_s = time.perf_counter() - t2
    for a in actors:
        ray.kill(a)
    build_s = time.perf_counter() - t0
    socp = np.concatenate(
        [np.asarray(e.get("socp_cpu_ms", []), float) for e in edges.values()] or [np.zeros(0)]
    )
    summary = {
        "run_dir": str(run.path),
        "build_s": build_s,
        "actor_setup_s": setup_s,
        "synthesis_s": synth_s,
        "edges_s": edges_s,
        "workers": cfg.workers,
        "classes": len(classes),
        "classes_ok": sum(bool(s.get("ok")) for s in synth.values()),
        "class_edges": len(class_edges),
        "class_edges_ok": sum(bool(e.get("ok")) for e in edges.values()),
        "edge_attempts_max": max([e.get("attempts", 1) for e in edges.values()], default=0),
        "actor_restarts": sum(
            max(0, e.get("attempts", 1) - 1) for e in list(edges.values()) + list(synth.values())
        ),
        "socp_cpu_ms_p50": float(np.percentile(socp, 50)) if len(socp) else None,
        "socp_cpu_ms_p99": float(np.percentile(socp, 99)) if len(socp) else None,
    }
    rm = Roadmap(
        p,
        vertices,
        {k: {kk: vv for kk, vv in e.items() if kk != "socp_cpu_ms"} for k, e in edges.items()},
        summary,
    )
    summary["vertices"], summary["edges"] = len(rm.vertices), len(rm.edges)
    rm.build = summary
    rm.save(run.path / "roadmap")
    _report(run, summary)
    return summary


def _vertex_arg(v: dict) -> dict:
    return {"id": v["id"], "yaw": v["yaw"], "qa": v["qa"]}


def _report(run, summary: dict) -> None:
    from dexray.cluster.rundir import atomic_write_text

    lines = ["# CTR roadmap (Allegro cube)", ""]
    lines += [f"- {k}: {v:.4g}" if isinstance(v, float) else f"- {k}: {v}" for k, v in summary.items()]
    atomic_write_text(run.report_path, "\n".join(lines) + "\n")


def open_roadmap(run_dir: str | Path) -> Roadmap:
    from dexray.cluster.rundir import RunDir

    run = RunDir.open(run_dir)
    if not (run.path / "roadmap" / "graph.json").is_file():
        raise UserError(f"{run.path} has no roadmap (run `dexray ctr roadmap build` first)")
    return Roadmap.load(run.path / "roadmap")


# ---- query and execute ------------------------------------------------------------------------------
def query(run_dir: str | Path, start_yaw: float, goal_yaw: float) -> dict:
    rm = open_roadmap(run_dir)
    return rm.query(wrap(start_yaw), wrap(goal_yaw))


def execute(
    run_dir: str | Path,
    edges: list[str] | None = None,
    start_yaw: float = 0.0,
    goal_yaw: float | None = None,
    tour_edges: int = 0,
    seed: int = 0,
    name: str | None = None,
    stop_on_failure: bool = True,
    budget_s: float | None = None,
    resume: bool = False,
) -> dict:
    """Run a query's path (start → goal) or a random tour on the MuJoCo plant, edge by edge.

    ``resume``: continue the execution called ``name`` where a previous call (stopped by its
    ``budget_s``) left it: the plant's full state and the counters are kept in NAME.state.json."""
    from dexray.cluster.progress import progress
    from dexray.cluster.rundir import atomic_write_text
    from dexray.planners.ctr.execution import RoadmapExecutor, tour

    rm = open_roadmap(run_dir)
    q = None
    if edges is None:
        if goal_yaw is not None:
            q = rm.query(wrap(start_yaw), wrap(goal_yaw))
            if not q["found"]:
                raise UserError(f"no roadmap path from yaw {start_yaw:g} to {goal_yaw:g}")
            edges, start = q["edges"], q["start_vertex"]
        else:
            start = rm.nearest(wrap(start_yaw))
            edges = tour(rm, start, tour_edges, seed)
    else:
        for e in edges:
            if e not in rm.edges:
                raise UserError(f"unknown roadmap edge {e!r}")
        start = rm.edges[edges[0]]["u"] if edges else rm.nearest(wrap(start_yaw))
    ex = RoadmapExecutor(rm)
    out_dir = Path(run_dir) / "executions"
    out_dir.mkdir(exist_ok=True)
    name = name or time.strftime("%Y%m%d-%H%M%S")
    log_path, state_path = out_dir / f"{name}.jsonl", out_dir / f"{name}.state.json"
    from dexray.planners.ctr.execution import EdgeRun

    runs, done_ids = [], 0
    if resume and state_path.exists():
        st = json.loads(state_path.read_text())
        if st["edges"] != edges:
            raise UserError(f"{state_path} is an execution of other edges; use another --name")
        ex.restore(st["plant"])
        runs = [EdgeRun(**json.loads(line)) for line in log_path.read_text().splitlines()[: st["done"]]]
        done_ids = st["done"]
        log_path.write_text("".join(json.dumps(asdict(r), default=float) + "\n" for r in runs))
    else:
        log_path.unlink(missing_ok=True)
        ex.start_at(start)
    consecutive, first_failure, resets = 0, None, 0
    streak, longest, held, held_streak = 0, 0, 0, True
    t0 = time.perf_counter()

    def tally(r):
        nonlocal consecutive, first_failure, streak, longest, held, held_streak
        if first_failure is None:
            if r.ok:
                consecutive += 1
            else:
                first_failure = r.edge
        streak = streak + 1 if r.ok else 0
        longest = max(longest, streak)
        if held_streak and not r.lost:
            held += 1
        held_streak = held_streak and not r.lost

    for r in runs:
        tally(r)
        resets += int(r.lost)
    with progress(len(edges), "ctr execute", start=done_ids) as bar:
        for eid in edges[done_ids:]:
            if budget_s is not None and time.perf_counter() - t0 > budget_s:
                break
            if stop_on_failure and first_failure is not None:
                break
            r = ex.run_edge(eid)
            runs.append(r)
            with open(log_path, "a") as f:
                f.write(json.dumps(asdict(r), default=float) + "\n")
            tally(r)
            bar.advance(1, ok=r.ok, streak=consecutive)
            if r.lost and not stop_on_failure:  # out of the hand's reach: put it back at the target vertex
                ex.start_at(rm.edges[eid]["v"])
                resets += 1
            atomic_write_text(
                state_path, json.dumps({"edges": edges, "done": len(runs), "plant": ex.state()})
            )
    socp = np.concatenate([np.asarray(r.socp_cpu_ms) for r in runs] or [np.zeros(0)])
    return {
        "start_vertex": start,
        "query": q,
        "tolerance": {"pos_m": rm.p.pos_tol, "rot_rad": rm.p.rot_tol},
        "edges_planned": len(edges),
        "edges_run": len(runs),
        "complete": len(runs) == len(edges) or (stop_on_failure and first_failure is not None),
        "edges_ok": sum(r.ok for r in runs),
        "success_rate": float(np.mean([r.ok for r in runs])) if runs else None,
        "consecutive_edges": consecutive,
        "longest_streak": longest,
        "consecutive_edges_without_loss": held,
        "resets_after_loss": resets,
        "first_failure": first_failure,
        "first_failure_reason": next((r.reason for r in runs if not r.ok), None),
        "edges_with_recovery": sum(r.recoveries > 0 for r in runs),
        "recovery_rounds": sum(r.recoveries for r in runs),
        "failure_reasons": [f"{r.edge}: {r.reason}" for r in runs if not r.ok][:20],
        "median_pos_err_m": float(np.median([r.pos_err_m for r in runs])) if runs else None,
        "median_rot_err_rad": float(np.median([r.rot_err_rad for r in runs])) if runs else None,
        "wall_s": time.perf_counter() - t0,
        "socp_cpu_ms_p50": float(np.percentile(socp, 50)) if len(socp) else None,
        "log": str(log_path),
    }


def bench_roadmap(
    work_dir: str | Path,
    cfg: RoadmapConfig,
    tour_edges: int = 150,
    address: str | None = None,
    budget_s: float | None = None,
) -> dict:
    """Build (once; a finished build in work_dir is reused) and run a tour; for `dexray bench ctr`."""
    from dexray.cluster.rundir import RunDir

    work = Path(work_dir)
    marker = work / "run_dir.txt"
    t0 = time.perf_counter()
    if marker.exists() and (Path(marker.read_text().strip()) / "roadmap" / "graph.json").exists():
        run_dir = Path(marker.read_text().strip())
        summary = json.loads((run_dir / "roadmap" / "graph.json").read_text())["build"]
    else:
        work.mkdir(parents=True, exist_ok=True)
        summary = build(cfg, runs_root=work, address=address)
        run_dir = Path(summary["run_dir"])
        marker.write_text(str(run_dir) + "\n")
    RunDir.open(run_dir)
    left = None if budget_s is None else max(0.0, budget_s - (time.perf_counter() - t0))
    ex = (
        execute(
            run_dir,
            tour_edges=tour_edges,
            name="bench-tour",
            budget_s=left,
            stop_on_failure=False,
            resume=True,
        )
        if tour_edges
        else {}
    )
    return {
        "build_s": summary["build_s"],
        "build": summary,
        "tour": ex,
        "consecutive_edges": ex.get("consecutive_edges"),
        "complete": bool(ex) and ex["complete"],
    }
