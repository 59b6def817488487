"""What dexray's batched vector envs share: gymnasium's episode-end info layout and subset scattering.

The pendubot and piano vector envs step their live sub-envs as one numpy batch; both report finished
episodes the way gymnasium's own vector envs do, so callers (rollout workers, SyncVectorEnv-based
benches) read them alike.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode


def scatter(v: np.ndarray, rows: np.ndarray, n: int) -> np.ndarray:
    """Place per-row values of a subset into a full-size array (zeros / False elsewhere)."""
    v = np.asarray(v)
    out = np.zeros((n, *v.shape[1:]), dtype=v.dtype)
    out[rows] = v
    return out


def episode_info(
    metrics: dict[str, np.ndarray] | None,
    obs: np.ndarray,
    mode: AutoresetMode,
    reset: Callable[[np.ndarray], np.ndarray],
) -> dict[str, Any]:
    """The step's ``info`` for finished episodes, given their metrics (with a boolean ``mask`` entry).

    Next-step autoreset reports ``info["metrics"]`` (masked by ``info["_metrics"]``). Same-step autoreset
    resets the finished envs now, in place in ``obs`` through ``reset(ids)``, and reports their last
    observation and metrics under ``final_obs`` / ``final_info``, as gymnasium does.
    """
    if metrics is None:
        return {}
    mask = metrics.pop("mask")
    block = {**metrics, **{f"_{k}": mask.copy() for k in metrics}}
    if mode != AutoresetMode.SAME_STEP:
        return {"metrics": block, "_metrics": mask}
    ids = np.flatnonzero(mask)
    final_obs = np.full(len(mask), None, dtype=object)
    for i in ids:
        final_obs[i] = obs[i].copy()
    obs[ids] = reset(ids)
    return {
        "final_obs": final_obs,
        "_final_obs": mask.copy(),
        "final_info": {"metrics": block, "_metrics": mask.copy()},
        "_final_info": mask.copy(),
    }
