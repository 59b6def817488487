"""Reference State Initialisation for `dexray/G1PlacePick-v0`: demonstration snapshots, their file, resets.

A snapshot is everything a reset needs to continue a demonstration exactly: the MuJoCo state (time,
qpos, qvel, ctrl, mocap), both table heights, the default WBC's internal state (gait phase, feet, base
reference), the task state (`TaskState.to_vector`: stage, visited table, spots, held object, timers),
the accumulated WBC command, the last action and which objects circulate. `record_demos` runs the
scripted demonstrator from fresh starts and keeps the snapshots (every `snapshot_every` steps and at
the start of every stage) of demonstrations that complete all their cycles; `DemoSet.restore` puts
one into an env (what `reset` does with probability `rsi_fraction`, sampling uniformly over all
snapshots of all demonstrations, as VIRAL samples its 200).

File: one compressed ``.npz`` with the arrays below and a ``meta`` JSON string holding the format,
`SCENE_VERSION`, `TASK_VERSION`, the observation layout, the MuJoCo state size, per-demonstration
statistics and the command that produced it. Loading a file of another format, scene or task version
or state size is a `UserError` naming the mismatch (one line).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from dexray.actors.envs.g1_obs import ACTION_DIM, OBS_LAYOUT
from dexray.actors.envs.g1_task import TaskState
from dexray.actors.wbc.command import COMMAND_DIM
from dexray.assets.g1.objects import OBJECT_INSTANCES
from dexray.assets.g1.scene import SCENE_VERSION
from dexray.cluster.errors import UserError

FORMAT = "dexray-g1-rsi/1"
STATE_SPEC = (
    mujoco.mjtState.mjSTATE_TIME
    | mujoco.mjtState.mjSTATE_QPOS
    | mujoco.mjtState.mjSTATE_QVEL
    | mujoco.mjtState.mjSTATE_ACT
    | mujoco.mjtState.mjSTATE_CTRL
    | mujoco.mjtState.mjSTATE_MOCAP_POS
    | mujoco.mjtState.mjSTATE_MOCAP_QUAT
)
WBC_STATE_SIZE = 22
_ARRAYS = ("physics", "tables", "wbc", "task", "command", "action", "slots", "demo")
_CACHE: dict[tuple[str, int], DemoSet] = {}


def wbc_state_vector(state: dict | None) -> np.ndarray:
    """`AssistedWBC.state()` flattened (22 floats); zeros with a NaN marker when there is none."""
    out = np.zeros(WBC_STATE_SIZE)
    if not state:
        out[0] = math.nan
        return out
    g = state["gait"]
    out[:] = np.concatenate(
        [
            state["ref_xy"],
            [state["ref_yaw"], state["ref_h"]],
            state["v_ref"],
            np.asarray(g["feet_pos"]).reshape(-1),
            g["feet_yaw"],
            [g["swing"], g["phase"], g["settling"]],
            g["_liftoff_pos"],
            [g["_liftoff_yaw"]],
        ]
    )
    return out


def wbc_state_dict(v: np.ndarray) -> dict | None:
    v = np.asarray(v, dtype=np.float64)
    if math.isnan(v[0]):
        return None
    return {
        "ref_xy": v[0:2].copy(),
        "ref_yaw": float(v[2]),
        "ref_h": float(v[3]),
        "v_ref": v[4:7].copy(),
        "gait": {
            "feet_pos": v[7:13].reshape(2, 3).copy(),
            "feet_yaw": v[13:15].copy(),
            "swing": int(round(v[15])),
            "phase": float(v[16]),
            "settling": int(round(v[17])),
            "_liftoff_pos": v[18:21].copy(),
            "_liftoff_yaw": float(v[21]),
        },
    }


def capture(env) -> dict[str, np.ndarray]:
    """One snapshot of `env` (unwrapped) as arrays."""
    env = env.unwrapped
    m, d = env.model, env.data
    phys = np.empty(mujoco.mj_stateSize(m, STATE_SPEC))
    mujoco.mj_getState(m, d, phys, STATE_SPEC)
    state = env.wbc.state() if hasattr(env.wbc, "state") else None
    return {
        "physics": phys,
        "tables": np.asarray(env.layout.heights, dtype=np.float64),
        "wbc": wbc_state_vector(state),
        "task": env.task.to_vector(),
        "command": env.command.copy(),
        "action": np.asarray(env.prev_action, dtype=np.float64).copy(),
        "slots": np.array([OBJECT_INSTANCES.index(n) for n in env.slots], dtype=np.int16),
    }


@dataclass
class DemoSet:
    """Snapshots of many demonstrations (arrays with a leading snapshot axis) and their metadata."""

    arrays: dict[str, np.ndarray]
    meta: dict

    def __len__(self) -> int:
        return int(self.arrays["physics"].shape[0])

    @property
    def num_demos(self) -> int:
        return int(self.meta.get("num_demos", len(np.unique(self.arrays["demo"]))))

    def save(self, path: str | Path) -> Path:
        from dexray.actors.envs.g1_files import write_npz

        return write_npz(path, self.meta, self.arrays, compressed=True)

    @classmethod
    def load(cls, path: str | Path, env=None) -> DemoSet:
        """Read and check a demo file (against `env`'s model when given); mistakes are UserErrors.

        The arrays are read once per process and shared (read-only) by every env that loads the same
        file, so a rollout worker with N envs holds one copy.
        """
        path = Path(path)
        if not path.is_file():
            raise UserError(f"RSI demo file not found: {path} (make one with `dexray g1 teacher demos`)")
        key = (str(path.resolve()), path.stat().st_mtime_ns)
        demos = _CACHE.get(key)
        if demos is None:
            demos = cls._read(path)
            _CACHE.clear()
            _CACHE[key] = demos
        if env is not None:
            size = mujoco.mj_stateSize(env.unwrapped.model, STATE_SPEC)
            if demos.arrays["physics"].shape[1] != size:
                raise UserError(
                    f"{path}: snapshots hold a MuJoCo state of {demos.arrays['physics'].shape[1]} values, "
                    f"this env's model has {size} (another robot model or object set)"
                )
        return demos

    @classmethod
    def _read(cls, path: Path) -> DemoSet:
        from dexray.actors.envs.g1_files import read_npz

        meta, arrays = read_npz(path, "dexray G1 RSI demo file", FORMAT, keys=_ARRAYS)
        for key, want in (("scene_version", SCENE_VERSION), ("task_version", _task_version())):
            if meta.get(key) != want:
                raise UserError(
                    f"{path} was recorded in {key.replace('_', ' ')} {meta.get(key)!r}, this env is {want!r}"
                )
        demos = cls(arrays, meta)
        if len(demos) == 0:
            raise UserError(f"{path} holds no snapshots")
        for a in demos.arrays.values():
            a.flags.writeable = False
        return demos

    def restore(self, env, index: int) -> None:
        """Put snapshot `index` into `env` (unwrapped): physics, tables, controller, task, command."""
        env = env.unwrapped
        a = {k: v[index] for k, v in self.arrays.items()}
        env.slots = tuple(OBJECT_INSTANCES[int(i)] for i in a["slots"])
        env._set_tables(tuple(float(h) for h in a["tables"]))
        m, d = env.model, env.data
        mujoco.mj_resetData(m, d)
        mujoco.mj_setState(m, d, np.asarray(a["physics"], dtype=np.float64), STATE_SPEC)
        mujoco.mj_forward(m, d)
        env.wbc.reset(m, d)
        state = wbc_state_dict(a["wbc"])
        if state is not None and hasattr(env.wbc, "restore"):
            env.wbc.restore(state)
        mujoco.mj_setState(m, d, np.asarray(a["physics"], dtype=np.float64), STATE_SPEC)  # reset moved mocap
        mujoco.mj_forward(m, d)
        env.task = TaskState.from_vector(a["task"])
        env.command = np.asarray(a["command"], dtype=np.float64).copy()
        env.restored_action = np.asarray(a["action"], dtype=np.float64).copy()


def _task_version() -> str:
    from dexray.actors.envs.g1_placepick import TASK_VERSION

    return TASK_VERSION


def record_demos(
    num_demos: int,
    seed: int = 0,
    env_kwargs: dict | None = None,
    cycles_per_demo: int = 1,
    snapshot_every: int = 5,
    max_attempts: int | None = None,
    bar=None,
    command: str = "python API",
) -> tuple[DemoSet, dict]:
    """Run the scripted demonstrator from fresh starts until `num_demos` succeed; keep their snapshots.

    Returns the demo set and statistics over every attempt, failed ones included: the demonstrator's
    cycle success (completed / attempted counted cycles), failed bootstrap picks, failure causes, and
    the mean cycle time of the kept demonstrations.
    """
    from dexray.actors.envs.g1_demo import ScriptedDemonstrator
    from dexray.actors.envs.g1_placepick import G1PlacePickEnv

    kwargs = {**(env_kwargs or {}), "max_cycles": cycles_per_demo, "rsi_path": None}
    env = G1PlacePickEnv(**kwargs)
    demo = ScriptedDemonstrator()
    max_attempts = max_attempts or 3 * num_demos + 10
    kept: list[dict[str, np.ndarray]] = []
    stats = {"attempts": 0, "successes": 0, "cycles": 0, "cycles_attempted": 0, "bootstrap_failures": 0}
    cycle_times: list[float] = []
    failures: dict[str, int] = {}
    start = time.process_time()
    attempt = 0
    while stats["successes"] < num_demos and attempt < max_attempts:
        env.reset(seed=seed + attempt)
        demo.reset(env)
        snaps = [capture(env)]
        steps, stage = 0, env.task.stage
        while True:
            _, _, term, trunc, info = env.step(demo(env))
            steps += 1
            if term or trunc:
                break
            if steps % snapshot_every == 0 or env.task.stage != stage:  # every stage's start, too
                snaps.append(capture(env))
            stage = env.task.stage
        m = info["metrics"]
        stats["attempts"] += 1
        stats["cycles"] += int(m["cycles"])
        stats["cycles_attempted"] += int(m["cycles_attempted"])
        stats["bootstrap_failures"] += int(m["bootstrap_failed"])
        if m["failure"]:
            from dexray.actors.envs.g1_placepick import FAILURES

            name = FAILURES[int(m["failure"]) - 1]
            failures[name] = failures.get(name, 0) + 1
        ok = not m["failed"] and m["cycles"] >= cycles_per_demo
        if ok:
            cycle_times.append(m["cycle_time_s"])
            for s in snaps:
                s["demo"] = np.array(stats["successes"], dtype=np.int32)
            kept.extend(snaps)
            stats["successes"] += 1
            if bar is not None:
                bar.advance(1, ok=f"{stats['successes']}/{stats['attempts']}")
        attempt += 1
    if stats["successes"] < num_demos:
        raise RuntimeError(
            f"the demonstrator succeeded {stats['successes']} times in {stats['attempts']} attempts "
            f"(wanted {num_demos})"
        )
    arrays = {k: np.stack([s[k] for s in kept]) for k in _ARRAYS}
    arrays["physics"] = arrays["physics"].astype(np.float64)
    summary = {
        "attempts": stats["attempts"],
        "successes": stats["successes"],
        "demo_success": stats["successes"] / stats["attempts"],
        "cycles": stats["cycles"],
        "cycles_attempted": stats["cycles_attempted"],
        "cycle_success": stats["cycles"] / max(1, stats["cycles_attempted"]),
        "bootstrap_failures": stats["bootstrap_failures"],
        "cycle_time_s": float(np.mean(cycle_times)) if cycle_times else math.nan,
        "failures": failures,
        "snapshots": len(kept),
        "cpu_seconds": time.process_time() - start,
    }
    meta = {
        "format": FORMAT,
        "scene_version": SCENE_VERSION,
        "task_version": _task_version(),
        "obs_layout": OBS_LAYOUT,
        "state_size": int(arrays["physics"].shape[1]),
        "command_dim": COMMAND_DIM,
        "action_dim": ACTION_DIM,
        "num_demos": num_demos,
        "cycles_per_demo": cycles_per_demo,
        "snapshot_every_steps": snapshot_every,
        "seed": seed,
        "env_kwargs": {
            k: v
            for k, v in kwargs.items()
            if isinstance(v, str | int | float | bool | list | tuple | type(None))
        },
        "demonstrator": summary,
        "command": command,
    }
    return DemoSet(arrays, meta), summary
