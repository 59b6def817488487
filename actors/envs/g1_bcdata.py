"""Behaviour-cloning data from the scripted demonstrator, in the policy's own action space.

Every step stores the teacher observation, the demonstrator's action label, the reward and the episode
it belongs to; `BCData.returns` are the per-episode Monte-Carlo returns (γ) the critic is pre-trained on
(an episode cut by its time or cycle limit is not bootstrapped: its last ~1/(1 − γ) steps undervalue).

The label is the demonstrator's WBC command target turned into the env's action: in delta mode the
increment that reproduces the target, clipped to [−1, 1] (a target further than `ACTION_SCALE` away is
approached over several steps, which is what the env does with the same action). So replaying the
labels through `env.step` reproduces the demonstrator's commands exactly (tests/test_g1_bc.py).

State coverage beyond the demonstrator's own path, two documented remedies for BC's compounding error:
- DART (Laskey et al., 2017): the executed action is the label plus Gaussian noise `noise`; the
  demonstrator is closed-loop on the env's state and command, so its next labels show the recovery.
- DAgger (Ross et al., 2011): with `policy`, that policy acts with probability 1 − `beta` per episode
  and the demonstrator only labels the states the policy visits. Measured caveat: where the policy's
  command has drifted from the demonstrator's, its labels are saturated corrections (30% of entries at
  ±1 against 5% in DART data); one such round (β = 0) made the clone worse, so prefer DART or β > 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexray.actors.envs import g1_obs as L
from dexray.actors.envs.g1_files import read_npz, write_npz
from dexray.cluster.errors import UserError

DATA_FORMAT = "dexray-g1-bc-data/1"
_ARRAYS = ("obs", "action", "reward", "episode", "stage", "terminal")


@dataclass
class BCData:
    arrays: dict[str, np.ndarray]
    meta: dict

    def __len__(self) -> int:
        return len(self.arrays["obs"])

    def returns(self, gamma: float) -> np.ndarray:
        """Discounted return from every step to its episode's end (no bootstrap at the end)."""
        r, ep = self.arrays["reward"].astype(np.float64), self.arrays["episode"]
        out = np.zeros_like(r)
        acc = 0.0
        for i in range(len(r) - 1, -1, -1):
            if i == len(r) - 1 or ep[i + 1] != ep[i]:
                acc = 0.0
            acc = r[i] + gamma * acc
            out[i] = acc
        return out.astype(np.float32)

    def save(self, path: str | Path) -> Path:
        return write_npz(path, self.meta, self.arrays, compressed=True)

    @classmethod
    def load(cls, path: str | Path) -> BCData:
        """Read a data file; one clear line for a missing file or one of another layout or format."""
        meta, arrays = read_npz(path, "dexray G1 BC data file", DATA_FORMAT, keys=_ARRAYS)
        if meta.get("obs_layout") != L.OBS_LAYOUT or arrays["obs"].shape[1:] != (L.TEACHER_DIM,):
            raise UserError(
                f"{path} was recorded with observation layout {meta.get('obs_layout')!r} "
                f"({arrays['obs'].shape[1:]}); this env is {L.OBS_LAYOUT!r} ({L.TEACHER_DIM})"
            )
        if arrays["action"].shape[1:] != (L.ACTION_DIM,):
            raise UserError(
                f"{path} holds {arrays['action'].shape[1:]} actions, this env takes {L.ACTION_DIM}"
            )
        return cls(arrays, meta)

    @classmethod
    def concat(cls, sets: list[BCData]) -> BCData:
        """Aggregate data sets (chunks, DAgger rounds); episode ids stay distinct. They must share the
        action mode, reward scale and task version (checked on the meta)."""
        first = sets[0].meta
        for s in sets[1:]:
            for key in ("action_mode", "reward_scale", "task_version"):
                if s.meta.get(key) != first.get(key):
                    raise UserError(
                        f"BC data sets differ in {key}: {first.get(key)!r} vs {s.meta.get(key)!r}"
                    )
        arrays, offset = {k: [] for k in _ARRAYS}, 0
        for s in sets:
            for k in _ARRAYS:
                arrays[k].append(s.arrays[k] + offset if k == "episode" else s.arrays[k])
            offset += int(s.arrays["episode"].max()) + 1 if len(s) else 0
        meta = {**first, "parts": [s.meta for s in sets]}
        return cls({k: np.concatenate(v) for k, v in arrays.items()}, meta)


def record_bc_data(
    episodes: int,
    seed: int = 0,
    env_kwargs: dict | None = None,
    noise: float = 0.0,
    policy=None,
    beta: float = 0.0,
    policy_name: str | None = None,
    bar=None,
    command: str = "python API",
) -> tuple[BCData, dict]:
    """Run `episodes` fresh-start episodes with the demonstrator labelling every step; returns the data
    and the episodes' cycle statistics (of what was executed: demonstrator + noise, or the policy)."""
    from dexray.actors.envs.g1_demo import ScriptedDemonstrator
    from dexray.actors.envs.g1_placepick import TASK_VERSION, G1PlacePickEnv

    kwargs = {**(env_kwargs or {}), "rsi_path": None}
    kwargs.pop("rsi_fraction", None)
    env = G1PlacePickEnv(**kwargs)
    demo = ScriptedDemonstrator()
    rng = np.random.default_rng(seed)
    cols = {k: [] for k in _ARRAYS}
    rows = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        demo.reset(env)
        by_policy = policy is not None and rng.random() >= beta
        steps = 0
        while True:
            stage = env.task.stage
            label = demo(env)
            act = np.asarray(policy(obs), dtype=np.float32) if by_policy else label
            if noise > 0:
                act = act + noise * rng.standard_normal(act.shape).astype(np.float32)
            nxt, reward, term, trunc, info = env.step(np.clip(act, -1.0, 1.0))
            for key, value in zip(
                _ARRAYS, (obs, label, np.float32(reward), np.int32(k), np.int8(stage), bool(term))
            ):
                cols[key].append(value)
            obs, steps = nxt, steps + 1
            if term or trunc:
                rows.append({**info["metrics"], "by_policy": by_policy, "steps": steps})
                break
        if bar is not None:
            bar.advance(1, cycles=sum(r["cycles"] for r in rows))
    env.close()
    stats = _stats(rows)
    meta = {
        "format": DATA_FORMAT,
        "obs_layout": L.OBS_LAYOUT,
        "action_names": list(L.ACTION_NAMES),
        "action_mode": env.cfg.action_mode,
        "reward_scale": env.cfg.reward.scale,
        "task_version": TASK_VERSION,
        "episodes": episodes,
        "seed": seed,
        "noise": noise,
        "policy": policy_name if policy is not None else None,
        "beta": beta if policy is not None else 1.0,
        "max_cycles": env.cfg.max_cycles,
        "objects": list(env.cfg.objects),
        "stats": stats,
        "command": command,
    }
    arrays = {k: np.asarray(v) for k, v in cols.items()}
    return BCData(arrays, meta), stats


def _stats(rows: list[dict]) -> dict:
    cycles = sum(r["cycles"] for r in rows)
    attempted = sum(r["cycles_attempted"] for r in rows)
    return {
        "episodes": len(rows),
        "cycles": float(cycles),
        "cycles_attempted": float(attempted),
        "cycle_success": float(cycles / attempted) if attempted else math.nan,
        "failed_episodes": float(sum(r["failed"] for r in rows)),
        "steps": float(sum(r["steps"] for r in rows)),
    }
