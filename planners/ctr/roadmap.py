"""The Allegro-cube roadmap (the paper's Section 8): vertices, edges, symmetry, graph search, queries.

* **Vertices** are stable object configurations with a contact configuration: the cube resting on
  the palm centre at yaw θ_k = k·Δ (k = 0..n_yaw−1, Δ = 2π/n_yaw), each with one contact
  configuration per rotation direction d = ±1, synthesised (``synthesis``) for the goal θ_k + dΔ.
* **Symmetry.** The cube is invariant under 90° yaw, so vertex (k, d) and (k + n_yaw/4, d) need the
  same hand joints, and an edge computed from one is the edge from the other with the cube's
  trajectory rotated by 90°. Only the n_yaw/4 *classes* are synthesised and only the 4·n_yaw/4 class
  edges are computed; the graph's 4·n_yaw edges are their images.
* **Edges** (k, d) → (k + d, d′): the local R-CTR MPC from (θ_k, contact config (k, d)) to θ_{k+d}
  on the exact CQDC model, then collision-free repositioning (``reposition``) into the contact
  configuration (k + d, d′). An edge is kept when the MPC ends within ``pos_tol``/``rot_tol`` of its
  goal and the repositioning path is collision free.
* **Queries** connect a start and a goal cube pose to their nearest vertices (yaw distance), find the
  shortest path (Dijkstra, scipy.sparse.csgraph, edge weight 1 + final error / tolerance) and list
  the edges to execute.

This module is pure computation (no Ray): ``EdgeWorker`` is what a planner actor hosts.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from dexray.planners.ctr.synthesis import SynthesisParams


@dataclass
class RoadmapParams:
    n_yaw: int = 32  # vertices per turn (multiple of 4); Δ = 2π/n_yaw
    pos_tol: float = 0.01  # m: an edge (and an executed edge) succeeds within these (the paper's Table 6)
    rot_tol: float = 0.03  # rad
    mpc_steps: int = 30
    synthesis: SynthesisParams = field(default_factory=lambda: SynthesisParams(n_samples=16))
    seed: int = 0

    @property
    def delta(self) -> float:
        return 2 * np.pi / self.n_yaw

    @property
    def n_classes(self) -> int:
        return self.n_yaw // 4

    @staticmethod
    def from_dict(d: dict) -> RoadmapParams:
        d = dict(d)
        d["synthesis"] = SynthesisParams(**d.get("synthesis", {}))
        return RoadmapParams(**d)


def yaw_quat(yaw: float) -> np.ndarray:
    """(w, x, y, z) of a rotation by yaw about z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


CUBE_Z_GAP = 0.0  # the cube rests on the palm: a goal above it is unreachable (it fell 2 mm when 0.002)


def cube_pose(yaw: float) -> np.ndarray:
    from dexray.assets.ctr_systems import CUBE_HALF

    return np.concatenate([[0.0, 0.0, CUBE_HALF + CUBE_Z_GAP], yaw_quat(yaw)])


def vertex_id(k: int, d: int) -> str:
    return f"v{k:03d}{'+' if d > 0 else '-'}"


def edge_id(u: str, v: str) -> str:
    return f"{u}>{v}"


def canonical(k: int, n_classes: int) -> tuple[int, int]:
    """(class, quarter turns) with k = class + quarter·n_classes."""
    return k % n_classes, k // n_classes


def yaw_of(q_cube: np.ndarray) -> float:
    w, _, _, z = q_cube[3:7]
    return float(2 * np.arctan2(z, w))


def wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


# ---- the computation a planner actor hosts ---------------------------------------------------------
class EdgeWorker:
    """Owns the hand model, its pre-built R-CTR MPC, the synthesiser and the repositioner."""

    def __init__(self, params: RoadmapParams):
        from dexray.planners.ctr.reposition import Repositioner
        from dexray.planners.ctr.setups import make_setup
        from dexray.planners.ctr.synthesis import ContactSynthesizer

        self.p = params
        self.setup = make_setup("allegro_hand")
        self.setup.mpc.n_steps = params.mpc_steps
        self.system = self.setup.system
        self.trajopt = self.setup.trajopt("rctr")
        self.synth = ContactSynthesizer(self.system, params.synthesis)
        self.repo = Repositioner(self.system, [f"{f}_tip" for f in ("index", "middle", "ring", "thumb")])
        self.cube = self.synth.cube_qpos_hand
        from dexray.assets.ctr_systems import allegro_q0

        self.q_rest = allegro_q0(self.system)
        lo, hi = self.repo.lo, self.repo.hi
        self.qa_open = np.clip(np.zeros(16), lo, hi)  # abduction centred, every flexion at its stop + 0.05
        flex = np.array([k % 4 != 0 for k in range(16)])
        self.qa_open[flex] = lo[flex] + 0.05

    def hand_config(self, qa: np.ndarray, yaw: float) -> np.ndarray:
        q = self.q_rest.copy()
        q[self.system.qadr_a] = qa
        q[self.cube] = cube_pose(yaw)
        return q

    def synthesize_class(self, c: int, d: int) -> dict:
        """Contact configuration of vertex class (c, d); never raises."""
        t0 = time.perf_counter()
        try:
            yaw = c * self.p.delta
            q = self.hand_config(self.system.q_a(self.q_rest), yaw)
            res = self.synth.synthesize(q, [cube_pose(yaw + d * self.p.delta)])
            if res.best is None:
                return {
                    "ok": False,
                    "error": f"no reachable candidate in {res.n_sampled} samples",
                    "wall_s": time.perf_counter() - t0,
                }
            b = res.best
            return {
                "ok": True,
                "qa": self.system.q_a(b.q_hand).tolist(),
                "value": b.value,
                "radius": b.radius,
                "cost": b.cost,
                "n_sampled": res.n_sampled,
                "n_reachable": res.n_reachable,
                "wall_s": time.perf_counter() - t0,
            }
        except Exception as exc:  # a failed synthesis is a result, not a dead actor
            return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "wall_s": time.perf_counter() - t0}

    def compute_edge(self, u: dict, v: dict) -> dict:
        """Local MPC from vertex u to v's cube pose on the exact CQDC model, then repositioning into v's
        contact configuration. u, v: {"id", "yaw", "qa"}. Never raises: failures are results."""
        from dexray.planners.ctr.plant import CqdcPlant
        from dexray.planners.ctr.setups import initial_commands
        from dexray.planners.ctr.stabilise import execute, object_errors

        t0 = time.perf_counter()
        out = {"u": u["id"], "v": v["id"], "ok": False}
        try:
            q0 = self.hand_config(np.asarray(u["qa"]), u["yaw"])
            goal = self.hand_config(np.asarray(v["qa"]), v["yaw"])
            res = execute(
                self.trajopt,
                CqdcPlant(self.system),
                q0,
                goal,
                self.p.mpc_steps,
                "closed_no_heuristic",
                U0=initial_commands(self.setup, q0, goal),
                done=self.setup.done(goal),
            )
            pos, rot = object_errors(self.system, res.qs[-1], goal)
            path = self.repo.plan(res.qs[-1], np.asarray(v["qa"]), self.qa_open)
            out.update(
                pos_err_m=pos,
                rot_err_rad=rot,
                mpc_steps=len(res.us),
                fallbacks=res.fallbacks[:5],
                mpc_qs=res.qs.tolist(),
                mpc_us=res.us.tolist(),
                reposition=path.waypoints.tolist(),
                reposition_ok=path.ok,
                reposition_reason=path.reason,
                clearance_m=path.min_clearance,
                socp_cpu_ms=[float(x) for x in res.socp_cpu_ms],
                ok=bool(pos <= self.p.pos_tol and rot <= self.p.rot_tol and path.ok),
            )
        except Exception as exc:
            out["error"] = f"{type(exc).__name__}: {exc}"
        out["wall_s"] = time.perf_counter() - t0
        return out


# ---- the graph ----------------------------------------------------------------------------------------
class Roadmap:
    """Vertices and edges (class edges expanded by symmetry); saved as graph.json + edges.npz."""

    def __init__(self, params: RoadmapParams, vertices: dict, class_edges: dict, build: dict | None = None):
        self.p = params
        self.vertices = vertices  # id -> {"id", "k", "d", "yaw", "qa", ...}
        self.class_edges = class_edges  # class edge id -> result of compute_edge (with trajectories)
        self.build = build or {}
        self.edges = self._expand()

    # class structure
    @staticmethod
    def class_vertices(p: RoadmapParams) -> list[tuple[int, int]]:
        return [(c, d) for c in range(p.n_classes) for d in (1, -1)]

    @staticmethod
    def class_edge_list(p: RoadmapParams) -> list[tuple[tuple[int, int], tuple[int, int]]]:
        """(u class vertex, v vertex in absolute k with its direction), for u's class representative."""
        out = []
        for c, d in Roadmap.class_vertices(p):
            for d2 in (1, -1):
                out.append(((c, d), ((c + d) % p.n_yaw, d2)))
        return out

    @staticmethod
    def make_vertices(p: RoadmapParams, class_configs: dict) -> dict:
        vs = {}
        for k in range(p.n_yaw):
            for d in (1, -1):
                c, _ = canonical(k, p.n_classes)
                cfg = class_configs.get((c, d))
                if cfg is None or not cfg.get("ok"):
                    continue
                vid = vertex_id(k, d)
                vs[vid] = {
                    "id": vid,
                    "k": k,
                    "d": d,
                    "yaw": wrap(k * p.delta),
                    "qa": cfg["qa"],
                    "class": [c, d],
                    "cost": cfg.get("cost"),
                }
        return vs

    def _expand(self) -> dict:
        p, out = self.p, {}
        for u in self.vertices.values():
            k, d = u["k"], u["d"]
            c, quarter = canonical(k, p.n_classes)
            for d2 in (1, -1):
                v_id = vertex_id((k + d) % p.n_yaw, d2)
                if v_id not in self.vertices:
                    continue
                ce = self.class_edges.get(edge_id(vertex_id(c, d), vertex_id((c + d) % p.n_yaw, d2)))
                if ce is None or not ce.get("ok"):
                    continue
                eid = edge_id(u["id"], v_id)
                out[eid] = {
                    "id": eid,
                    "u": u["id"],
                    "v": v_id,
                    "class_edge": ce["u"] + ">" + ce["v"],
                    "quarter_turns": quarter,
                    "pos_err_m": ce["pos_err_m"],
                    "rot_err_rad": ce["rot_err_rad"],
                }
        return out

    # search
    def _matrix(self):
        from scipy.sparse import csr_matrix

        ids = sorted(self.vertices)
        index = {v: i for i, v in enumerate(ids)}
        rows, cols, w = [], [], []
        for e in self.edges.values():
            rows.append(index[e["u"]])
            cols.append(index[e["v"]])
            w.append(1.0 + e["pos_err_m"] / self.p.pos_tol + e["rot_err_rad"] / self.p.rot_tol)
        n = len(ids)
        return ids, index, csr_matrix((w, (rows, cols)), shape=(n, n))

    def nearest(self, yaw: float, toward: float | None = None) -> str:
        """The vertex nearest in yaw; among the two directions, the one turning towards ``toward``."""
        best, best_d = None, np.inf
        for v in self.vertices.values():
            dist = abs(wrap(v["yaw"] - yaw))
            if toward is not None:
                want = 1 if wrap(toward - yaw) >= 0 else -1
                dist += 0.0 if v["d"] == want else 1e-3
            if dist < best_d:
                best, best_d = v["id"], dist
        return best

    def shortest_path(self, start: str, goal_yaw: float) -> tuple[list[str], float]:
        """Vertex ids from start to a vertex nearest goal_yaw (either direction), and the path's weight."""
        from scipy.sparse.csgraph import dijkstra

        ids, index, M = self._matrix()
        dist, pred = dijkstra(M, indices=index[start], return_predecessors=True)
        near = min(abs(wrap(v["yaw"] - goal_yaw)) for v in self.vertices.values())
        targets = [vid for vid, v in self.vertices.items() if abs(wrap(v["yaw"] - goal_yaw)) <= near + 1e-9]
        target = min(targets, key=lambda t: dist[index[t]])
        if not np.isfinite(dist[index[target]]):
            return [], float("inf")
        path, i = [], index[target]
        while i != index[start]:
            path.append(ids[i])
            i = pred[i]
        return [start] + path[::-1], float(dist[index[target]])

    def query(self, start_yaw: float, goal_yaw: float) -> dict:
        """Connect start and goal to their nearest vertices (the start's two directions both tried) and
        return the lightest path between them."""
        t0 = time.perf_counter()
        near = min(abs(wrap(v["yaw"] - start_yaw)) for v in self.vertices.values())
        starts = sorted(
            vid for vid, v in self.vertices.items() if abs(wrap(v["yaw"] - start_yaw)) <= near + 1e-9
        )
        best = ([], float("inf"), starts[0] if starts else None)
        for s in starts:
            path, w = self.shortest_path(s, goal_yaw)
            if path and w < best[1]:
                best = (path, w, s)
        path, _, start = best
        return {
            "start_vertex": start,
            "path": path,
            "edges": [edge_id(a, b) for a, b in zip(path[:-1], path[1:])],
            "found": bool(path),
            "query_s": time.perf_counter() - t0,
        }

    def edge_trajectory(self, eid: str) -> dict:
        """The stored class edge of eid with its cube poses rotated to eid's quarter turn."""
        e = self.edges[eid]
        ce = self.class_edges[e["class_edge"]]
        qs = np.array(ce["mpc_qs"])
        turn = e["quarter_turns"] * np.pi / 2
        if turn:
            qs = rotate_cube_trajectory(qs, turn, self._cube_qpos())
        return {"qs": qs, "us": np.array(ce["mpc_us"]), "reposition": np.array(ce["reposition"])}

    def _cube_qpos(self) -> np.ndarray:
        return np.arange(16, 23)  # allegro_hand: 16 finger joints then the cube's free joint

    # persistence
    def save(self, directory: str | Path) -> Path:
        from dexray.cluster.rundir import atomic_path, atomic_write_text

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        light = {
            k: {kk: vv for kk, vv in v.items() if kk not in ("mpc_qs", "mpc_us", "reposition")}
            for k, v in self.class_edges.items()
        }
        graph = {
            "params": asdict(self.p),
            "vertices": self.vertices,
            "class_edges": light,
            "edges": self.edges,
            "build": self.build,
        }
        arrays = {}
        for k, v in self.class_edges.items():
            for name in ("mpc_qs", "mpc_us", "reposition"):
                if name in v:
                    arrays[f"{k}|{name}"] = np.asarray(v[name], float)
        with atomic_path(d / "edges.npz") as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        atomic_write_text(d / "graph.json", json.dumps(graph, indent=1, default=float) + "\n")
        return d

    @staticmethod
    def load(directory: str | Path) -> Roadmap:
        d = Path(directory)
        graph = json.loads((d / "graph.json").read_text())
        ce = graph["class_edges"]
        with np.load(d / "edges.npz") as z:
            for key in z.files:
                eid, name = key.split("|")
                ce.setdefault(eid, {})[name] = z[key]
        rm = Roadmap(RoadmapParams.from_dict(graph["params"]), graph["vertices"], ce, graph.get("build"))
        return rm


def rotate_cube_trajectory(qs: np.ndarray, yaw: float, cube: np.ndarray) -> np.ndarray:
    """Rotate the cube's poses in qs (rows) about the palm normal through the palm centre by yaw."""
    out = np.array(qs, float)
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = out[:, cube[0]].copy(), out[:, cube[1]].copy()
    out[:, cube[0]], out[:, cube[1]] = c * x - s * y, s * x + c * y
    qz = yaw_quat(yaw)
    for i in range(len(out)):
        w, a, b, d = out[i, cube[3:7]]
        # qz ⊗ q (world-frame rotation applied after q)
        w2, x2, y2, z2 = qz
        out[i, cube[3:7]] = (w2 * w - z2 * d, w2 * a - z2 * b, w2 * b + z2 * a, w2 * d + z2 * w)
    return out
