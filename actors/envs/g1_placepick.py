"""`dexray/G1PlacePick-v0`: VIRAL's teacher task, the G1 shuttling objects between two tables.

The policy commands the whole-body controller (`actors.wbc`, the default `AssistedWBC` unless another
`WholeBodyController` is passed), never motors. Each policy step (`policy_dt`, 0.1 s) accumulates the
action into the WBC command (delta mode) or sets it (absolute mode), then runs the controller for
`policy_dt / control_dt` periods. The step is made of public pieces, for a caller that takes commands
between WBC periods (the G1 rig's plant): `apply_action`, `tick` (one period), `update_task` (after
`n_control` ticks: stages, failure, reward, the episode's end) and `observe`. The loop, stages, spots and
failure conditions are in `g1_task`; the reward in `g1_reward`; the observation and action layout in
`g1_obs` (stable: the student depends on it).

Resets: with `rsi_path` a demonstration snapshot (`g1_rsi`) is restored with probability `rsi_fraction`
(1 = every reset, VIRAL's RSI); otherwise a fresh start: both table heights drawn from U(0.68, 0.81) m,
three circulating objects drawn from `objects` (two on table a, one on table b), the tray under table
b's left spot, the robot near the origin facing table a with an empty hand.

Episodes end on failure (terminated), after `max_cycles` counted cycles or `max_seconds` (truncated).
``info["metrics"]`` at the end: cycles, cycles_attempted, cycle_success (completed/attempted),
consecutive_cycles (completed before the first failure: one episode stops at its first failure),
cycle_time_s (mean over completed cycles, NaN when none), failed, failure code (`FAILURES` index + 1,
0 = none), stage reached, and the assist diagnostics of the default WBC.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from dexray.actors.envs import g1_obs as L
from dexray.actors.envs.g1_reward import RewardConfig, StageMeasure, step_reward
from dexray.actors.envs.g1_task import (
    GRASP,
    N_STAGES,
    PLACE,
    PREPLACE,
    TURN,
    WALK,
    StageThresholds,
    TaskGeometry,
    TaskLayout,
    TaskState,
    stage_one_hot,
    wrap,
)
from dexray.actors.wbc.assisted import AssistedWBC, default_command
from dexray.actors.wbc.command import bounds
from dexray.actors.wbc.protocol import WholeBodyController, substeps
from dexray.assets.g1.layout import JOINT_NAMES, default_vector
from dexray.assets.g1.objects import (
    OBJECT_INSTANCES,
    OBJECT_NAMES,
    PRIMARY_COPIES,
    PRIMARY_OBJECT,
    object_spec,
)
from dexray.assets.g1.scene import TABLE_HEIGHT_RANGE, SceneConfig, build_scene, reset_scene, set_table_height
from dexray.cluster.errors import UserError

ENV_ID = "dexray/G1PlacePick-v0"
TASK_VERSION = "g1-placepick-task-v1"
# objects that stand upright with a graspable side at least 4 cm above the surface
DEFAULT_OBJECTS = ("cylinder", "can", "bottle", "box", "tall_prism", "spray_can", "hex_prism", "spool")
FAILURES = ("fell", "dropped", "knocked", "timeout")
HAND_GROUPS = ("palm", "thumb", "index", "middle")


@dataclass(frozen=True)
class G1PlacePickConfig:
    """Options of the env (pass as keyword arguments to `gym.make`)."""

    scene_seed: int = 0
    objects: tuple[str, ...] = DEFAULT_OBJECTS
    action_mode: str = "delta"  # "delta" (VIRAL) or "absolute" (the ablation)
    obs_mode: str = "teacher"  # "teacher": flat Box (proprio ‖ privileged); "dict": the two keys apart
    policy_dt: float = 0.1
    max_cycles: int = 3
    max_seconds: float = 90.0
    rsi_path: str | None = None
    rsi_fraction: float = 1.0
    hand_dynamics: str | None = None  # a `dexray g1 sysid` fit (hand_dynamics.json) the fingers get, or "rig"
    table_height_range: tuple[float, float] = TABLE_HEIGHT_RANGE
    start_noise: tuple[float, float, float] = (0.1, 0.1, 0.15)  # x, y (m), yaw (rad) at a fresh start
    object_yaw_noise: float = 0.3  # rad
    geometry: TaskGeometry = field(default_factory=TaskGeometry)
    thresholds: StageThresholds = field(default_factory=StageThresholds)
    reward: RewardConfig = field(default_factory=RewardConfig)

    @classmethod
    def from_kwargs(cls, **kw) -> G1PlacePickConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kw) - known)
        if unknown:
            raise UserError(f"unknown {ENV_ID} option(s) {unknown}; known: {sorted(known)}")
        for key, typ in (
            ("geometry", TaskGeometry),
            ("thresholds", StageThresholds),
            ("reward", RewardConfig),
        ):
            if isinstance(kw.get(key), dict):
                kw[key] = typ(**kw[key])
        if "objects" in kw:
            kw["objects"] = tuple(kw["objects"])
        cfg = cls(**kw)
        cfg.validate()
        return cfg

    def validate(self) -> None:
        if self.action_mode not in ("delta", "absolute"):
            raise UserError(f"action_mode must be 'delta' or 'absolute', not {self.action_mode!r}")
        if self.obs_mode not in ("teacher", "dict"):
            raise UserError(f"obs_mode must be 'teacher' or 'dict', not {self.obs_mode!r}")
        bad = sorted(set(self.objects) - set(OBJECT_INSTANCES))
        if bad:
            raise UserError(f"unknown G1 object(s) {bad}; known: {', '.join(OBJECT_INSTANCES)}")
        if len(set(self.objects)) < 3:
            raise UserError(
                f"the place-pick loop circulates 3 objects; objects names {len(set(self.objects))}"
            )
        lo, hi = self.table_height_range
        if not TABLE_HEIGHT_RANGE[0] - 1e-9 <= lo <= hi <= TABLE_HEIGHT_RANGE[1] + 1e-9:
            raise UserError(
                f"table_height_range must lie in {TABLE_HEIGHT_RANGE}, not {self.table_height_range}"
            )


@dataclass(frozen=True)
class TaskUpdate:
    """What `G1PlacePickEnv.update_task` found at the end of one policy step."""

    reward: float
    parts: dict[str, float]  # the reward's terms (g1_reward.step_reward)
    stage_before: int
    advanced: int  # stage transitions this step (0 or 1)
    cycle_done: bool  # a counted cycle completed
    failure: int  # 0, or 1 + the index in FAILURES
    terminated: bool  # failed
    truncated: bool  # max_cycles counted cycles or max_seconds reached


def _rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _yaw_of_mat(m: np.ndarray) -> float:
    return math.atan2(m[1, 0], m[0, 0])


class G1PlacePickEnv(gym.Env):
    """The teacher env (see the module docstring; layouts in `g1_obs`)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self, render_mode: str | None = None, controller: WholeBodyController | None = None, **kwargs
    ):
        self.cfg = G1PlacePickConfig.from_kwargs(**kwargs)
        self.render_mode = render_mode
        copies = tuple(n for n in PRIMARY_COPIES if n in self.cfg.objects)
        self.scene_cfg = SceneConfig(seed=self.cfg.scene_seed, objects=OBJECT_NAMES + copies)
        self.scene = build_scene(self.scene_cfg)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        if self.cfg.hand_dynamics:
            from dexray.assets.g1.hand_dynamics import apply, resolve

            apply(self.model, resolve(self.cfg.hand_dynamics), self.data)
        self.wbc = controller or AssistedWBC()
        self.n_sub = substeps(self.wbc, self.model)
        self.n_control = round(self.cfg.policy_dt / self.wbc.control_dt)
        if self.n_control < 1 or abs(self.n_control * self.wbc.control_dt - self.cfg.policy_dt) > 1e-9:
            raise UserError(
                f"policy_dt {self.cfg.policy_dt} is not a multiple of control_dt {self.wbc.control_dt}"
            )
        self._lo, self._hi = (b.copy() for b in bounds())
        self._index_model()
        self.action_space = gym.spaces.Box(-1.0, 1.0, (L.ACTION_DIM,), dtype=np.float32)
        box = lambda n: gym.spaces.Box(-L.OBS_CLIP, L.OBS_CLIP, (n,), dtype=np.float32)  # noqa: E731
        if self.cfg.obs_mode == "teacher":
            self.observation_space = box(L.TEACHER_DIM)
        else:
            self.observation_space = gym.spaces.Dict(
                {"proprio": box(L.PROPRIO_DIM), "privileged": box(L.PRIVILEGED_DIM)}
            )
        self.demos = None
        if self.cfg.rsi_path:
            from dexray.actors.envs.g1_rsi import DemoSet

            self.demos = DemoSet.load(self.cfg.rsi_path, self)
        self._renderer = None
        self.control_hook = None  # called with the period index after each WBC period (the camera's clock)
        self.periods = 0
        self.task = TaskState()
        self.layout = TaskLayout(
            self.cfg.geometry, self.scene.layout.table_front_x, self.scene.layout.table_heights
        )
        self.slots: tuple[str, str, str] = tuple(self.cfg.objects[:3])  # type: ignore[assignment]

    # -- model indexing ---------------------------------------------------------------------------
    def _index_model(self) -> None:
        m, jm = self.model, self.scene.jmap
        self.palm_sites = tuple(m.site(f"{s}_hand_palm").id for s in ("left", "right"))
        self.geom_group = np.full(m.ngeom, -1, dtype=np.int64)
        for g in range(m.ngeom):
            name = m.geom(g).name
            for h, side in enumerate(("left", "right")):
                if name.startswith(f"{side}_hand_"):
                    part = name[len(f"{side}_hand_") :].split("_")[0]
                    self.geom_group[g] = 4 * h + HAND_GROUPS.index(part)
        self.robot_geom = np.zeros(m.ngeom, dtype=bool)
        robot_bodies = set()
        stack = [jm.pelvis_body]
        while stack:
            b = stack.pop()
            robot_bodies.add(b)
            stack.extend(int(c) for c in np.flatnonzero(m.body_parentid == b) if c != b)
        self.robot_geom[np.isin(m.geom_bodyid, list(robot_bodies))] = True
        self.object_qadr = {n: self.scene.object_qpos_adr(n) for n in self.scene.object_bodies}
        self.object_dadr = {
            n: int(m.jnt_dofadr[m.body_jntadr[b]]) for n, b in self.scene.object_bodies.items()
        }
        tray = self.scene.tray_body
        self.tray_qadr = int(m.jnt_qposadr[m.body_jntadr[tray]])
        self.tray_dadr = int(m.jnt_dofadr[m.body_jntadr[tray]])
        self.default_q = default_vector(JOINT_NAMES)
        self.mocap_ids = [int(m.body_mocapid[b]) for b in range(m.nbody) if m.body_mocapid[b] >= 0]

    # -- reset ------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        rng = self.np_random
        use_rsi = self.demos is not None and not options.get("fresh", False)
        self.restored_action = None
        if use_rsi and rng.random() < self.cfg.rsi_fraction:
            index = options.get("snapshot")
            self.demos.restore(self, int(rng.integers(len(self.demos))) if index is None else int(index))
        else:
            self._fresh_start(rng, options)
        self.prev_action = np.zeros(L.ACTION_DIM) if self.restored_action is None else self.restored_action
        self._episode_start()
        return self.observe(), {}

    def _fresh_start(self, rng: np.random.Generator, options: dict) -> None:
        cfg = self.cfg
        heights = options.get("table_heights")
        if heights is None:
            heights = rng.uniform(*cfg.table_height_range, size=2)
        objects = options.get("objects")
        if objects is None:
            objects = tuple(rng.choice(np.array(cfg.objects), size=3, replace=False))
        self.slots = tuple(str(o) for o in objects)  # type: ignore[assignment]
        self._set_tables(heights)
        reset_scene(self.scene, self.data)
        d, jm = self.data, self.scene.jmap
        base = jm.base_qpos_adr
        nx, ny, nyaw = cfg.start_noise
        start = options.get("robot_pose")
        if start is None:
            start = (rng.uniform(-nx, nx), rng.uniform(-ny, ny), rng.uniform(-nyaw, nyaw))
        d.qpos[base : base + 2] = start[:2]
        d.qpos[base + 3 : base + 7] = [math.cos(start[2] / 2), 0.0, 0.0, math.sin(start[2] / 2)]
        for mid in self.mocap_ids:
            d.mocap_pos[mid] = d.qpos[base : base + 3]
            d.mocap_quat[mid] = d.qpos[base + 3 : base + 7]
        # scenery objects follow their table's height; circulating ones go to the spots
        lay = self.scene.layout
        for name, (x, y, z, yaw) in lay.object_poses.items():
            t = 0 if x > 0 else 1
            self._put_object(name, (x, y, z - lay.table_heights[t] + self.layout.heights[t]), yaw)
        if PRIMARY_OBJECT not in self.slots:  # it stands in front of table a: move it to table b's free slot
            o = object_spec(PRIMARY_OBJECT)
            x = lay.table_front_x[1] - (self.scene_cfg.table_depth - 0.12)
            self._put_object(PRIMARY_OBJECT, (x, 0.45, self.layout.heights[1] + o.base_height), 0.0)
        tray_pos, tray_yaw = self.layout.tray_pose()
        d.qpos[self.tray_qadr : self.tray_qadr + 3] = tray_pos
        d.qpos[self.tray_qadr + 3 : self.tray_qadr + 7] = [
            math.cos(tray_yaw / 2),
            0,
            0,
            math.sin(tray_yaw / 2),
        ]
        b_spot = int(options.get("b_spot", rng.integers(2)))
        placement = ((0, 1), (0, 0), (1, b_spot))  # slot → (table, spot); slot 0 is picked first
        occupant = np.full((2, 2), -1)
        for slot, (t, s) in enumerate(placement):
            spec = object_spec(self.slots[slot])
            pos = self.layout.spot_world(t, s, spec.base_height)
            yaw = self.layout.table_yaw(t) + rng.uniform(-1, 1) * cfg.object_yaw_noise
            self._put_object(self.slots[slot], pos, yaw)
            occupant[t, s] = slot
        d.qvel[:] = 0.0
        mujoco.mj_forward(self.model, d)
        self.wbc.reset(self.model, d)
        self.command = default_command().to_vector()
        self.task = TaskState(
            stage=WALK, table=0, place_spot=-1, grasp_spot=1, occupant=occupant, bootstrap=True
        )
        for _ in range(5):  # let the objects settle on the tables
            self.tick()
        self.task.stage_time = self.task.cycle_time = 0.0

    def _set_tables(self, heights) -> None:
        for i, h in enumerate(heights):
            set_table_height(self.scene, i, float(h))
        self.layout = TaskLayout(self.cfg.geometry, self.scene.layout.table_front_x, tuple(heights))

    def _put_object(self, name: str, pos, yaw: float) -> None:
        a = self.object_qadr[name]
        self.data.qpos[a : a + 3] = pos
        self.data.qpos[a + 3 : a + 7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        dof = self.object_dadr[name]
        self.data.qvel[dof : dof + 6] = 0.0

    def _episode_start(self) -> None:
        self.slot_bodies = [self.scene.object_bodies[n] for n in self.slots]
        self.slot_dadr = [self.object_dadr[n] for n in self.slots]
        self.slot_base = np.array([object_spec(n).base_height for n in self.slots])
        self.slot_sphere = [object_spec(n).parts[0].gtype == mujoco.mjtGeom.mjGEOM_SPHERE for n in self.slots]
        self.elapsed = 0.0
        self.periods = 0  # WBC periods since the last `update_task`
        self.cycles = 0
        self.cycle_times: list[float] = []
        self.max_stage = self.task.stage
        self.failure = 0
        self._contacts()

    # -- step -------------------------------------------------------------------------------------
    # `step` is `apply_action`, `n_control` × `tick`, `update_task` and `observe`; a caller that runs the
    # WBC period by period (the G1 rig's plant, which takes commands between periods) uses the same four.
    def step(self, action):
        self.apply_action(action)
        for _ in range(self.n_control):
            self.tick()
        u = self.update_task()
        info: dict[str, Any] = {}
        if u.terminated or u.truncated:
            info["metrics"] = self.episode_metrics()
        return self.observe(), u.reward, u.terminated, u.truncated, info

    def apply_action(self, action) -> np.ndarray:
        """Turn one policy action into the WBC command (delta: accumulated; absolute: set), within the
        command bounds; returns the action as used (finite, clipped to [-1, 1]; it is `prev_action`)."""
        a = np.clip(np.nan_to_num(np.asarray(action, dtype=np.float64).reshape(L.ACTION_DIM)), -1.0, 1.0)
        idx = L.ACTION_COMMAND_INDEX
        if self.cfg.action_mode == "delta":
            self.command[idx] += L.ACTION_SCALE * a
        else:
            self.command[idx] = self._lo[idx] + (a + 1.0) * 0.5 * (self._hi[idx] - self._lo[idx])
        np.clip(self.command, self._lo, self._hi, out=self.command)
        self.prev_action = a
        return a

    def tick(self) -> None:
        """One WBC period (``control_dt``) under the current command; `control_hook` gets the period's
        index since the last `update_task` (0 … n_control − 1 within a policy step)."""
        from dexray.actors.wbc.command import WBCCommand

        m, d = self.model, self.data
        d.ctrl[:] = self.wbc(WBCCommand.from_vector(self.command), m, d)
        mujoco.mj_step(m, d, nstep=self.n_sub)
        if self.control_hook is not None:
            self.control_hook(self.periods)
        self.periods += 1

    def update_task(self) -> TaskUpdate:
        """The task's bookkeeping of one policy step, after its `n_control` ticks: clocks, contacts, at most
        one stage transition, the failure check, the reward (of `prev_action`) and the episode's end."""
        if self.periods != self.n_control:
            raise RuntimeError(
                f"update_task after {self.periods} WBC periods; a policy step is {self.n_control}"
            )
        self.periods = 0
        dt = self.cfg.policy_dt
        self.elapsed += dt
        self.task.stage_time += dt
        self.task.cycle_time += dt
        self._contacts()
        stage_before = self.task.stage
        advanced, cycle_done = self._advance()
        failure = self._failure()
        measure = self._measure()
        reward, parts = step_reward(
            stage_before,
            measure,
            self.cfg.reward,
            advanced,
            cycle_done,
            failure > 0,
            self.prev_action,
        )
        terminated = failure > 0
        truncated = not terminated and (
            self.cycles >= self.cfg.max_cycles or self.elapsed >= self.cfg.max_seconds - 1e-9
        )
        self.failure = failure
        return TaskUpdate(reward, parts, stage_before, advanced, cycle_done, failure, terminated, truncated)

    def episode_metrics(self) -> dict[str, float]:
        # a cycle in progress at truncation was not attempted to its end; a failed one was
        attempted = self.cycles + int(self.failure > 0 and not self.task.bootstrap)
        diag = getattr(self.wbc, "diagnostics", {}) or {}
        return {
            "cycles": float(self.cycles),
            "cycles_attempted": float(attempted),
            "cycle_success": float(self.cycles / attempted) if attempted else math.nan,
            "consecutive_cycles": float(self.cycles),
            "cycle_time_s": float(np.mean(self.cycle_times)) if self.cycle_times else math.nan,
            "failed": float(self.failure > 0),
            "bootstrap_failed": float(self.failure > 0 and self.task.bootstrap),
            "failure": float(self.failure),
            "stage_reached": float(self.max_stage),
            "seconds": float(self.elapsed),
            "assist_force_mean": float(diag.get("assist_force_mean", math.nan)),
            "assist_weight_fraction": float(diag.get("assist_weight_fraction", math.nan)),
        }

    # -- measurements -----------------------------------------------------------------------------
    def _contacts(self) -> None:
        """Normal forces per hand group, and of the right hand on each circulating object."""
        m, d = self.model, self.data
        self.group_force = np.zeros(8)
        self.right_on_slot = np.zeros(3)
        self.right_groups_on_slot = np.zeros((3, 4), dtype=bool)
        n = d.ncon
        if n == 0:
            return
        geom = d.contact.geom[:n]
        grp = self.geom_group[geom]
        hand = (grp >= 0).any(axis=1)
        if not hand.any():
            return
        slot_of_body = {b: k for k, b in enumerate(self.slot_bodies)}
        f6 = np.zeros(6)
        for i in np.flatnonzero(hand):
            g1, g2 = geom[i]
            side = 0 if grp[i, 0] >= 0 else 1
            other = geom[i, 1 - side]
            if self.robot_geom[other]:
                continue
            mujoco.mj_contactForce(m, d, int(i), f6)
            fn = abs(f6[0])
            group = grp[i, side]
            self.group_force[group] += fn
            slot = slot_of_body.get(int(m.geom_bodyid[other]))
            if slot is not None and group >= 4:
                self.right_on_slot[slot] += fn
                self.right_groups_on_slot[slot, group - 4] = True

    def pelvis_pose(self) -> tuple[np.ndarray, float]:
        p = self.scene.jmap.pelvis_body
        return self.data.xpos[p].copy(), _yaw_of_mat(self.data.xmat[p].reshape(3, 3))

    def object_pos(self, slot: int) -> np.ndarray:
        return self.data.xpos[self.slot_bodies[slot]].copy()

    def palm(self, side: int = 1) -> np.ndarray:
        return self.data.site_xpos[self.palm_sites[side]].copy()

    def is_held(self, slot: int) -> bool:
        """In the right hand: near the palm, touched by at least two hand parts, off the table."""
        near = np.linalg.norm(self.object_pos(slot) - self.palm()) < self.cfg.thresholds.held_distance
        return bool(near and self.right_groups_on_slot[slot].sum() >= 2)

    def targets(self) -> dict[str, np.ndarray | float | None]:
        """World-frame targets of the current stage (what the privileged observation reports)."""
        t, lay, g = self.task, self.layout, self.cfg.geometry
        out: dict[str, Any] = {"place": None, "preplace": None, "lift": None}
        if t.held >= 0 and t.place_spot >= 0:
            out["place"] = lay.spot_world(t.table, t.place_spot, self.slot_base[t.held])
            out["preplace"] = out["place"] + np.array([0.0, 0.0, g.preplace_height])
        gobj = t.grasp_object()
        if gobj >= 0:
            rest = lay.spot_world(t.table, t.grasp_spot, self.slot_base[gobj])
            out["lift"] = rest + np.array([0.0, 0.0, g.lift_height])
        if t.stage in (WALK, PREPLACE, PLACE) and t.place_spot >= 0:
            out["stand_xy"], out["stand_yaw"] = lay.stand_pose(t.table, t.place_spot)
            out["spot_xy"] = lay.spot_world(t.table, t.place_spot)[:2]
        elif t.stage in (WALK, GRASP):
            out["stand_xy"], out["stand_yaw"] = lay.stand_pose(t.table, t.grasp_spot)
            out["spot_xy"] = lay.spot_world(t.table, t.grasp_spot)[:2]
        else:  # turn: stay where the grasp was made, face the other table
            out["stand_xy"], _ = lay.stand_pose(t.table, t.grasp_spot)
            out["stand_yaw"] = lay.table_yaw(1 - t.table)
            out["spot_xy"] = lay.spot_world(t.table, t.grasp_spot)[:2]
        out["turn_yaw"] = lay.table_yaw(1 - t.table)
        return out

    def _measure(self) -> StageMeasure:
        t = self.task
        pel, yaw = self.pelvis_pose()
        tg = self.targets()
        held = self.object_pos(t.held) if t.held >= 0 else None
        gobj = t.grasp_object()
        gpos = self.object_pos(gobj) if gobj >= 0 else None
        lift = 0.0
        if gobj >= 0:
            rest = tg["lift"][2] - self.cfg.geometry.lift_height
            lift = (gpos[2] - rest) / self.cfg.geometry.lift_height
        return StageMeasure(
            pelvis_xy=pel[:2],
            yaw=yaw,
            stand_xy=np.asarray(tg["stand_xy"]),
            stand_yaw=float(tg["stand_yaw"]),
            target_xy=np.asarray(tg["spot_xy"]),
            held_pos=held,
            preplace=tg["preplace"],
            place_target=tg["place"],
            hand_force_held=float(self.right_on_slot[t.held]) if t.held >= 0 else 0.0,
            grasp_obj=gpos,
            palm=self.palm(),
            grasp_force=float(self.right_on_slot[gobj]) if gobj >= 0 else 0.0,
            lift=lift,
            turn_yaw=float(tg["turn_yaw"]),
            holding=t.held >= 0 and self.is_held(t.held),
        )

    # -- stage machine ----------------------------------------------------------------------------
    def _advance(self) -> tuple[int, bool]:
        """At most one transition per step; returns (number of transitions, cycle completed)."""
        t, th = self.task, self.cfg.thresholds
        tg = self.targets()
        pel, yaw = self.pelvis_pose()
        done = False
        if t.stage == WALK:
            speed = float(
                np.linalg.norm(
                    self.data.qvel[self.scene.jmap.base_dof_adr : self.scene.jmap.base_dof_adr + 2]
                )
            )
            done = (
                np.linalg.norm(pel[:2] - tg["stand_xy"]) < th.stand_xy
                and abs(wrap(yaw - tg["stand_yaw"])) < th.stand_yaw
                and speed < th.stand_speed
            )
            if done:
                t.after_walk()
        elif t.stage == PREPLACE:
            if np.linalg.norm(self.object_pos(t.held) - tg["preplace"]) < th.preplace_tol:
                done = True
                t._enter(PLACE)
        elif t.stage == PLACE:
            obj = self.object_pos(t.held)
            target = tg["place"]
            dof = self.slot_dadr[t.held]
            speed = float(np.linalg.norm(self.data.qvel[dof : dof + 3]))
            done = (
                np.linalg.norm(obj[:2] - target[:2]) < th.place_xy
                and obj[2] - target[2] < th.place_z
                and speed < th.place_speed
                and self.right_on_slot[t.held] == 0.0
                and np.linalg.norm(self.palm() - obj) > th.release_clearance
            )
            if done:
                t.after_place()
        elif t.stage == GRASP:
            gobj = t.grasp_object()
            obj = self.object_pos(gobj)
            done = obj[2] >= tg["lift"][2] - th.lift_tol and self.is_held(gobj)
            if done:
                t.after_grasp()
        elif t.stage == TURN:
            done = abs(wrap(yaw - tg["turn_yaw"])) < th.turn_yaw and self.is_held(t.held)
            if done:
                duration = t.cycle_time
                counted = t.after_turn()
                if counted:
                    self.cycles += 1
                    self.cycle_times.append(duration)
                self.max_stage = N_STAGES
                return 1, counted
        if done:
            self.max_stage = max(self.max_stage, t.stage)
        return int(done), False

    def _failure(self) -> int:
        """0, or 1 + the index in `FAILURES` of why the episode fails now."""
        t, th, d = self.task, self.cfg.thresholds, self.data
        pel = self.scene.jmap.pelvis_body
        tilt = math.acos(float(np.clip(d.xmat[pel].reshape(3, 3)[2, 2], -1.0, 1.0)))
        if tilt > th.tilt_limit or d.xpos[pel, 2] < th.min_pelvis_height:
            return 1
        floor = min(self.layout.heights) - 0.15
        for k in range(3):
            if d.xpos[self.slot_bodies[k], 2] < floor:
                return 2
        held_far = t.held >= 0 and np.linalg.norm(self.object_pos(t.held) - self.palm()) > 0.15
        if held_far and t.stage in (TURN, WALK, PREPLACE):
            return 2
        for table in range(2):
            for spot in range(2):
                k = int(t.occupant[table, spot])
                if k < 0:
                    continue
                home = self.layout.spot_world(table, spot, self.slot_base[k])
                pos = self.object_pos(k)
                up = d.xmat[self.slot_bodies[k]].reshape(3, 3)[2, 2]
                moved = np.linalg.norm(pos[:2] - home[:2]) > 0.08
                tipped = not self.slot_sphere[k] and math.acos(float(np.clip(up, -1, 1))) > th.knocked_tilt
                if (moved or tipped) and not (t.stage == GRASP and k == t.grasp_object()):
                    return 3
        if t.stage_time > th.stage_seconds[t.stage] + 1e-9:
            return 4
        return 0

    # -- observation ------------------------------------------------------------------------------
    def observe(self):
        """The observation now (`obs_mode`: the flat teacher vector or the proprio/privileged dict)."""
        d, jm = self.data, self.scene.jmap
        pel, yaw = self.pelvis_pose()
        R = _rot_z(yaw)
        rot = d.xmat[jm.pelvis_body].reshape(3, 3)
        bd = jm.base_dof_adr
        rel = lambda p: R.T @ (np.asarray(p) - pel)  # noqa: E731
        t = self.task
        tg = self.targets()
        proprio = {
            "base_ang_vel": d.qvel[bd + 3 : bd + 6],
            "projected_gravity": rot.T @ np.array([0.0, 0.0, -1.0]),
            "joint_pos": d.qpos[jm.qpos_adr] - self.default_q,
            "joint_vel": d.qvel[jm.dof_adr],
            "previous_action": self.prev_action,
            "command": self.command[L.ACTION_COMMAND_INDEX] * L.COMMAND_OBS_SCALE,
        }
        objects = np.zeros((3, 12))
        roles = (t.held, t.grasp_object(), t.other_object())
        for r, k in enumerate(roles):
            if k < 0:
                continue
            b = self.slot_bodies[k]
            dof = self.slot_dadr[k]
            orel = R.T @ d.xmat[b].reshape(3, 3)
            objects[r] = np.concatenate([rel(d.xpos[b]), orel[:, 0], orel[:, 1], R.T @ d.qvel[dof : dof + 3]])
        tables = []
        for i in range(2):
            origin, tyaw = self.layout.frames[i]
            tables += [*rel(origin), math.cos(tyaw - yaw), math.sin(tyaw - yaw)]
        tray = R.T @ d.xmat[self.scene.tray_body].reshape(3, 3)
        stand_xy = R.T[:2, :2] @ (np.asarray(tg["stand_xy"]) - pel[:2])
        zeros3 = np.zeros(3)
        privileged = {
            "base_lin_vel": R.T @ d.qvel[bd : bd + 3],
            "finger_forces": self.group_force,
            "stage": stage_one_hot(t.stage),
            "stage_time": [t.stage_time],
            "holding": [float(t.held >= 0)],
            "place_target": rel(tg["place"]) if tg["place"] is not None else zeros3,
            "lift_target": rel(tg["lift"]) if tg["lift"] is not None else zeros3,
            "stand_target": [*stand_xy, math.cos(tg["stand_yaw"] - yaw), math.sin(tg["stand_yaw"] - yaw)],
            "palms": np.concatenate([rel(self.palm(0)), rel(self.palm(1))]),
            "objects": objects,
            "tables": tables,
            "tray": np.concatenate([rel(d.xpos[self.scene.tray_body]), tray[:, 0], tray[:, 1]]),
        }
        p = L.pack(proprio, L.PROPRIO_LAYOUT, L.PROPRIO_SCALE)
        q = L.pack(privileged, L.PRIVILEGED_LAYOUT, L.PRIVILEGED_SCALE)
        if self.cfg.obs_mode == "teacher":
            return np.concatenate([p, q])
        return {"proprio": p, "privileged": q}

    # -- rendering --------------------------------------------------------------------------------
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from dexray.assets.g1.render import FrameRenderer

        if self._renderer is None:
            self._renderer = FrameRenderer(self.model, 320, 240)
        return self._renderer.render(self.data, "overview")

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def G1PlacePickVecEnv(num_envs: int, autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP, **kwargs):
    """N envs in one process (a SyncVectorEnv: MuJoCo steps each env anyway; the rollout worker
    batches the policy). Each sub-env builds its own model, so per-episode table heights never clash."""
    kwargs.pop("max_episode_steps", None)
    G1PlacePickConfig.from_kwargs(**dict(kwargs))  # unknown options fail here, once
    return gym.vector.SyncVectorEnv(
        [lambda: G1PlacePickEnv(**kwargs) for _ in range(int(num_envs))], autoreset_mode=autoreset_mode
    )


__all__ = ["ENV_ID", "G1PlacePickConfig", "G1PlacePickEnv", "G1PlacePickVecEnv", "TaskUpdate", "replace"]
