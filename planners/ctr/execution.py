"""Executing roadmap edges on the second-order MuJoCo plant, one after another.

Each edge u → v is run closed loop (``stabilise.execute``, the plant's measured configuration fed to
the R-CTR MPC at every planner step, the contact heuristic re-applied at each replan: on the Allegro
plant it gave the better rotations, 0.068 vs 0.112 rad mean and 0.14 vs 0.22 rad p90 over 10 goals)
towards v's cube pose, warm-started by the stored edge plan; then the hand is repositioned into v's
contact configuration *re-fitted to the measured cube* (``RoadmapExecutor.fitted_grasp``), so the
next edge starts from the contact its plan assumes. While the cube is more than half a tolerance
from v's pose, a recovery follows (at most ``recoveries`` rounds): closed-loop MPC from the vertex
grasp at v's yaw that turns the cube towards v (the other direction after an overshoot), then the
re-fitted repositioning again. The edge succeeded if the cube then rests within the roadmap's
tolerances of v's pose (10 mm, 30 mrad by default, the paper's Table 6; not loosened). The plant's
state carries over to the next edge, so errors are never reset: a long run of successes is a long
run of physically consistent manipulation.

Command gain. The quasi-dynamic model underestimates how far the plant's cube turns for a planned
command: at the start of an Allegro edge (v001+ → v002+, fresh start) the model predicted +39, +19,
+24 mrad of yaw over the first three planner steps and the plant turned +99, +66, +71 mrad, so the
10 Hz loop overshot the goal within two steps and then had to come back with the other contact
configuration. The executor therefore applies each planned command with its stretch about the
measured joints scaled by ``command_gain`` (0.5): u_exec = q_a + g·(u − q_a). On the same edge the
yaw then approached the goal monotonically (168 → 130 → 91 → … → 3 mrad, no overshoot). Measured
on the seeded bench tour (same roadmap; 2 cores, load 4–7): the first edges of the tour, before
this gain and the re-fitted grasp and the recoveries: 13 of 20 within tolerance; with the
recoveries and the re-fit at gain 1 (stretch bound 0.05): 38 of 46, first failure at edge 8; with
all three (gain 0.5, the build's bound 0.1): 150 of 150, no cube lost, 57 edges needing a recovery
(80 rounds), 130 of 150 within tolerance already after the edge's MPC, final errors median
1.7 mm / 5 mrad, max 6.7 mm / 15 mrad, 1401 s for the tour.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dexray.planners.ctr.plant import MujocoPlant
from dexray.planners.ctr.roadmap import EdgeWorker, Roadmap, cube_pose, vertex_id, wrap, yaw_of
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
    phases: dict = field(default_factory=dict)  # cube (mm, mrad) from the targets after each phase
    recoveries: int = 0  # correction + re-grasp rounds run after the first repositioning


class RoadmapExecutor:
    """Runs edges of a Roadmap on one MujocoPlant (state kept between edges).

    ``correction_steps``: planner steps of each recovery's MPC; ``recoveries``: at most this many
    recovery rounds per edge; ``refit``: re-fit vertex grasps to the measured cube; ``max_command``:
    the plan's stretch bound on the plant (None: the build's 0.1 rad); ``command_gain``: the stretch
    scale of executed MPC commands (module docstring)."""

    lost_pos, lost_rot = 0.02, 0.3  # m, rad: beyond these the cube is out of the hand's local reach

    def __init__(
        self,
        roadmap: Roadmap,
        worker: EdgeWorker | None = None,
        mode: str = "closed",
        correction_steps: int = 15,
        recoveries: int = 3,
        refit: bool = True,
        max_command: float | None = None,  # the plan's stretch bound on the plant (None: the build's)
        command_gain: float = 0.5,
    ):
        self.rm = roadmap
        self.correction_steps = correction_steps
        self.recoveries = recoveries
        self.command_gain = command_gain
        self.refit = refit
        self.worker = worker or EdgeWorker(roadmap.p)
        self.trajopt = self.worker.trajopt
        if max_command is not None and max_command != self.worker.setup.mpc.max_command:
            self.trajopt = self.worker.setup.trajopt("rctr", max_command=max_command)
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

    # ---- the contact configuration at the measured cube -------------------------------------------
    def fitted_grasp(self, vertex: dict, q: np.ndarray) -> np.ndarray:
        """The vertex's hand joints re-fitted to the cube where it is: the fingertip centres of the
        vertex's contact configuration, fixed in the cube's frame, carried from the vertex's nominal
        cube pose to the measured one and mapped back to joints by IK (the synthesiser's damped least
        squares within the joint ranges). A contact configuration is a relation between fingers and
        object; replayed at the nominal joints on a cube a few mm or tens of mrad away it presses into
        the cube (or misses it), and the next edge's plan starts from the wrong contact. The vertex
        grasps sit near the fingers' reach, so off-centre targets are often met only to a few mm (the
        joint ranges): each finger takes the IK result where it lands nearer its target than the
        nominal joints do, and keeps the nominal joints otherwise."""
        w = self.worker
        qa = np.asarray(vertex["qa"], float)
        if not self.refit:
            return qa
        kin = w.synth.kin
        q_nom = w.hand_config(qa, vertex["yaw"])
        tips = kin.tips(q_nom)
        c_nom, c_now = q_nom[w.cube], np.asarray(q)[w.cube]
        local = (tips - c_nom[:3]) @ _rotation(c_nom[3:7])  # rows: R_nomᵀ (tip − p_nom)
        targets = c_now[:3] + local @ _rotation(c_now[3:7]).T
        q_ik = np.array(q, float)
        q_ik[w.system.qadr_a] = qa
        q_ik, _ = kin.ik(q_ik, targets)
        fit = w.system.q_a(q_ik)
        err_fit = np.linalg.norm(kin.tips(q_ik) - targets, axis=1)
        err_nom = np.linalg.norm(tips - targets, axis=1)
        out = qa.copy()
        for i in range(len(tips)):  # finger i drives inputs 4i..4i+3 (synthesis.HandKinematics)
            if err_fit[i] < err_nom[i]:
                out[4 * i : 4 * i + 4] = fit[4 * i : 4 * i + 4]
        return out

    def _regrasp(self, qa_target: np.ndarray) -> tuple[bool, str]:
        """Collision-free repositioning from the measured state into qa_target, executed, then settled."""
        w = self.worker
        path = w.repo.plan(self.plant.q, qa_target, w.qa_open)
        for u in path.commands(w.repo.p.speed):
            self.plant.step(u)
        for _ in range(3):  # settle
            self.plant.step(qa_target)
        return path.ok, path.reason

    def _errors(self, vertex: dict) -> tuple[float, float]:
        q = self.plant.q
        target = q.copy()
        target[self.worker.cube] = cube_pose(vertex["yaw"])
        return object_errors(self.worker.system, q, target)

    def _mpc(self, goal: np.ndarray, n_steps: int, U0: np.ndarray, heur):
        w = self.worker
        return execute(
            self.trajopt,
            _Continuing(self.plant, self.plant.u_prev.copy(), self.command_gain),
            self.plant.q,
            goal,
            n_steps,
            self.mode,
            heuristic=heur,
            U0=U0,
            done=w.setup.done(goal),
        )

    def run_edge(self, eid: str) -> EdgeRun:
        """Edge u → v on the plant, from wherever the previous edge left it:

        1. the closed-loop MPC towards v's cube pose, warm-started by the stored edge plan (shifted by
           the difference between the measured hand and the plan's start);
        2. the repositioning into v's contact configuration, re-fitted to the measured cube;
        3. while the cube is more than half a tolerance from v's pose (at most ``recoveries`` times):
           closed-loop MPC of ``correction_steps`` from the contact configuration of v that turns the
           cube towards v's yaw (re-fitted; v's other direction when the cube has overshot), then
           2. again. The edge always ends in v's contact configuration at the measured cube, so the
           next edge starts where its plan assumes (relative to the cube).

        The edge succeeded if the cube then rests within the roadmap's tolerances of v's pose."""
        from dexray.planners.ctr.stabilise import contact_heuristic

        t0 = time.perf_counter()
        e = self.rm.edges[eid]
        u_v, v = self.rm.vertices[e["u"]], self.rm.vertices[e["v"]]
        w = self.worker
        goal = w.hand_config(np.asarray(v["qa"]), v["yaw"])
        traj = self.rm.edge_trajectory(eid)
        T = self.trajopt.T
        us = traj["us"]
        U0 = None
        if len(us):
            shift = w.system.q_a(self.plant.q) - w.system.q_a(traj["qs"][0])
            U0 = np.array([us[min(t, len(us) - 1)] for t in range(T)]) + shift
        heur = contact_heuristic(w.system) if self.mode == "closed" else None
        phases = {}

        def mark(name, vertex):
            pe, re_ = self._errors(vertex)
            phases[name] = (round(pe * 1e3, 2), round(re_ * 1e3, 1))
            return pe, re_

        mark("start", u_v)
        res = self._mpc(goal, self.rm.p.mpc_steps, U0, heur)
        cpu = [res.socp_cpu_ms]
        mark("mpc", v)
        path_ok, path_reason = self._regrasp(self.fitted_grasp(v, self.plant.q))
        pos, rot = mark("reposition", v)
        n_corr, n_rec = 0, 0
        half_pos, half_rot = self.rm.p.pos_tol / 2, self.rm.p.rot_tol / 2
        while self.correction_steps and n_rec < self.recoveries and (pos > half_pos or rot > half_rot):
            n_rec += 1
            grasp = recovery_grasp(self.rm, v, yaw_of(self.plant.q[w.cube]), half_rot)
            if grasp is not v:
                ok_, why = self._regrasp(self.fitted_grasp(grasp, self.plant.q))
                path_ok, path_reason = path_ok and ok_, path_reason or why
            qa_r = self.plant.u_prev.copy()
            corr = self._mpc(goal, self.correction_steps, np.tile(qa_r, (T, 1)), heur)
            n_corr += len(corr.us)
            cpu.append(corr.socp_cpu_ms)
            ok_, why = self._regrasp(self.fitted_grasp(v, self.plant.q))
            path_ok, path_reason = path_ok and ok_, path_reason or why
            pos, rot = mark(f"recovery{n_rec}", v)
        self.q = self.plant.q
        ok = bool(pos <= self.rm.p.pos_tol and rot <= self.rm.p.rot_tol)
        reason = "" if ok else f"cube {pos * 1e3:.1f} mm / {rot * 1e3:.0f} mrad from {e['v']}"
        if not path_ok:
            reason = (reason + "; " if reason else "") + f"reposition: {path_reason}"
        lost = bool(pos > self.lost_pos or rot > self.lost_rot)
        return EdgeRun(
            eid,
            ok,
            pos,
            rot,
            len(res.us),
            path_ok,
            time.perf_counter() - t0,
            [float(x) for x in np.concatenate(cpu)],
            reason,
            lost,
            n_corr,
            phases,
            n_rec,
        )


def recovery_grasp(roadmap: Roadmap, v: dict, yaw_now: float, within: float) -> dict:
    """The vertex at v's yaw whose contact configuration turns the cube from yaw_now towards v's yaw
    (the (k, d) vertex was synthesised for turning by d from θ_k): v's other direction when the cube
    has overshot, v itself when the cube is within ``within`` of v's yaw or that vertex is missing."""
    turn = wrap(v["yaw"] - yaw_now)
    if abs(turn) < within:
        return v
    return roadmap.vertices.get(vertex_id(v["k"], 1 if turn > 0 else -1), v)


def _rotation(quat: np.ndarray) -> np.ndarray:
    import mujoco

    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, float))
    return R.reshape(3, 3)


class _Continuing:
    """A MujocoPlant seen through ``execute``'s interface without its reset: an edge starts from
    wherever the previous edge left the plant (positions, velocities and the last command). ``gain``
    scales each planned command's stretch about the measured joints (see ``RoadmapExecutor``)."""

    def __init__(self, plant: MujocoPlant, u_prev: np.ndarray, gain: float = 1.0):
        self.plant = plant
        self.u_prev = u_prev
        self.gain = gain

    def reset(self, q, qvel=None, u=None):  # noqa: ARG002 - continuing: keep the plant's own state
        self.plant.u_prev = self.u_prev

    @property
    def q(self):
        return self.plant.q

    def step(self, u):
        if self.gain != 1.0:
            qa = self.plant.system.q_a(self.plant.q)
            u = qa + self.gain * (np.asarray(u, float) - qa)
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
