"""One place for each system's CTR-MPC settings, start configuration and goal sampler.

The ablation, the r × H sweep, the second-order plant study and the roadmap all plan with these,
so a number in the bench and a number in a test come from the same configuration.

Settings (chosen here; the paper gives none of them, digest §8.5):

=================  =================  ====================  ==========================
                   planar pushing     IiwaBimanual          Allegro + cube
=================  =================  ====================  ==========================
h, κ               0.1 s, 3000        0.05 s, 3000          0.1 s, 1000
T, r               10, 0.02           10, 0.2               5, 0.1
ETR scaling        1                  1                     cube translation × 10
                                                            (1 cm ≙ 0.1 rad)
cost weights q     box x, y 10;       cyl x, y 10; yaw 3    cube pos 100; rot 10
                   yaw 1
|u − q_a| ≤        0.05 m             0.2 rad               0.1 rad, u in joint range
geometry           frozen             frozen                frozen
MPC steps          40 (4 s)           40 (2 s)              30 (3 s)
ends early within  1 mm, 5 mrad       1 mm, 5 mrad          2 mm, 10 mrad
SOCP iterations    2 per control step (warm-started by the shifted plan), all systems
hard goal if       moved ≥ 12 cm or   moved ≥ 4 cm or       moved ≥ 8 mm or
                   turned ≥ 0.15 rad  turned ≥ 0.3 rad      turned ≥ 0.15 rad (cube
                   (≤ 30 cm, 0.6)     (≤ 12 cm, 0.8)        still on the palm;
                                                            ≤ 2 cm, 0.4)
=================  =================  ====================  ==========================

"Frozen" geometry (J_i held at the nominal, φ_i linearised) makes the sensitivities 20–40× cheaper
than "full" for the arm and hand systems (the episode 25% cheaper for pushing) and reached the same
goals in the foundation tests and on pushing goals (4 goals: 6–16 mm either way).

IiwaBimanual's κ and r (R-CTR on the exact CQDC step, 12 hard goals, mean final position error):
κ 300, r 0.05: 33 mm (the arms hover where the smoothed model pushes at a distance the exact step does
not); κ 3000: r 0.02 21 mm, r 0.05 15 mm, r 0.1 4.8 mm, r 0.2 2.6 mm, r 0.4 2.7 mm; κ 1000, r 0.2: 9.7 mm.

Goals are **locally reachable by construction**: each is the object configuration at the end of a
random smooth command sequence applied to the exact CQDC step from the start configuration (so some
input sequence reaches it) and it is **hard**: kept only if it moves the object beyond a threshold
(a displacement or rotation the MPC must plan contact for, not a nudge).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dexray.planners.ctr.cqdc import CqdcParams, CqdcSystem
from dexray.planners.ctr.socp import SocpWeights
from dexray.planners.ctr.trajopt import CtrTrajOpt

SYSTEMS = ("planar_pushing", "iiwa_bimanual", "allegro_hand")


@dataclass
class MpcSettings:
    """Everything CtrTrajOpt / the MPC loop need besides the system."""

    T: int
    radius: float
    weights: SocpWeights
    n_iter: int = 3
    iters_per_step: int = 2
    n_contacts: int | None = None
    geometry: str = "frozen"
    tr_scale_q: np.ndarray | float = 1.0
    max_command: float | None = None
    joint_limits: bool = False
    n_steps: int = 40  # MPC steps of an episode
    stop_pos: float = 1e-3  # an episode ends early once within these of the goal
    stop_rot: float = 5e-3


@dataclass
class SystemSetup:
    name: str
    system: CqdcSystem
    q0: np.ndarray
    mpc: MpcSettings
    goal_walk: dict = field(default_factory=dict)  # parameters of the goal sampler

    def trajopt(
        self, kind: str = "rctr", radius: float | None = None, T: int | None = None, max_command=None
    ) -> CtrTrajOpt:
        m, s = self.mpc, self.system
        bounds = None
        if m.joint_limits:
            jid = s.model.dof_jntid[s.idx_a]
            bounds = (s.model.jnt_range[jid, 0].copy(), s.model.jnt_range[jid, 1].copy())
        return CtrTrajOpt(
            s,
            T=T or m.T,
            weights=m.weights,
            kind=kind,
            radius=radius or m.radius,
            n_iter=m.n_iter,
            n_contacts=m.n_contacts,
            geometry=m.geometry,
            tr_scale_q=m.tr_scale_q,
            max_command=m.max_command if max_command is None else max_command,
            u_bounds=bounds,
        )

    def done(self, goal: np.ndarray):
        from dexray.planners.ctr.stabilise import object_errors

        def check(q: np.ndarray) -> bool:
            p, r = object_errors(self.system, q, goal)
            return p < self.mpc.stop_pos and r < self.mpc.stop_rot

        return check


def make_setup(name: str) -> SystemSetup:
    from dexray.assets import ctr_systems as cs

    if name == "planar_pushing":
        s = cs.planar_pushing(CqdcParams(h=0.1, kappa=3000.0))
        mpc = MpcSettings(
            T=10,
            radius=0.02,
            weights=SocpWeights(q=[10.0, 10.0, 1.0, 0.0, 0.0], terminal=10.0, du=0.1),
            max_command=0.05,
            n_steps=40,
        )
        q0 = np.array([0.0, 0.0, 0.0, -0.2, 0.0])
        walk = dict(
            steps=25,
            forward=np.array([0.012, 0.0]),
            sigma=np.array([0.0, 0.006]),
            min_disp=0.12,
            min_rot=0.15,
            max_disp=0.3,
            max_rot=0.6,
        )
        return SystemSetup(name, s, q0, mpc, walk)
    if name == "iiwa_bimanual":
        s = cs.iiwa_bimanual(CqdcParams(h=0.05, kappa=3000.0))
        mpc = MpcSettings(
            T=10,
            radius=0.2,
            weights=SocpWeights(q=[10, 10, 3, 0, 0, 0, 0, 0, 0], terminal=10.0, du=0.01),
            n_contacts=16,
            max_command=0.2,
            n_steps=40,
        )
        walk = dict(
            steps=20,
            forward=np.zeros(6),
            sigma=np.full(6, 0.02),
            squeeze=True,
            min_disp=0.04,
            min_rot=0.3,
            max_disp=0.12,
            max_rot=0.8,
        )
        return SystemSetup(name, s, cs.BIMANUAL_Q0.copy(), mpc, walk)
    if name == "allegro_hand":
        s = cs.allegro_hand(CqdcParams(h=0.1, kappa=1000.0))
        wq = np.zeros(s.nv)
        wq[s.idx_o[:3]], wq[s.idx_o[3:]] = 100.0, 10.0
        sq = np.ones(s.nv)
        sq[s.idx_o[:3]] = 10.0
        mpc = MpcSettings(
            T=5,
            radius=0.1,
            weights=SocpWeights(q=wq, terminal=10.0, du=0.1),
            tr_scale_q=sq,
            # |u − q_a| ≤ 0.1 rad: with 0.3 the plans reached the same goals on the CQDC step but pushed
            # the cube off on the second-order plant (roadmap edges run from fresh starts, within
            # 10 mm / 30 mrad: 3 of 6 at 0.3, 8 of 12 at 0.1, 3 of 12 at 0.05)
            max_command=0.1,
            joint_limits=True,
            n_steps=30,
            stop_pos=2e-3,
            stop_rot=1e-2,
        )
        walk = dict(
            steps=15,
            forward=np.zeros(16),
            sigma=np.full(16, 0.04),
            squeeze=False,
            min_disp=0.008,
            min_rot=0.15,
            max_disp=0.02,
            max_rot=0.4,
        )
        return SystemSetup(name, s, cs.allegro_q0(s), mpc, walk)
    raise ValueError(f"unknown CTR system {name!r}; known: {', '.join(SYSTEMS)}")


def initial_commands(setup: SystemSetup, q: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The warm start of an episode: hold, then the contact heuristic (and for a pusher out of every
    margin, the straight-line pushing guess)."""
    from dexray.planners.ctr.stabilise import contact_heuristic
    from dexray.planners.ctr.trajopt import pushing_initial_guess

    s = setup.system
    U = np.tile(s.q_a(q), (setup.mpc.T, 1))
    if s.contacts(q).n == 0 and setup.name == "planar_pushing":
        from dexray.assets.ctr_systems import PUSH_BOX_HALF, PUSH_SPHERE_R

        return pushing_initial_guess(s, PUSH_BOX_HALF, PUSH_SPHERE_R)(q, goal, setup.mpc.T)
    return contact_heuristic(s)(q, goal, U)


def sample_goals(setup: SystemSetup, n: int, seed: int = 0, max_tries: int | None = None) -> np.ndarray:
    """n locally reachable, hard goals (full configurations; only the object part is a target)."""
    s, w = setup.system, setup.goal_walk
    rng = np.random.default_rng(seed)
    goals, tries = [], 0
    max_tries = max_tries or 20 * n
    from dexray.planners.ctr.stabilise import object_errors

    jid = s.model.dof_jntid[s.idx_a]
    limited = s.model.jnt_limited[jid].astype(bool)
    lo, hi = s.model.jnt_range[jid, 0], s.model.jnt_range[jid, 1]
    while len(goals) < n and tries < max_tries:
        tries += 1
        q = setup.q0.copy()
        u = s.q_a(q).copy()
        if w.get("squeeze"):
            u = initial_commands(setup, q, q)[0]
        drift = rng.normal(0.0, 1.0, s.nu) * w["sigma"]
        try:
            for _ in range(w["steps"]):
                u = u + w["forward"] + drift + rng.normal(0.0, 0.5, s.nu) * w["sigma"]
                u = np.where(limited, np.clip(u, lo, hi), u)
                q = s.exact_step(q, u).q_next
        except RuntimeError:
            continue
        p, r = object_errors(s, q, setup.q0)
        if s.name.startswith("allegro") and not _cube_on_palm(s, q):
            continue
        if p > w["max_disp"] or r > w["max_rot"]:  # beyond a local move (the object got away)
            continue
        if p >= w["min_disp"] or r >= w["min_rot"]:
            goal = setup.q0.copy()
            goal[_object_qpos(s)] = q[_object_qpos(s)]
            goals.append(goal)
    if len(goals) < n:
        raise RuntimeError(f"{setup.name}: only {len(goals)} hard goals in {tries} random walks")
    return np.array(goals)


def _object_qpos(s: CqdcSystem) -> np.ndarray:
    return np.array([i for i in range(s.nq) if i not in set(s.qadr_a)], dtype=int)


def _cube_on_palm(s: CqdcSystem, q: np.ndarray) -> bool:
    from dexray.assets.ctr_systems import CUBE_HALF

    a = _object_qpos(s)
    return abs(q[a[2]] - CUBE_HALF) < 0.01 and np.hypot(q[a[0]], q[a[1]]) < 0.03
