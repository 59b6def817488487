"""Scoring a pendubot HIL run from its measured state: swing-up time, hold error per target, recovery.

"Up" means both |θ1 − τ| and |θ1 + θ2| (link 2's angle from vertical) are under a tolerance, angles
wrapped. A target is *reached* when the state stays up for ``hold_s`` without a break; hold errors
are means of |θ1 − τ| and |θ1 + θ2| over each target's window after a settling time; the headline
``hold_error_rad`` is the larger of the two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dexray.actors.envs.pendubot_dynamics import wrap_angle


@dataclass(frozen=True)
class Timeline:
    """What the operator does during a run, in seconds from the start (the paper's protocol, §5.1).

    Swing-up from hanging at rest with target 0°; −30° at 8 s, +30° at 11 s, back to 0° at 14 s; a
    push on link 2 at 17 s (the paper's disturbance came at about 17 s); recovery until 23 s. The
    push (0.2 N m for 50 ms) knocks link 2 out of the balancing region: an LQR alone falls from it
    (the default gap, measured), so recovering means swinging up again as in the paper. Targets are
    entered in degrees, as on the rig.
    """

    x0: tuple[float, float, float, float] = (math.pi, 0.0, 0.0, 0.0)
    targets_deg: tuple[tuple[float, float], ...] = ((0.0, 0.0), (8.0, -30.0), (11.0, 30.0), (14.0, 0.0))
    push_at_s: float | None = 17.0
    push_torque_nm: float = 0.2
    push_duration_s: float = 0.05
    end_s: float = 23.0
    settle_s: float = 1.0  # not scored right after a target change (or after reaching the top)
    upright_tol_rad: float = 0.15
    hold_s: float = 1.0  # continuously up this long = target reached / recovered
    target_repeat_s: float = 0.5  # the operator panel re-sends the current target this often

    def target_at(self, t: np.ndarray) -> np.ndarray:
        """Target τ in radians at times ``t``."""
        times = np.array([s for s, _ in self.targets_deg])
        degs = np.array([d for _, d in self.targets_deg])
        idx = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
        return np.radians(degs[idx])


def _runs(up: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index pairs of consecutive True."""
    edges = np.diff(np.concatenate([[0], up.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def first_reached(t: np.ndarray, up: np.ndarray, start: float, end: float, hold: float) -> float | None:
    """First time in [start, end) from which the state stays up for ``hold`` (or until ``end``)."""
    for a, b in _runs(up):
        t_a = max(t[a], start)
        if t[b - 1] < start or t_a >= end:
            continue
        covers_window = b == len(t) or t[b] >= end
        if t[b - 1] - t_a >= hold or covers_window:
            return float(t_a)
    return None


def scenario_metrics(t: np.ndarray, x: np.ndarray, timeline: Timeline, end_s: float) -> dict:
    """Swing-up time, hold errors (overall and per target), recovery after the push."""
    tl = timeline
    tau = tl.target_at(t)
    e1 = np.abs(wrap_angle(x[:, 0] - tau))
    e12 = np.abs(wrap_angle(x[:, 0] + x[:, 1]))
    up = (e1 < tl.upright_tol_rad) & (e12 < tl.upright_tol_rad)
    changes = [s for s, _ in tl.targets_deg if s < end_s] + [end_s]
    push = tl.push_at_s if tl.push_at_s is not None and tl.push_at_s < end_s else None
    swingup = first_reached(t, up, 0.0, changes[1], tl.hold_s)

    phases, sum1, sum12, count = [], 0.0, 0.0, 0
    for i, (t_change, deg) in enumerate(tl.targets_deg[: len(changes) - 1]):
        if i == 0 and swingup is None:
            continue
        start = (swingup if i == 0 else t_change) + tl.settle_s
        stop = changes[i + 1]
        if push is not None and start <= push < stop:
            stop = push
        sel = (t >= start) & (t < stop)
        if not sel.any():
            continue
        phases.append(
            {
                "target_deg": deg,
                "start_s": start,
                "end_s": stop,
                "theta1": float(e1[sel].mean()),
                "theta1_plus_theta2": float(e12[sel].mean()),
                "upright_fraction": float(up[sel].mean()),
            }
        )
        sum1, sum12, count = sum1 + e1[sel].sum(), sum12 + e12[sel].sum(), count + int(sel.sum())

    recovered, recovery_time, push_peak = False, None, None
    if push is not None:
        after = t >= push
        push_peak = float(e12[after].max()) if after.any() else None
        last = _runs(up)[-1] if up.any() else None
        if last is not None and last[1] == len(t) and end_s - max(t[last[0]], push) >= tl.hold_s:
            recovered, recovery_time = True, float(max(0.0, t[last[0]] - push))
    mean1, mean12 = (sum1 / count, sum12 / count) if count else (math.nan, math.nan)
    return {
        "swingup_time_s": swingup,
        # the headline number: the worse of the two mean errors (link 1 to τ, link 2 to vertical)
        "hold_error_rad": max(mean1, mean12) if count else math.nan,
        "hold_error_theta1_rad": mean1 if count else math.nan,
        "hold_error_theta1_plus_theta2_rad": mean12 if count else math.nan,
        "hold_error_by_target": phases,
        "recovered": recovered,
        "recovery_time_s": recovery_time,
        "push_peak_error_rad": push_peak,
    }


def metrics_json(metrics: dict) -> str:
    """The metrics as JSON, without the raw trajectories (``measured``/``truth`` arrays live in the MCAP)."""
    import json

    def plain(value):
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items() if not isinstance(v, np.ndarray)}
        if isinstance(value, list | tuple):
            return [plain(v) for v in value]
        if isinstance(value, np.generic):
            return value.item()
        if isinstance(value, float) and not math.isfinite(value):
            return None
        return value

    return json.dumps(plain(metrics), indent=2, default=str)
