"""Executing roadmap edges on the second-order MuJoCo plant, one after another.

Each edge u → v is run closed loop (``stabilise.execute``, the plant's measured configuration fed to
the R-CTR MPC at every planner step, the contact heuristic re-applied at each replan: on the Allegro
plant it gave the better rotations, 0.068 vs 0.112 rad mean and 0.14 vs 0.22 rad p90 over 10 goals)
towards v's cube pose, warm-started by the stored edge plan; then the hand is repositioned into v's
contact configuration *re-fitted to the measured cube* (``RoadmapExecutor.fitted_grasp``), so the
next edge starts from the contact its plan assumes. While the cube is more than half a tolerance
from v's pose, a recovery follows (at most ``recoveries`` rounds): closed-loop MPC from the vertex
grasp at v's yaw that turns the cube towards v (the other direction after an overshoot), then the
re-fitted repositioning again; when the position error is the larger share of its tolerance (the
cube slid across the palm, which turning does not undo) the round re-centres instead
(``recentre_cube``: a contact configuration synthesised for v's pose from the measured cube, then
the MPC towards it). The edge succeeded if the cube then rests within the roadmap's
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

Re-centring. On the seed-1 tour (same roadmap) the cube crept across the palm, away from the finger
bases (−x), over edges 14–18 and the turning recovery could not bring it back: 17 consecutive
edges, then failures at 14–18 mm. The fingers do not reach the cube's −x face there (the
synthesiser's reach pools hold no contact on it), so a push back is only available through the
rotated faces; the synthesised grasp for v's pose and the MPC towards it find it in part (a 4.7 mm
drift from that tour's state: 0.8 mm). With the re-centring rounds (release before the re-grasp,
the re-grasp through the open hand when no path passes the check, at most two such rounds on top
of the three turning ones) the seed-1 tour's first 40 edges all succeeded (32 in 722 s, then
resumed from the saved plant state; 21 edges needed recoveries, 46 rounds, 12 of them re-centring;
final errors median 1.9 mm / 6 mrad, max 4.3 mm / 13 mrad), and the seed-0 tour (the bench's)
still ran 150 of 150 (median 1.9 mm / 5.6 mrad, 55 edges with recoveries, 84 rounds, 1076 s). Variants on
the seed-1 tour: re-centring without the release and without extra rounds, 17 (a failed re-grasp
path swept the cube 535 mrad); with the release, 14; with extra rounds only while a turning round
remained, 21.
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
    recentres: int = 0  # of those, rounds that re-centred a drifted cube (``recovery_kind``)


class RoadmapExecutor:
    """Runs edges of a Roadmap on one MujocoPlant (state kept between edges).

    ``correction_steps``: planner steps of each recovery's MPC; ``recoveries``: at most this many
    recovery rounds per edge; ``refit``: re-fit vertex grasps to the measured cube; ``recentre``: let a
    recovery round re-centre a drifted cube (``recentre_cube``, ``recentre_steps`` planner steps), not
    only turn it; up to ``max_recentres`` such rounds come on top of ``recoveries`` (a re-centring
    leaves the yaw to the turning rounds); ``max_command``:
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
        recentre: bool = True,
        recentre_steps: int = 15,
        max_recentres: int = 2,
    ):
        self.rm = roadmap
        self.recentre = recentre
        self.recentre_steps = recentre_steps
        self.max_recentres = max_recentres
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

    def _regrasp(self, qa_target: np.ndarray, via_open: bool = False) -> tuple[bool, str]:
        """Collision-free repositioning from the measured state into qa_target, executed, then settled.
        ``via_open``: when no path passes the clearance check, go lift → open hand → lifted target →
        target anyway (the planner's own fallback is the straight joint move, which can sweep the
        cube; used by the re-centring rounds, whose synthesised grasps often have no checked path)."""
        from dexray.planners.ctr.reposition import RepositionPath

        w = self.worker
        q = self.plant.q
        path = w.repo.plan(q, qa_target, w.qa_open)
        if via_open and not path.ok:
            lift = w.repo.p.lifts[1]
            up1 = w.repo.lifted(w.repo.configure(q, qa_target), lift)
            wps = [w.system.q_a(q), w.repo.lifted(q, lift), w.qa_open, up1, np.asarray(qa_target, float)]
            path = RepositionPath(False, np.array(wps), lift, 0.0, path.reason)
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

    def recovery_round(self, v: dict, pos: float, rot: float, heur=None, recentre: bool = True):
        """One recovery round towards vertex v from the measured cube, (pos, rot) its errors: a
        re-centring (``recentre_cube``) when ``recovery_kind`` says the drift is mostly translation,
        else closed-loop MPC from the vertex grasp that turns the cube towards v (``recovery_grasp``);
        then the repositioning into v's contact configuration re-fitted to the cube. ``recentre``
        False: always turn. Returns (kind, MPC result, repositioning ok, first failure reason)."""
        w = self.worker
        kind = recovery_kind(pos, rot, self.rm.p) or "turn"
        if kind == "recentre" and recentre:
            corr, ok, why = self.recentre_cube(v["yaw"], heur)
        else:
            kind, ok, why = "turn", True, ""
            grasp = recovery_grasp(self.rm, v, yaw_of(self.plant.q[w.cube]), self.rm.p.rot_tol / 2)
            if grasp is not v:
                ok, why = self._regrasp(self.fitted_grasp(grasp, self.plant.q))
            goal = w.hand_config(np.asarray(v["qa"]), v["yaw"])
            U0 = np.tile(self.plant.u_prev.copy(), (self.trajopt.T, 1))
            corr = self._mpc(goal, self.correction_steps, U0, heur)
        if kind == "recentre":
            self._release()
        ok2, why2 = self._regrasp(self.fitted_grasp(v, self.plant.q), via_open=kind == "recentre")
        return kind, corr, ok and ok2, why or why2

    def _release(self, lift: float = 0.025, steps: int = 3) -> None:
        """Every fingertip backs off the cube (its outward normal and up, ``Repositioner.lifted``).
        After a re-centring the synthesised grasp often has no collision-free repositioning path into
        the vertex's grasp, and the failed plan's direct joint move then swept the cube round (a
        9.9 → 572 mrad turn measured on the seed-1 tour's state); from the released hand it has one."""
        qa = self.worker.repo.lifted(self.plant.q, lift)
        for _ in range(steps):
            self.plant.step(qa)

    def recentre_cube(self, yaw: float, heur=None):
        """One re-centring round: the cube has drifted across the palm, which turning cannot undo. A
        contact configuration is synthesised at the measured cube for the goal "cube back at the palm
        centre at ``yaw``" (the vertex's pose: the synthesiser's V − α·r² for that goal), the hand is
        repositioned into it, and the closed-loop MPC runs ``recentre_steps`` towards that goal.
        Returns (MPC result, repositioning ok, reason); the caller re-grasps into the vertex's
        contact configuration afterwards."""
        w = self.worker
        q = self.plant.q.copy()
        target = cube_pose(yaw)
        syn = w.synth.synthesize(q, [target])
        ok, why = True, ""
        if syn.best is not None:
            ok, why = self._regrasp(w.system.q_a(syn.best.q_hand), via_open=True)
        goal = self.plant.q.copy()
        goal[w.cube] = target
        qa_r = self.plant.u_prev.copy()
        res = self._mpc(goal, self.recentre_steps, np.tile(qa_r, (self.trajopt.T, 1)), heur)
        return res, ok, why or ("" if syn.best is not None else "re-centring: no reachable grasp")

    def run_edge(self, eid: str) -> EdgeRun:
        """Edge u → v on the plant, from wherever the previous edge left it:

        1. the closed-loop MPC towards v's cube pose, warm-started by the stored edge plan (shifted by
           the difference between the measured hand and the plan's start);
        2. the repositioning into v's contact configuration, re-fitted to the measured cube;
        3. while the cube is more than half a tolerance from v's pose (at most ``recoveries`` times):
           ``recovery_round``: a re-centring when the position error is the larger share of its
           tolerance, else closed-loop MPC of ``correction_steps`` from the contact configuration of
           v that turns the cube towards v's yaw (re-fitted; v's other direction when the cube has
           overshot); then 2. again. The edge always ends in v's contact configuration at the
           measured cube, so the next edge starts where its plan assumes (relative to the cube).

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
        n_corr, n_rec, n_cen = 0, 0, 0
        half_pos, half_rot = self.rm.p.pos_tol / 2, self.rm.p.rot_tol / 2
        while self.correction_steps and (pos > half_pos or rot > half_rot):
            # re-centring rounds come on top of the turning ones, at most max_recentres of them
            allow = self.recentre and n_cen < self.max_recentres
            if n_rec - n_cen >= self.recoveries and not (
                allow and recovery_kind(pos, rot, self.rm.p) == "recentre"
            ):
                break
            n_rec += 1
            kind, corr, ok_, why = self.recovery_round(v, pos, rot, heur, allow)
            n_cen += int(kind == "recentre")
            path_ok, path_reason = path_ok and ok_, path_reason or why
            n_corr += len(corr.us)
            cpu.append(corr.socp_cpu_ms)
            name = f"{'recentre' if kind == 'recentre' else 'recovery'}{n_rec}"
            pos, rot = mark(name, v)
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
            n_cen,
        )


def recovery_kind(pos: float, rot: float, p) -> str | None:
    """What a recovery round should correct: None within half of both tolerances; "recentre" when the
    position error is over half its tolerance and the larger share of its tolerance (a cube that has
    slid across the palm: the turning recovery cannot bring it back); "turn" otherwise."""
    half_pos, half_rot = p.pos_tol / 2, p.rot_tol / 2
    if pos <= half_pos and rot <= half_rot:
        return None
    if pos > half_pos and pos / p.pos_tol >= rot / p.rot_tol:
        return "recentre"
    return "turn"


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
