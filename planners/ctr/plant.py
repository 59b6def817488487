"""The second-order MuJoCo plant: a CQDC system's model simulated with inertia, velocity and soft contact.

The CTR planner assumes quasi-dynamic physics (the object's velocity is forgotten every step, the
robot is a spring to its command). The paper runs its plans on Drake's second-order simulation
(Section 6); here the same MJCF runs in MuJoCo's own dynamics instead:

* the robot joints follow the position command through a PD stiffness controller with the planner's
  Kp and a damping ratio ``zeta`` (critical by default), with the robot's gravity and Coriolis bias
  compensated (``qfrc_bias`` fed forward, as the CQDC model assumes). The quasi-dynamic model's
  robot has no inertia (free, it reaches its command within one step h); the plant's robot gets the
  inertia that gives each joint loop the natural frequency ω = ``bandwidth_steps``/h, by default the
  fastest loop the physics step integrates stably (ω·dt = 0.25): the robot links' masses are scaled
  down where they are heavier than that and joint armature (reflected motor inertia) makes up the
  rest. The Allegro's real finger links are far lighter (ω in the thousands of rad/s at Kp = 100),
  so there the armature only slows the loop to what dt can integrate; the arms' link masses are the
  builders' placeholders, which the planner never sees. Lag relative to the model stays (ω·h = 5 at
  the arms, 12.5 at the hand);
* contacts act only at penetration: the plant's copy of the model has its pair margins set to zero
  (MuJoCo 4.0.1 puts a pair contact's reference at its margin whatever its ``gap``, so a margin
  would push at a distance), so the smoothed planner's force-at-a-distance is absent from the plant;
* planar systems have no support surface in the model (gravity is normal to the plane), so the
  object's planar dofs get viscous damping with time constant ``object_time_constant`` (M_o/b,
  default 0.1 s: the object coasts for a couple of planner steps once let go, which the
  quasi-dynamic model, forgetting velocity every step, does not predict); ``table_friction`` can add
  the Coulomb friction of a table (MuJoCo dof friction loss: μ·m·g on the slides, times the radius
  of gyration on the hinge). The Allegro cube rests on the palm under gravity, with the palm's
  friction, and gets neither;
* one planner step h spans round(h / dt) physics steps; the command is ramped linearly from the
  previous command over the step (a step change would kick the stiff joints).

The plant keeps its velocities between steps: that memory is what the quasi-dynamic planner does
not model.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from dexray.planners.ctr.cqdc import CqdcSystem, _full_mass_matrix


@dataclass
class PlantParams:
    dt: float = 0.005  # physics step (s)
    zeta: float = 1.0  # damping ratio of each robot joint's PD loop
    bandwidth_steps: float | None = None  # robot joint loop natural frequency × h; None: 0.25·h/dt
    object_time_constant: float | None = 0.1  # planar objects: M_o / viscous damping (s); None: no damping
    table_friction: float = 0.0  # planar objects: Coulomb friction coefficient with the (implicit) table
    ramp: bool = True  # interpolate the command over a planner step
    elliptic: bool = True  # elliptic friction cones with impratio 10: MuJoCo's recommended setting for
    # manipulation; with its default (pyramidal, impratio 1) friction creeps: Allegro cube, 11.25° yaw
    # edges from synthesised contact configurations, 5 of 6 within 10 mm / 30 mrad vs 4 of 6


def default_plant_params(system: CqdcSystem) -> PlantParams:
    """Per-system defaults: physics steps well inside the stiff loops' stability limit (ω·dt ≲ 0.3)."""
    if system.name == "planar_pushing":
        return PlantParams(dt=0.005)
    if system.name == "iiwa_bimanual":
        return PlantParams(dt=0.0025)
    if system.name.startswith("allegro"):
        return PlantParams(dt=0.002, object_time_constant=None)
    return PlantParams()


class MujocoPlant:
    """Steps a CQDC system's MuJoCo model second-order; ``step(u)`` covers one planner step h."""

    def __init__(self, system: CqdcSystem, params: PlantParams | None = None):
        self.system = system
        self.params = params or default_plant_params(system)
        p = self.params
        m = self.model = copy.deepcopy(system.model)
        m.opt.timestep = p.dt
        m.opt.integrator = int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
        m.pair_margin[:] = 0.0  # force only at penetration
        m.pair_gap[:] = 0.0
        # stiff contacts (time constant two physics steps): MuJoCo's default solref lets the stiff
        # robot sink ~1 cm into the object, a penetration the planner would read as a contact to
        # escape from
        m.pair_solref[:] = (2 * p.dt, 1.0)
        m.pair_solimp[:] = (0.95, 0.99, 0.001, 0.5, 2.0)
        if p.elliptic:
            m.opt.cone = int(mujoco.mjtCone.mjCONE_ELLIPTIC)
            m.opt.impratio = 10.0
        a, o = system.idx_a, system.idx_o
        self.data = mujoco.MjData(m)
        mujoco.mj_forward(m, self.data)
        inertia = np.diag(_full_mass_matrix(m, self.data))[a]
        omega = 0.25 / p.dt if p.bandwidth_steps is None else p.bandwidth_steps / system.params.h
        target = system.kp / omega**2  # the joint inertia that gives that bandwidth
        scale = min(1.0, float(np.min(target / inertia)))
        robot_bodies = np.unique(m.dof_bodyid[a])
        sub = np.zeros(m.nbody, bool)  # every body moved by a robot joint (its subtree)
        for b in range(1, m.nbody):
            sub[b] = b in robot_bodies or sub[m.body_parentid[b]]
        sub &= ~np.isin(np.arange(m.nbody), m.dof_bodyid[o])
        m.body_mass[sub] *= scale
        m.body_inertia[sub] *= scale
        m.dof_armature[a] += np.maximum(0.0, target - scale * inertia)
        mujoco.mj_setConst(m, self.data)  # MuJoCo 4 derives the mass matrix's constants at compile time
        mujoco.mj_forward(m, self.data)
        inertia = np.diag(_full_mass_matrix(m, self.data))[a]
        m.dof_damping[a] = 2.0 * p.zeta * np.sqrt(system.kp * inertia)  # implicit in implicitfast
        if system.planar_axis is not None and len(o):
            if p.object_time_constant:
                m.dof_damping[o] = np.diag(_full_mass_matrix(m, self.data))[o] / p.object_time_constant
            if p.table_friction:
                # μ·m·g on the slides; on the hinge μ·m·g times the radius of gyration √(I/m)
                Mo = np.diag(_full_mass_matrix(m, self.data))[o]
                mass = Mo[m.jnt_type[m.dof_jntid[o]] == mujoco.mjtJoint.mjJNT_SLIDE].max()
                arm = np.where(
                    m.jnt_type[m.dof_jntid[o]] == mujoco.mjtJoint.mjJNT_SLIDE, 1.0, np.sqrt(Mo / mass)
                )
                m.dof_frictionloss[o] = p.table_friction * mass * 9.81 * arm
        self.n_sub = max(1, int(round(system.params.h / p.dt)))
        self.omega_dt = float(np.max(np.sqrt(system.kp / inertia)) * p.dt)
        self.u_prev = system.q_a(self.data.qpos)
        self.time = 0.0

    def reset(self, q: np.ndarray, qvel: np.ndarray | None = None, u: np.ndarray | None = None) -> None:
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = 0.0 if qvel is None else qvel
        d.qacc_warmstart[:] = 0.0
        d.time = 0.0
        self.time = 0.0
        mujoco.mj_forward(self.model, d)
        self.u_prev = self.system.q_a(q) if u is None else np.array(u, float)

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos.copy()

    @property
    def qvel(self) -> np.ndarray:
        return self.data.qvel.copy()

    def step(self, u: np.ndarray) -> np.ndarray:
        """Apply the command u for one planner step h; returns the measured configuration."""
        m, d, s = self.model, self.data, self.system
        u = np.asarray(u, float)
        a, qa = s.idx_a, s.qadr_a
        for k in range(1, self.n_sub + 1):
            cmd = self.u_prev + (u - self.u_prev) * (k / self.n_sub) if self.params.ramp else u
            mujoco.mj_step1(m, d)
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[a] = s.kp * (cmd - d.qpos[qa]) + d.qfrc_bias[a]
            mujoco.mj_step2(m, d)
        self.u_prev = u.copy()
        self.time += self.n_sub * m.opt.timestep
        return self.q

    def penetration(self) -> float:
        """Deepest penetration among the active contacts (m, ≥ 0)."""
        d = self.data
        if d.ncon == 0:
            return 0.0
        return float(max(0.0, -min(d.contact[i].dist for i in range(d.ncon))))


class CqdcPlant:
    """The exact (unsmoothed) CQDC step as a plant with the MujocoPlant interface: the quasi-dynamic
    world the paper's Section 5 evaluates the local MPC in."""

    def __init__(self, system: CqdcSystem):
        self.system = system
        self._q = np.zeros(system.nq)
        self._pen = 0.0

    def reset(self, q: np.ndarray, qvel: np.ndarray | None = None, u: np.ndarray | None = None) -> None:
        self._q = np.array(q, float)
        self._pen = 0.0

    @property
    def q(self) -> np.ndarray:
        return self._q.copy()

    def step(self, u: np.ndarray) -> np.ndarray:
        st = self.system.exact_step(self._q, u)
        self._q = st.q_next
        self._pen = float(max(0.0, -self.system.contacts(self._q).phi.min(initial=0.0)))
        return self.q

    def penetration(self) -> float:
        return self._pen
