"""Running CTR plans on the second-order MuJoCo plant: open loop, closed loop, and closed loop without
the heuristic (the paper's Section 6, Algorithm 3 "MPCProj").

* ``open``: the CTR-MPC is run on its own model (the exact CQDC step) and its input sequence is then
  replayed on the plant without feedback.
* ``closed``: at every planner step the plant's configuration is measured (its velocities are not:
  the planner is quasi-dynamic), the contact heuristic is re-applied to the warm start, CtrTrajOpt
  replans and its first input is executed over the physics steps of one planner step.
* ``closed_no_heuristic``: the same, warm-started only by the previous plan shifted by one.

The heuristic (``contact_heuristic``) is the Brief Review's "guide the robot into contact", made
generic through the contact geometry MuJoCo reports, and re-applied at every replan (Algorithm 3).
When the measured state has lost contact (no robot chain within ``touch`` of the object: the
second-order plant bounces and lags, and lacks the model's Anitescu "hydroplaning", so contacts the
plan relied on open), it takes, per kinematic chain of the robot (a finger, an arm, the pusher)
within ``engage`` of the object, the chain's closest contact and, if the warm-start command does not
press into it by ``depth`` (the stiffness model's contact force is Kp times that penetration of the
command), adds the least-norm joint offset along the contact normal that does, to every input of
the warm start. While any chain touches, the warm start is left alone: a variant that pressed every
open finger near the cube at every replan was measured to hurt (Allegro, 0.2 rad yaw, one episode:
21 mm vs 2 mm final error without it), so the heuristic only restores lost contact.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dexray.planners.ctr.cqdc import CqdcSystem
from dexray.planners.ctr.plant import MujocoPlant
from dexray.planners.ctr.trajopt import CtrTrajOpt

log = logging.getLogger(__name__)

MODES = ("open", "closed", "closed_no_heuristic")
Heuristic = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]  # (q, goal, U) -> U


def robot_chains(system: CqdcSystem) -> np.ndarray:
    """Chain id per robot input: the root robot joint of its kinematic branch (u order)."""
    m = system.model
    dof_to_u = {int(d): k for k, d in enumerate(system.idx_a)}
    chain = np.empty(system.nu, dtype=int)
    for k, d in enumerate(system.idx_a):
        root = int(d)
        parent = int(m.dof_parentid[root])
        while parent >= 0 and parent in dof_to_u:
            root, parent = parent, int(m.dof_parentid[parent])
        chain[k] = dof_to_u[root]
    return chain


def contact_heuristic(
    system: CqdcSystem, depth: float = 0.002, engage: float = 0.02, touch: float = 5e-4, ridge: float = 1e-6
) -> Heuristic:
    """The contact-maintaining warm-start correction described in the module docstring."""
    chains = robot_chains(system)
    ids = np.unique(chains)

    def apply(q: np.ndarray, goal: np.ndarray, U: np.ndarray) -> np.ndarray:
        cs = system.contacts(q)
        if cs.n == 0:
            return U
        robot = np.abs(cs.normal_jacobian()[:, system.idx_a]).sum(1) > 1e-9
        if np.any(cs.phi[robot] <= touch):  # still in contact: leave the plan alone
            return U
        Jn = cs.normal_jacobian()[:, system.idx_a]  # (nc, nu): ∂φ/∂q_a
        stretch = U[0] - system.q_a(q)
        rows, rhs = [], []
        for c in ids:
            cols = chains == c
            touching = np.abs(Jn[:, cols]).sum(1) > 1e-9
            if not touching.any():
                continue
            i = np.flatnonzero(touching)[np.argmin(cs.phi[touching])]
            if cs.phi[i] > engage:
                continue
            commanded = cs.phi[i] + Jn[i] @ stretch  # gap the command implies (< 0: presses)
            if commanded > -depth:
                row = np.zeros(system.nu)
                row[cols] = Jn[i, cols]
                rows.append(row)
                rhs.append(-depth - commanded)
        if not rows:
            return U
        G = np.array(rows)
        delta = G.T @ np.linalg.solve(G @ G.T + ridge * np.eye(len(rows)), np.array(rhs))
        return U + delta

    return apply


@dataclass
class ExecutionResult:
    mode: str
    qs: np.ndarray  # (n+1, nq) measured plant configurations, one per planner step
    us: np.ndarray  # (n, nu) commands
    socp_cpu_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    socp_wall_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    fallbacks: list[str] = field(default_factory=list)
    n_heuristic: int = 0  # replans whose warm start the heuristic changed
    wall_s: float = 0.0
    max_penetration: float = 0.0
    robot_path: float = 0.0  # length of the robot's joint-space path over the planner steps (rad or m)


def execute(
    trajopt: CtrTrajOpt,
    plant: MujocoPlant,
    q0: np.ndarray,
    goal: np.ndarray,
    n_steps: int,
    mode: str = "closed",
    heuristic: Heuristic | None = None,
    iters_per_step: int = 2,
    U0: np.ndarray | None = None,
    done: Callable[[np.ndarray], bool] | None = None,
) -> ExecutionResult:
    """Run one of ``MODES`` from q0 (at rest) towards goal for n_steps planner steps on the plant."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}")
    s = trajopt.system
    t0 = time.perf_counter()
    plant.reset(q0)
    U = np.tile(s.q_a(q0), (trajopt.T, 1)) if U0 is None else np.array(U0, float)
    if mode == "open":  # plan on the model (closing the loop there), then replay the inputs blind
        from dexray.planners.ctr.plant import CqdcPlant

        plan = execute(
            trajopt, CqdcPlant(s), q0, goal, n_steps, "closed_no_heuristic", None, iters_per_step, U, done
        )
        qs, pen = [plant.q], 0.0
        for u in plan.us:
            qs.append(plant.step(u))
            pen = max(pen, plant.penetration())
        return ExecutionResult(
            mode,
            np.array(qs),
            plan.us,
            plan.socp_cpu_ms,
            plan.socp_wall_ms,
            plan.fallbacks,
            0,
            time.perf_counter() - t0,
            pen,
            _path(s, qs),
        )
    use_h = mode == "closed" and heuristic is not None
    qs, us, cpu, wall, fbs = [plant.q], [], [], [], []
    n_h, pen = 0, 0.0
    for _ in range(n_steps):
        q = plant.q
        if use_h:
            U_h = heuristic(q, goal, U)
            n_h += int(not np.array_equal(U_h, U))
            U = U_h
        try:
            res = trajopt.solve(q, U, goal, n_iter=iters_per_step)
            cpu += res.socp_cpu_ms
            wall += res.socp_wall_ms
            fbs += res.fallbacks
            U_plan = res.U
        except RuntimeError as exc:  # no smoothed step from the measured state: hold, and say so
            log.info("CTR replan failed (%s); holding the previous command", exc)
            fbs.append(f"replan: {exc}")
            U_plan = U
        u = U_plan[0]
        qs.append(plant.step(u))
        us.append(u.copy())
        pen = max(pen, plant.penetration())
        U = np.vstack([U_plan[1:], U_plan[-1:]])
        if done is not None and done(qs[-1]):
            break
    return ExecutionResult(
        mode,
        np.array(qs),
        np.array(us),
        np.array(cpu),
        np.array(wall),
        fbs,
        n_h,
        time.perf_counter() - t0,
        pen,
        _path(s, qs),
    )


def _path(system: CqdcSystem, qs) -> float:
    qa = np.array([system.q_a(q) for q in qs])
    return float(np.linalg.norm(np.diff(qa, axis=0), axis=1).sum()) if len(qa) > 1 else 0.0


def object_errors(system: CqdcSystem, q: np.ndarray, goal: np.ndarray) -> tuple[float, float]:
    """(position error m, rotation error rad) of the object: the translation and rotation parts of the
    tangent difference (planar: x, y and |yaw|; free body: world translation, body-frame rotation)."""
    e = system.difference(goal, q)[system.idx_o]
    if len(e) == 3:  # planar x, y, yaw
        return float(np.hypot(e[0], e[1])), float(abs(e[2]))
    return float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:6]))
