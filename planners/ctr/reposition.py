"""Collision-free robot repositioning between contact configurations (the second half of a roadmap edge).

After the local MPC has moved the object, the hand must move from where the MPC left it to the
contact configuration of the next vertex while the object rests (on the Allegro palm, under gravity).
The path is a via-point path in joint space: lift (each fingertip retreats ``lift`` along the
outward normal of its nearest object face and upwards, by damped least squares on its Jacobian), move
over to the target's lifted pose, descend to the target; failing that with every lift, the same
through an open-hand posture clear of the object. Every segment is checked against the
object at ``resolution`` (max joint step): every robot–object pair must keep at least ``clearance``
except within the last ``approach`` of the descent, which ends at the target's intended near
contact. A path that fails the check is retried with a larger lift; if none passes, the result says
so (the edge then fails; nothing raises).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dexray.planners.ctr.cqdc import CqdcSystem


@dataclass
class RepositionParams:
    lifts: tuple[float, ...] = (0.015, 0.025, 0.04)  # m, tried in order
    clearance: float = 5e-4  # m, robot–object distance kept along the path
    resolution: float = 0.02  # rad, max joint change between checked configurations
    approach: float = 0.3  # fraction of the final descent exempt from the clearance check
    speed: float = 0.08  # rad per planner step when the path is executed


@dataclass
class RepositionPath:
    ok: bool
    waypoints: np.ndarray  # (k, nu) robot joint waypoints, first = start, last = target
    lift: float
    min_clearance: float
    reason: str = ""

    def commands(self, speed: float) -> np.ndarray:
        """Position commands that follow the waypoints at ``speed`` (rad per planner step)."""
        out = [self.waypoints[0]]
        for a, b in zip(self.waypoints[:-1], self.waypoints[1:]):
            n = max(1, int(np.ceil(np.abs(b - a).max() / speed)))
            out += [a + (b - a) * (k / n) for k in range(1, n + 1)]
        return np.array(out[1:])


class Repositioner:
    """Plans ``RepositionPath``s for a CqdcSystem whose robot chains end in ``tip_geoms``."""

    def __init__(self, system: CqdcSystem, tip_geoms: list[str], params: RepositionParams | None = None):
        self.system, self.p = system, params or RepositionParams()
        m = system.model
        self.tips = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in tip_geoms]
        self.data = mujoco.MjData(m)
        self._jac = np.zeros((3, m.nv))
        jid = m.dof_jntid[system.idx_a]
        self.lo, self.hi = m.jnt_range[jid, 0].copy(), m.jnt_range[jid, 1].copy()
        limited = m.jnt_limited[jid].astype(bool)
        self.lo[~limited], self.hi[~limited] = -np.inf, np.inf
        # robot inputs that move each tip
        self.cols = []
        for g in self.tips:
            b, cols = m.geom_bodyid[g], []
            while b > 0:
                for j in range(m.body_jntnum[b]):
                    dof = m.jnt_dofadr[m.body_jntadr[b] + j]
                    hits = np.flatnonzero(system.idx_a == dof)
                    cols += hits.tolist()
                b = m.body_parentid[b]
            self.cols.append(np.array(sorted(cols)))
        self.robot_pairs = None

    def configure(self, q_object: np.ndarray, qa: np.ndarray) -> np.ndarray:
        """The full configuration: the object's part of ``q_object`` with the hand at ``qa``."""
        q = np.array(q_object, float)
        q[self.system.qadr_a] = qa
        return q

    def clearance(self, q: np.ndarray) -> float:
        """Smallest robot–object signed distance at q (within the model's margins; 1 if none)."""
        cs = self.system.contacts(q)
        if cs.n == 0:
            return 1.0
        robot = np.abs(cs.normal_jacobian()[:, self.system.idx_a]).sum(1) > 1e-12
        return float(cs.phi[robot].min()) if robot.any() else 1.0

    def lifted(self, q: np.ndarray, lift: float) -> np.ndarray:
        """Robot joints with every tip moved ``lift`` away from the object (outward normal + up)."""
        s, m, d = self.system, self.system.model, self.data
        cs = s.contacts(q)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        qa = s.q_a(q).copy()
        for g, cols in zip(self.tips, self.cols):
            direction = np.array([0.0, 0.0, 1.0])
            mine = [i for i, k in enumerate(cs.keys) if g in k[:2]]
            if mine:
                i = min(mine, key=lambda i: cs.phi[i])
                n = cs.normal[i] if cs.keys[i][0] == g else -cs.normal[i]  # from the tip to the object
                direction = -n + np.array([0.0, 0.0, 1.0])
            direction /= np.linalg.norm(direction)
            mujoco.mj_jacGeom(m, d, self._jac, None, g)
            J = self._jac[:, s.idx_a[cols]]
            step = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), direction * lift)
            qa[cols] = np.clip(qa[cols] + step, self.lo[cols], self.hi[cols])
        return qa

    def _segment_ok(self, q_object, a, b, exempt_tail: float) -> tuple[bool, float]:
        n = max(1, int(np.ceil(np.abs(b - a).max() / self.p.resolution)))
        worst = np.inf
        for k in range(1, n + 1):
            f = k / n
            if f > 1.0 - exempt_tail:
                break
            c = self.clearance(self.configure(q_object, a + (b - a) * f))
            worst = min(worst, c)
            if c < self.p.clearance:
                return False, worst
        return True, worst

    def plan(
        self, q_start: np.ndarray, qa_target: np.ndarray, qa_open: np.ndarray | None = None
    ) -> RepositionPath:
        """From q_start (object and robot) to the robot joints qa_target, the object held where it is.
        ``qa_open``: a posture clear of the object (the open hand); tried, via the lifted poses, when the
        direct lift–move–descend paths collide."""
        s = self.system
        qa0 = s.q_a(q_start).copy()
        q_target = self.configure(q_start, qa_target)
        reason = ""
        plans = [(lift, None) for lift in self.p.lifts]
        if qa_open is not None:
            plans.append((self.p.lifts[0], np.asarray(qa_open, float)))
        for lift, via in plans:
            up0 = self.lifted(q_start, lift)
            up1 = self.lifted(q_target, lift)
            wps = (
                [qa0, up0, up1, np.asarray(qa_target, float)]
                if via is None
                else [qa0, up0, via, up1, np.asarray(qa_target, float)]
            )
            worst, ok = np.inf, True
            for i, (a, b) in enumerate(zip(wps[:-1], wps[1:])):
                # the lift-off starts at a near contact and the descent ends at one: exempt those ends
                tail = self.p.approach if i == len(wps) - 2 else 0.0
                seg_ok, c = self._segment_ok(q_start, a, b, tail)
                if i == 0:  # lifting off: only the end matters (the start is the MPC's final contact)
                    c = self.clearance(self.configure(q_start, b))
                    seg_ok = c >= self.p.clearance
                worst = min(worst, c)
                if not seg_ok:
                    ok = False
                    reason = (
                        f"lift {lift:g}{' via open' if via is not None else ''}: segment {i} collides "
                        f"(clearance {c * 1e3:.1f} mm)"
                    )
                    break
            if ok:
                return RepositionPath(True, np.array(wps), lift, float(worst))
        return RepositionPath(
            False, np.array([qa0, np.asarray(qa_target, float)]), self.p.lifts[-1], 0.0, reason
        )
