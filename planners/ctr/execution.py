"""Executing roadmap edges on the second-order MuJoCo plant, one after another.

Each edge u → v is run closed loop (``stabilise.execute``, the plant's measured configuration fed to
the R-CTR MPC at every planner step, the contact heuristic re-applied at each replan: on the Allegro
plant it gave the better rotations, 0.068 vs 0.112 rad mean and 0.14 vs 0.22 rad p90 over 10 goals)
towards v's cube pose, warm-started by the stored edge plan;
then the repositioning into v's contact configuration is re-planned from the *measured* state (the
cube is not exactly where the model left it) and its commands are executed on the plant. If the cube
is then more than half a tolerance from v's pose, a short closed-loop correction (``correction_steps``
planner steps of the same MPC, from v's contact configuration towards v's pose) follows: on the first
12 edges of the seeded tour, 8 succeeded with it and 5 without. The edge
succeeded if the cube then rests within the roadmap's tolerances of v's pose (10 mm, 30 mrad by
default). The plant's state carries over to the next edge, so errors are never reset: a long run of
successes is a long run of physically consistent manipulation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dexray.planners.ctr.plant import MujocoPlant
from dexray.planners.ctr.roadmap import EdgeWorker, Roadmap, cube_pose
from dexray.planners.ctr.stabilise import execute, object_errors


@dataclass
class EdgeRun:
    edge: str
    ok: bool
    pos_err_m: float
    rot_err_rad: float
    mpc_steps: int
    reposition_ok: bool
    wall_s: float
    socp_cpu_ms: list[float] = field(default_factory=list)
    reason: str = ""
    lost: bool = False  # the cube left the hand's reach (beyond ``lost_pos``/``lost_rot``): reset after
    correction_steps: int = 0  # planner steps of the closed-loop correction after repositioning


class RoadmapExecutor:
    """Runs edges of a Roadmap on one MujocoPlant (state kept between edges)."""

    lost_pos, lost_rot = 0.02, 0.3  # m, rad: beyond these the cube is out of the hand's local reach

    def __init__(
        self,
        roadmap: Roadmap,
        worker: EdgeWorker | None = None,
        mode: str = "closed",
        correction_steps: int = 15,
    ):
        self.rm = roadmap
        self.correction_steps = correction_steps
        self.worker = worker or EdgeWorker(roadmap.p)
        self.plant = MujocoPlant(self.worker.system)
        self.mode = mode
        self.q = None

    def state(self) -> dict:
        """The plant's full state, to resume an execution in a later process."""
        return {
            "qpos": self.plant.q.tolist(),
            "qvel": self.plant.qvel.tolist(),
            "u_prev": self.plant.u_prev.tolist(),
        }

    def restore(self, st: dict) -> None:
        self.plant.reset(np.array(st["qpos"]), np.array(st["qvel"]), np.array(st["u_prev"]))
        self.q = self.plant.q

    def start_at(self, vertex: str) -> np.ndarray:
        v = self.rm.vertices[vertex]
        q = self.worker.hand_config(np.asarray(v["qa"]), v["yaw"])
        self.plant.reset(q)
        for _ in range(5):  # let the cube settle on the palm under the plant's gravity
            self.plant.step(np.asarray(v["qa"]))
        self.q = self.plant.q
        return self.q

    def run_edge(self, eid: str) -> EdgeRun:
        from dexray.planners.ctr.stabilise import contact_heuristic

        t0 = time.perf_counter()
        e = self.rm.edges[eid]
        v = self.rm.vertices[e["v"]]
        w = self.worker
        goal = w.hand_config(np.asarray(v["qa"]), v["yaw"])
        traj = self.rm.edge_trajectory(eid)
        T = w.trajopt.T
        us = traj["us"]
        U0 = np.array([us[min(t, len(us) - 1)] for t in range(T)]) if len(us) else None
        q_start, u_prev = self.plant.q, self.plant.u_prev.copy()
        heur = contact_heuristic(w.system) if self.mode == "closed" else None
        res = execute(
            w.trajopt,
            _Continuing(self.plant, u_prev),
            q_start,
            goal,
            self.rm.p.mpc_steps,
            self.mode,
            heuristic=heur,
            U0=U0,
            done=w.setup.done(goal),
        )
        path = w.repo.plan(self.plant.q, np.asarray(v["qa"]), w.qa_open)
        for u in path.commands(w.repo.p.speed):
            self.plant.step(u)
        for _ in range(3):  # settle
            self.plant.step(np.asarray(v["qa"]))
        self.q = self.plant.q
        target = self.q.copy()
        target[w.cube] = cube_pose(v["yaw"])
        pos, rot = object_errors(w.system, self.q, target)
        n_corr = 0
        if self.correction_steps and (pos > self.rm.p.pos_tol / 2 or rot > self.rm.p.rot_tol / 2):
            # closed-loop correction from v's contact configuration, towards v's pose
            qa_v = np.asarray(v["qa"])
            corr = execute(
                w.trajopt,
                _Continuing(self.plant, self.plant.u_prev.copy()),
                self.q,
                w.hand_config(qa_v, v["yaw"]),
                self.correction_steps,
                self.mode,
                heuristic=heur,
                U0=np.tile(qa_v, (T, 1)),
                done=w.setup.done(w.hand_config(qa_v, v["yaw"])),
            )
            n_corr = len(corr.us)
            res.socp_cpu_ms = np.concatenate([res.socp_cpu_ms, corr.socp_cpu_ms])
            for _ in range(3):  # settle
                self.plant.step(corr.us[-1] if n_corr else qa_v)
            self.q = self.plant.q
            target = self.q.copy()
            target[w.cube] = cube_pose(v["yaw"])
            pos, rot = object_errors(w.system, self.q, target)
        ok = bool(pos <= self.rm.p.pos_tol and rot <= self.rm.p.rot_tol)
        reason = "" if ok else f"cube {pos * 1e3:.1f} mm / {rot * 1e3:.0f} mrad from {e['v']}"
        if not path.ok:
            reason = (reason + "; " if reason else "") + f"reposition: {path.reason}"
        lost = bool(pos > self.lost_pos or rot > self.lost_rot)
        return EdgeRun(
            eid,
            ok,
            pos,
            rot,
            len(res.us),
            path.ok,
            time.perf_counter() - t0,
            [float(x) for x in res.socp_cpu_ms],
            reason,
            lost,
            n_corr,
        )


class _Continuing:
    """A MujocoPlant seen through ``execute``'s interface without its reset: an edge starts from
    wherever the previous edge left the plant (positions, velocities and the last command)."""

    def __init__(self, plant: MujocoPlant, u_prev: np.ndarray):
        self.plant = plant
        self.u_prev = u_prev

    def reset(self, q, qvel=None, u=None):  # noqa: ARG002 - continuing: keep the plant's own state
        self.plant.u_prev = self.u_prev

    @property
    def q(self):
        return self.plant.q

    def step(self, u):
        return self.plant.step(u)

    def penetration(self):
        return self.plant.penetration()


def tour(roadmap: Roadmap, start: str, n_edges: int, seed: int = 0) -> list[str]:
    """A seeded random walk over the roadmap's edges (both turning directions), n_edges long, that never
    enters a vertex it cannot leave (edges into dead ends are pruned first)."""
    rng = np.random.default_rng(seed)
    edges = dict(roadmap.edges)
    while True:
        has_out = {e["u"] for e in edges.values()}
        keep = {k: e for k, e in edges.items() if e["v"] in has_out}
        if len(keep) == len(edges):
            break
        edges = keep
    out = {}
    for e in edges.values():
        out.setdefault(e["u"], []).append(e["id"])
    walk, here = [], start
    for _ in range(n_edges):
        options = sorted(out.get(here, []))
        if not options:
            break
        eid = options[rng.integers(len(options))]
        walk.append(eid)
        here = roadmap.edges[eid]["v"]
    return walk
