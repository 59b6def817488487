"""Finger system identification of the G1 hands (VIRAL §4.1): record a grasp–release on the rig, fit the sim.

The procedure of the digest, on dexray's G1:

1. A grasp–release primitive (`primitive_targets`): finger targets held at the WBC's 50 Hz control rate,
   stepping open → light close → full power grasp → wide release with the thumb swung back → open. The
   big steps drive the finger servos into their torque limits (the motors' ratings, assumed known),
   which is what makes armature and damping observable in absolute terms; the light close stays in the
   linear range, where the stiffness-to-inertia ratio shows. Two fixtures: free air, and a fixed cylinder
   held against each palm that the fingers close on (contacts as in a grasp).
2. 'Recording on the rig' (`record_rig`): the primitive runs on the bench model with `RIG_HAND`'s finger
   dynamics and encoder noise; the joint trajectories are logged at 250 Hz with the targets in effect.
   A real robot's log in the same file format (`Record`) can be fitted instead.
3. Replay (`simulate`) of the same target sequence in the sim from the recorded initial state, and a
   bounded least-squares fit (scipy's trust-region reflective) of armature, stiffness and damping per
   finger role (`hand_dynamics.ROLES`, shared by both hands) in log-space for armature and stiffness,
   linear for damping (the nominal model has none); optionally (`friction=True`) also the dry friction.
   Finite differences are grouped by finger: thumb, index and middle parameters are perturbed together,
   as a finger's trajectory barely depends on the other fingers' parameters (only through the wrist), so
   one Jacobian costs 10 replays instead of 22 (13 instead of 29 with friction).

The bench model is the training scene's robot (`scene.build_scene`, same bodies, servos, timestep,
integrator and solver) with its floating base removed, i.e. the robot on a stand, as for a bench test.

Measured (`dexray g1 sysid`, both fixtures, 2 × 700 samples, 2-core box under load): trajectory RMSE
0.120 rad with the nominal hand → 0.0021 rad after the fit (the encoder noise is 0.002 rad), every
fitted value within 1 % of `RIG_HAND`, 216 replays, ≈ 9 s of CPU. A rig with twice the model's dry
friction, which the three-value fit cannot represent, biases it (up to 33 % off, damping most; RMSE
0.0052 rad); `--fit-friction` recovers all four values within 1 % (638 replays, ≈ 22 s of CPU).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from dexray.assets.g1.hand_dynamics import (
    FITTED,
    FITTED_WITH_FRICTION,
    ROLES,
    SIDES,
    HandDynamics,
    HandIndex,
    apply,
    nominal_hand,
)
from dexray.assets.g1.layout import HAND_JOINT_NAMES, JOINT_NAMES, default_pose, hand_closure
from dexray.cluster.errors import UserError

RECORD_FORMAT = "dexray-g1-hand-record/1"
FIXTURES = ("free", "object")
CONTROL_DT = 0.02  # the assisted WBC's control period: finger targets change at 50 Hz
SAMPLE_DT = 0.004  # log rate of the rig (every physics step of the scene)
ENCODER_NOISE = 0.002  # rad, std of the rig's joint measurement noise
OBJECT_RADIUS = 0.028  # m, the fixture cylinder (about the task cylinder's size)
FINGER_OF_ROLE = (0, 0, 0, 1, 1, 2, 2)  # thumb, middle, index: the groups of the grouped Jacobian
assert tuple(f"{s}_hand_{r}_joint" for s in SIDES for r in ROLES) == HAND_JOINT_NAMES


def finger_pose(closure: float, thumb: float, thumb_1: float | None = None) -> np.ndarray:
    """Targets of the 14 finger joints: `hand_closure` of both hands with the thumb rotation set."""
    targets = np.zeros(len(HAND_JOINT_NAMES))
    for side in SIDES:
        pose = hand_closure(side, closure)
        pose[f"{side}_hand_thumb_0_joint"] = thumb
        if thumb_1 is not None:
            pose[f"{side}_hand_thumb_1_joint"] = thumb_1 if side == "left" else -thumb_1
        for name, v in pose.items():
            targets[HAND_JOINT_NAMES.index(name)] = v
    return targets


# (seconds, closure, thumb_0, thumb_1 or None): the grasp–release primitive
PRIMITIVE = (
    (0.2, 0.0, 0.0, None),
    (0.5, 0.25, 0.3, None),  # light close: servos stay below their torque limits
    (0.8, 1.0, 0.9, None),  # power grasp, thumb rotated in: torque-limited steps
    (0.8, 0.0, -0.9, -0.6),  # wide release: the thumb swings back past open
    (0.5, 0.0, 0.0, None),
)


def primitive_targets(segments=PRIMITIVE, control_dt: float = CONTROL_DT, sample_dt: float = SAMPLE_DT):
    """[N, 14] finger targets per log sample: each segment's pose held, changed on control ticks only."""
    per_tick = round(control_dt / sample_dt)
    rows = []
    for seconds, closure, thumb, thumb_1 in segments:
        ticks = round(seconds / control_dt)
        rows += [finger_pose(closure, thumb, thumb_1)] * (ticks * per_tick)
    return np.array(rows)


@dataclass
class Record:
    """Logged trials: per trial the fixture, targets [N, 14] and measured joint angles q [N, 14].

    Sample k is taken at time k·dt; ``target[k]`` is the command in effect from sample k to k+1. The
    columns are the finger joints in `layout.HAND_JOINT_NAMES` order (radians).
    """

    dt: float
    fixtures: list[str]
    targets: list[np.ndarray]
    q: list[np.ndarray]
    source: str = "rig"

    def save(self, path: str | Path) -> Path:
        from dexray.cluster.rundir import atomic_path

        arrays: dict[str, np.ndarray] = {
            "format": np.array(RECORD_FORMAT),
            "joint_names": np.array(HAND_JOINT_NAMES),
            "dt": np.array(self.dt),
            "fixtures": np.array(self.fixtures),
            "source": np.array(self.source),
        }
        for i, (t, q) in enumerate(zip(self.targets, self.q)):
            arrays[f"target_{i}"], arrays[f"q_{i}"] = t, q
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        return Path(path)

    @classmethod
    def load(cls, path: str | Path) -> Record:
        """Read and check a record file; anything malformed is one `UserError` line."""
        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except Exception as err:  # noqa: BLE001 - any unreadable file is the user's to fix
            raise UserError(f"cannot read hand record {path}: {type(err).__name__}: {err}") from None
        bad = lambda why: UserError(f"{path} is not a valid {RECORD_FORMAT} file: {why}")  # noqa: E731
        if str(d.get("format", "")) != RECORD_FORMAT:
            raise bad(f"format is {d.get('format')!r}")
        missing = sorted({"joint_names", "dt", "fixtures"} - set(d))
        if missing:
            raise bad(f"missing {missing}")
        if tuple(d["joint_names"].tolist()) != HAND_JOINT_NAMES:
            raise bad("joint_names must be the 14 finger joints in HAND_JOINT_NAMES order")
        dt, fixtures = float(d["dt"]), [str(f) for f in np.atleast_1d(d["fixtures"])]
        if not (math.isfinite(dt) and dt > 0) or not fixtures or set(fixtures) - set(FIXTURES):
            raise bad(f"dt must be > 0 and fixtures in {FIXTURES}, got dt={dt}, fixtures={fixtures}")
        targets, q = [], []
        for i in range(len(fixtures)):
            t, qi = d.get(f"target_{i}"), d.get(f"q_{i}")
            if t is None or qi is None or t.ndim != 2 or t.shape != qi.shape or t.shape[1:] != (14,):
                raise bad(f"trial {i} needs target_{i} and q_{i} of equal shape [N, 14]")
            if len(t) < 10 or not (np.all(np.isfinite(t)) and np.all(np.isfinite(qi))):
                raise bad(f"trial {i} needs ≥ 10 finite samples")
            targets.append(t.astype(np.float64))
            q.append(qi.astype(np.float64))
        return cls(dt, fixtures, targets, q, str(d.get("source", "file")))


class Bench:
    """The training scene's robot on a stand (no floating base), with or without the palm fixtures."""

    def __init__(self, fixture: str = "free"):
        from dexray.assets.g1.scene import SceneConfig, build_scene

        if fixture not in FIXTURES:
            raise UserError(f"unknown fixture {fixture!r}; known: {FIXTURES}")
        spec = build_scene(SceneConfig(tables=False, objects=(), assist=False, sleep=False)).spec
        spec.delete(spec.joint("floating_base_joint"))
        if fixture == "object":
            self._add_fixtures(spec)
        self.fixture = fixture
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.idx = HandIndex.of(self.model)
        self.hand_qpos = self.idx.qpos.reshape(-1)
        self.hand_act = self.idx.actuator.reshape(-1)
        self.timestep = self.model.opt.timestep
        self._init_state()

    def _pose_qpos(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pose = default_pose()
        qadr = np.array([model.joint(n).qposadr[0] for n in JOINT_NAMES])
        act = np.array([model.actuator(n).id for n in JOINT_NAMES])
        return qadr, act, np.array([pose[n] for n in JOINT_NAMES])

    def _add_fixtures(self, spec: mujoco.MjSpec) -> None:
        """A static cylinder at each palm site (in the world: the robot does not collide with itself)."""
        from dexray.assets.g1.robot import WORLD_CONAFFINITY, WORLD_CONTYPE

        model = spec.compile()
        data = mujoco.MjData(model)
        qadr, _, q = self._pose_qpos(model)
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        for side in SIDES:
            site = model.site(f"{side}_hand_palm").id
            rot = data.site_xmat[site].reshape(3, 3)
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, rot.reshape(-1))  # cylinder axis = the palm frame's z (finger axes)
            g = spec.worldbody.add_geom(
                name=f"sysid_{side}_fixture",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[OBJECT_RADIUS, 0.05, 0.0],
                pos=data.site_xpos[site].tolist(),
                quat=quat.tolist(),
                rgba=[0.8, 0.5, 0.2, 1.0],
            )
            g.contype, g.conaffinity = WORLD_CONTYPE, WORLD_CONAFFINITY

    def _init_state(self) -> None:
        m, d = self.model, self.data
        qadr, act, q = self._pose_qpos(m)
        mujoco.mj_resetData(m, d)
        d.qpos[qadr] = q
        mujoco.mj_forward(m, d)
        # body servos hold the default pose with a static gravity feed-forward, as the WBC's arms do
        ff = d.qfrc_bias[[m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in act]] / m.actuator_gainprm[act, 0]
        self._q0, self._ctrl0 = d.qpos.copy(), d.ctrl.copy()
        self._ctrl0[act] = q + ff

    def simulate(self, params: HandDynamics, target: np.ndarray, q0: np.ndarray, dt: float) -> np.ndarray:
        """Replay `target` [N, 14] from finger angles `q0` at rest; the joint angles at each sample."""
        n_sub = round(dt / self.timestep)
        if n_sub < 1 or abs(n_sub * self.timestep - dt) > 1e-6 * dt:
            raise UserError(f"record dt {dt} s is not a multiple of the sim timestep {self.timestep} s")
        m, d = self.model, self.data
        apply(m, params, d)
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self._q0
        d.qpos[self.hand_qpos] = q0
        d.ctrl[:] = self._ctrl0
        mujoco.mj_forward(m, d)
        out = np.empty_like(target)
        out[0] = d.qpos[self.hand_qpos]
        for k in range(len(target) - 1):
            d.ctrl[self.hand_act] = target[k]
            mujoco.mj_step(m, d, nstep=n_sub)
            out[k + 1] = d.qpos[self.hand_qpos]
        return out


def record_rig(
    params: HandDynamics,
    fixtures: tuple[str, ...] = FIXTURES,
    noise: float = ENCODER_NOISE,
    seed: int = 0,
    segments=PRIMITIVE,
) -> Record:
    """Run the primitive on the bench with `params` (the rig's hand) and log it with encoder noise."""
    rng = np.random.default_rng(seed)
    target = primitive_targets(segments)
    q0 = target[0]
    targets, qs = [], []
    for fixture in fixtures:
        q = Bench(fixture).simulate(params, target, q0, SAMPLE_DT)
        targets.append(target.copy())
        qs.append(q + rng.normal(0.0, noise, q.shape))
    return Record(SAMPLE_DT, list(fixtures), targets, qs, source="rig (RIG_HAND, simulated)")


@dataclass
class FitResult:
    params: HandDynamics
    rmse_before: float  # rad, over all trials, joints and samples
    rmse_after: float
    rmse_joint_before: np.ndarray  # [14]
    rmse_joint_after: np.ndarray
    replays: int
    seconds: float
    status: str
    before: list[np.ndarray]  # simulated trajectories with the initial guess
    after: list[np.ndarray]


class _Problem:
    """Residuals and the grouped finite-difference Jacobian of the fit (θ: [7 roles × fitted fields]).

    θ per role: log-factors of armature and stiffness, damping in units of the servo's kv (it may be
    0), and with `friction` the log-factor of the dry friction.
    """

    def __init__(self, record: Record, init: HandDynamics, bar=None, friction: bool = False):
        self.record, self.init = record, init
        self.fields = FITTED_WITH_FRICTION if friction else FITTED
        self.n_p = len(self.fields)
        self.benches = {f: Bench(f) for f in set(record.fixtures)}
        self.base = init.array()  # [7, 5]
        self.kv_scale = np.maximum(self.base[:, 3], 1e-3)  # damping is scaled by the servo's kv
        self.replays, self.bar = 0, bar
        self._cache: tuple[bytes, np.ndarray] | None = None
        # residual rows are ordered trial, sample, side, role: the role of each row for the sparsity
        n = [len(t) - 1 for t in record.targets]
        self.row_role = np.concatenate([np.tile(np.tile(np.arange(7), 2), k) for k in n])

    def params(self, theta: np.ndarray) -> HandDynamics:
        th = theta.reshape(7, self.n_p)
        arr = self.base.copy()
        arr[:, 0] *= np.exp(th[:, 0])
        arr[:, 1] *= np.exp(th[:, 1])
        arr[:, 2] = th[:, 2] * self.kv_scale
        if self.n_p == 4:
            arr[:, 4] *= np.exp(th[:, 3])
        return HandDynamics.from_array(arr)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Factors of 0.1–10 on the nominal values, damping 0–5 kv."""
        lo, hi = (
            [math.log(0.1), math.log(0.1), 0.0, math.log(0.1)],
            [math.log(10.0)] * 2 + [5.0, math.log(10.0)],
        )
        return np.tile(lo[: self.n_p], 7), np.tile(hi[: self.n_p], 7)

    def theta0(self) -> np.ndarray:
        """The initial guess; damping starts inside its bound (trf's scaling stalls on a bound)."""
        damping = np.maximum(self.base[:, 2] / self.kv_scale, 0.1)
        cols = [np.zeros(7), np.zeros(7), damping] + [np.zeros(7)] * (self.n_p - 3)
        return np.stack(cols, axis=1).reshape(-1)

    def trajectories(self, params: HandDynamics) -> list[np.ndarray]:
        out = []
        for fixture, target, q in zip(self.record.fixtures, self.record.targets, self.record.q):
            out.append(self.benches[fixture].simulate(params, target, q[0], self.record.dt))
            self.replays += 1
            if self.bar is not None:
                self.bar.advance(1)
        return out

    def residual(self, theta: np.ndarray) -> np.ndarray:
        key = theta.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        sims = self.trajectories(self.params(theta))
        r = np.concatenate([(s - q)[1:].reshape(-1) for s, q in zip(sims, self.record.q)])
        self._cache = (key, r)
        return r

    def jacobian(self, theta: np.ndarray, step: float = 1e-3) -> np.ndarray:
        """Forward differences, one replay per group: the g-th parameter of every finger at once."""
        r0 = self.residual(theta)
        jac = np.zeros((r0.size, theta.size))
        finger_rows = [
            np.isin(self.row_role, [r for r in range(7) if FINGER_OF_ROLE[r] == f]) for f in range(3)
        ]
        cols_of_finger = [
            [self.n_p * r + p for r in range(7) if FINGER_OF_ROLE[r] == f for p in range(self.n_p)]
            for f in range(3)
        ]
        for g in range(max(len(c) for c in cols_of_finger)):
            cols = [c[g] for c in cols_of_finger if g < len(c)]
            th = theta.copy()
            th[cols] += step
            dr = (self.residual(th) - r0) / step
            for f, c in enumerate(cols_of_finger):
                if g < len(c):
                    jac[finger_rows[f], c[g]] = dr[finger_rows[f]]
        self._cache = (theta.tobytes(), r0)
        return jac


def _rmse(sims: list[np.ndarray], record: Record) -> tuple[float, np.ndarray]:
    err = np.concatenate([(s - q)[1:] for s, q in zip(sims, record.q)])
    return float(np.sqrt(np.mean(err**2))), np.sqrt(np.mean(err**2, axis=0))


def fit(
    record: Record,
    init: HandDynamics | None = None,
    max_iterations: int = 30,
    quiet: bool = False,
    friction: bool = False,
) -> FitResult:
    """Fit armature, stiffness and damping (and with `friction` the dry friction) per role so that the
    replayed trajectories match `record`; the other values stay those of `init` (default: nominal)."""
    from scipy.optimize import least_squares

    from dexray.cluster.progress import progress

    init = init or nominal_hand()
    n_trials = len(record.fixtures)
    groups = 3 * (4 if friction else 3)  # thumb parameters: replays per grouped Jacobian
    budget = n_trials * (2 + max_iterations * (groups + 1))
    start = time.monotonic()
    with progress(
        budget,
        "sysid replays (budget, usually ends early)",
        every_s=5.0,
        stream=None if not quiet else _Null(),
    ) as bar:
        prob = _Problem(record, init, bar, friction=friction)
        before = prob.trajectories(init)
        theta0 = prob.theta0()
        lo, hi = prob.bounds()
        sol = least_squares(
            prob.residual,
            np.clip(theta0, lo, hi),
            jac=prob.jacobian,
            bounds=(lo, hi),
            method="trf",
            x_scale=1.0,
            max_nfev=max_iterations,
            xtol=1e-6,
            ftol=1e-8,
        )
        params = prob.params(sol.x)
        after = prob.trajectories(params)
    rb, jb = _rmse(before, record)
    ra, ja = _rmse(after, record)
    return FitResult(
        params, rb, ra, jb, ja, prob.replays, time.monotonic() - start, sol.message, before, after
    )


class _Null:
    def write(self, s: str) -> int:
        return len(s)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


def plot_fit(record: Record, result: FitResult, out_png: str | Path, side: str = "left") -> Path:
    """One panel per finger joint of `side` and trial: recorded, before-fit and after-fit trajectories."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dexray.cluster.plots import save_figure

    cols = [SIDES.index(side) * len(ROLES) + i for i in range(len(ROLES))]
    n_trials = len(record.fixtures)
    fig, axes = plt.subplots(len(cols), n_trials, figsize=(5.0 * n_trials, 1.6 * len(cols)), squeeze=False)
    for t, fixture in enumerate(record.fixtures):
        time_s = np.arange(len(record.q[t])) * record.dt
        for row, c in enumerate(cols):
            ax = axes[row, t]
            ax.plot(time_s, record.targets[t][:, c], color="0.75", lw=0.8, label="target")
            ax.plot(time_s, record.q[t][:, c], color="k", lw=1.6, label="recorded")
            ax.plot(time_s, result.before[t][:, c], color="tab:red", lw=1.0, ls="--", label="before fit")
            ax.plot(time_s, result.after[t][:, c], color="tab:blue", lw=1.0, label="after fit")
            ax.set_ylabel(ROLES[row], fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(f"{side} hand, fixture '{fixture}' (rad)", fontsize=9)
        axes[-1, t].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7, loc="upper right", ncol=2)
    fig.suptitle(
        f"finger SysID: RMSE {result.rmse_before:.4f} rad before, {result.rmse_after:.4f} rad after",
        fontsize=10,
    )
    return save_figure(fig, out_png, dpi=100)


def run_sysid(
    out_dir: str | Path,
    record_path: str | Path | None = None,
    init_path: str | Path | None = None,
    fixtures: tuple[str, ...] = FIXTURES,
    noise: float = ENCODER_NOISE,
    seed: int = 0,
    max_iterations: int = 30,
    rig_friction: float = 1.0,
    fit_friction: bool = False,
) -> dict:
    """Record on the rig (or read `record_path`), fit, write hand_dynamics.json, sysid.png, record.npz.

    Returns the summary stored under "fit" in hand_dynamics.json: RMSE before/after (rad), replays,
    seconds, and, when the record comes from the simulated rig, the fitted/true ratio of every value.
    """
    from dexray.assets.g1.hand_dynamics import FIELDS, RIG_HAND

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if record_path is None:
        rig = RIG_HAND.scaled(frictionloss=rig_friction)
        record = record_rig(rig, fixtures, noise, seed)
        record.save(out / "record.npz")
    else:
        record = Record.load(record_path)
    init = HandDynamics.load(init_path) if init_path else nominal_hand()
    result = fit(record, init, max_iterations=max_iterations, friction=fit_friction)
    summary: dict = {
        "record": str(record_path) if record_path else str(out / "record.npz"),
        "source": record.source,
        "rig_friction_scale": rig_friction if record_path is None else None,
        "fitted": list(FITTED_WITH_FRICTION if fit_friction else FITTED),
        "fixtures": record.fixtures,
        "samples": int(sum(len(q) for q in record.q)),
        "rmse_before_rad": result.rmse_before,
        "rmse_after_rad": result.rmse_after,
        "rmse_joint_before_rad": dict(zip(HAND_JOINT_NAMES, result.rmse_joint_before.tolist())),
        "rmse_joint_after_rad": dict(zip(HAND_JOINT_NAMES, result.rmse_joint_after.tolist())),
        "replays": result.replays,
        "seconds": result.seconds,
        "optimizer": f"scipy least_squares trf: {result.status}",
    }
    if record_path is None:
        cols = [FIELDS.index(f) for f in summary["fitted"]]
        ratio = result.params.array()[:, cols] / rig.array()[:, cols]
        summary["fitted_over_rig"] = {
            r: dict(zip(summary["fitted"], ratio[i].tolist())) for i, r in enumerate(ROLES)
        }
        summary["max_rel_error"] = float(np.abs(ratio - 1.0).max())
    result.params.save(out / "hand_dynamics.json", extra=summary)
    plot_fit(record, result, out / "sysid.png")
    return summary
