"""HandelBot Stage 1: structured refinement of the open-loop trajectory's lateral joints (digest §1.4, A.4).

No learning: run the trajectory open loop on the rig, compare the keys MIDI reports with the score, and turn
each finger's lateral joint towards the key it should have pressed. Per iteration i = 1 … N:

1. execute τ, keep (F1, τ) if it is the best so far;
2. per step t and finger f with a note: the pressed key closest to f's target (within ``max_key_distance``
   keys; when several fingers of a hand play and as many keys sound, the hand's fingers and keys are matched
   in keyboard order: the left active finger pressed the lower key, the right one the higher), and the signed
   step Δ_t = ±δ towards the target (0 when the right key sounds; ±``near_scale``·δ away from an adjacent
   key that sounds with it, the public code's 0.15 against its 0.3);
3. δ = δ0 · exp(−``anneal``·(i − 1)): large first, then annealed;
4. neighbouring fingers of the same hand get ``coupling``·Δ (0.3Δ) in the same direction, keeping them apart;
5. chunked updates: for each chunk of K steps starting at t, Δ_chunk = (1/(K+L)) Σ_{j=t}^{t+K+L−1} Δ_j
   (the errors up to L steps ahead, so a finger moves before the note it would miss), added to the chunk's
   lateral targets; a chunk whose sign flips against the previous iteration's is damped (×0.7, public code);
6. after N executions the best-F1 trajectory is τ*.

The sign convention is geometric: a positive lateral angle turns a fingertip towards +y (the bass, lower key
numbers) for both hands, so Δ = sign(y_target − y_pressed)·δ.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dexray.actors.envs.piano import episode_metrics
from dexray.assets.piano.songs import Song


@dataclass
class RefinementConfig:
    max_iterations: int = 10  # rig executions
    delta0: float = 0.1  # rad (about 1 cm at the fingertip: 0.43 key widths on this hand)
    anneal: float = 0.05  # δ_i = δ0·exp(−anneal·(i − 1))
    near_scale: float = 0.5  # right key plus an adjacent one: move away from it by near_scale·δ
    coupling: float = 0.3  # neighbouring fingers get coupling·Δ
    chunk: int = 2  # K
    lookahead: int = 4  # L (the public code's window [t, t+6) with K = 2)
    damping: float = 0.7  # a chunk's update whose sign flips against the last iteration's
    max_key_distance: int = 6  # ignore a "closest pressed key" further than this from the target
    adjacent_keys: int = 2  # how far a co-sounding key counts as the finger's neighbour


def lateral_columns() -> np.ndarray:
    """Columns of the lateral joints in the 30-joint target vector, by finger id 0–9."""
    return np.arange(10) * 3


def directional_errors(
    pressed: np.ndarray, finger_keys: np.ndarray, key_y: np.ndarray, cfg: RefinementConfig
) -> np.ndarray:
    """(T, 10) signed lateral directions (+1 / −1 / ±near_scale / 0) of each finger's press error.

    ``pressed`` (T, 88) bool from MIDI, ``finger_keys`` (T, 10) target key or −1. Pressed keys are attributed
    to the hand whose playing finger aims closest to them; keys further than ``max_key_distance`` from every
    target are not attributed (a lateral turn cannot explain them).
    """
    T = len(finger_keys)
    out = np.zeros((T, 10))
    for t in range(T):
        fk = finger_keys[t]
        active = np.flatnonzero(fk >= 0)
        keys = np.flatnonzero(pressed[t])
        if not len(active) or not len(keys):
            continue
        targets = fk[active]
        dist = np.abs(keys[:, None] - targets[None, :])  # (pressed, active)
        owner = active[np.argmin(dist, axis=1)]
        near = dist.min(axis=1) <= cfg.max_key_distance
        for h in range(2):
            fingers = active[(active >= 5 * h) & (active < 5 * h + 5)]
            mine = keys[near & (owner >= 5 * h) & (owner < 5 * h + 5)]
            if not len(fingers) or not len(mine):
                continue
            # keyboard order is y order: sort fingers by their target's y (descending y = ascending key)
            order = fingers[np.argsort(-key_y[fk[fingers]], kind="stable")]
            mine = mine[np.argsort(-key_y[mine], kind="stable")]
            if len(mine) == len(order) and len(order) > 1:
                matched = dict(zip(order.tolist(), mine.tolist()))
            else:
                matched = {int(f): int(mine[np.argmin(np.abs(mine - fk[f]))]) for f in order}
            all_targets = set(fk[active].tolist())
            for f, k in matched.items():
                target = int(fk[f])
                if k == target:
                    extra = [
                        int(j)
                        for j in mine
                        if j != target
                        and abs(int(j) - target) <= cfg.adjacent_keys
                        and int(j) not in all_targets
                    ]
                    if extra:
                        j = min(extra, key=lambda j: abs(j - target))
                        out[t, f] = cfg.near_scale * np.sign(key_y[target] - key_y[j])
                else:
                    out[t, f] = np.sign(key_y[target] - key_y[k])
    return out


def couple_neighbours(delta: np.ndarray, coupling: float, movable: np.ndarray) -> np.ndarray:
    """Add ``coupling``·Δ of each finger to its keyboard neighbours in the same hand (``movable`` ones)."""
    out = delta.copy()
    for f in range(10):
        for g in (f - 1, f + 1):
            if g // 5 == f // 5 and 0 <= g < 10 and movable[g]:
                out[:, g] += coupling * delta[:, f]
    return out


def chunk_updates(delta: np.ndarray, chunk: int, lookahead: int) -> np.ndarray:
    """(n_chunks, 10): Δ_chunk for chunks of ``chunk`` steps, the windowed mean over K + L steps ahead."""
    T = len(delta)
    starts = np.arange(0, T, chunk)
    width = chunk + lookahead
    padded = np.concatenate([delta, np.zeros((width, delta.shape[1]))])
    csum = np.concatenate([np.zeros((1, delta.shape[1])), np.cumsum(padded, axis=0)])
    return (csum[starts + width] - csum[starts]) / width


@dataclass
class RefinementResult:
    trajectory: np.ndarray  # τ*, the best-F1 executed trajectory
    best_iteration: int
    best_metrics: dict
    history: list[dict] = field(default_factory=list)  # per execution: iteration, f1, precision, recall, δ
    trajectories: list[np.ndarray] = field(default_factory=list)
    pressed: list[np.ndarray] = field(default_factory=list)


def refine(
    trajectory: np.ndarray,
    song: Song,
    key_y: np.ndarray,
    execute: Callable[[np.ndarray], np.ndarray],
    cfg: RefinementConfig = RefinementConfig(),
    joint_range: np.ndarray | None = None,
    on_iteration: Callable[[dict], None] | None = None,
) -> RefinementResult:
    """Run the refinement loop (module doc); ``execute(τ) -> pressed (T, 88)`` plays τ once on the rig."""
    tau = np.asarray(trajectory, dtype=float).copy()
    T = song.horizon
    fk = song.finger_keys()
    goal = song.goal()
    lat = lateral_columns()
    movable = (fk >= 0).any(axis=0)  # fingers that play in this song
    starts = np.arange(0, T, cfg.chunk)
    prev = np.zeros((len(starts), 10))
    result = RefinementResult(trajectory=tau.copy(), best_iteration=0, best_metrics={"f1": -1.0})
    for i in range(1, cfg.max_iterations + 1):
        pressed = np.asarray(execute(tau), dtype=bool)
        m = episode_metrics(pressed, goal)
        step = cfg.delta0 * np.exp(-cfg.anneal * (i - 1))
        row = {"iteration": i, "delta": step, **m}
        result.history.append(row)
        result.trajectories.append(tau.copy())
        result.pressed.append(pressed)
        if m["f1"] > result.best_metrics["f1"]:
            result.trajectory, result.best_iteration, result.best_metrics = tau.copy(), i, m
        if on_iteration is not None:
            on_iteration(row)
        if i == cfg.max_iterations:
            break
        delta = step * directional_errors(pressed, fk, key_y, cfg)
        delta = couple_neighbours(delta, cfg.coupling, movable)
        upd = chunk_updates(delta, cfg.chunk, cfg.lookahead)
        flipped = (np.sign(upd) * np.sign(prev)) < 0
        upd = np.where(flipped, cfg.damping * upd, upd)
        upd[:, ~movable] = 0.0
        prev = np.where(upd != 0, upd, prev)
        per_step = np.repeat(upd, cfg.chunk, axis=0)[:T]  # (T, 10)
        tau[:, lat] += per_step
        if joint_range is not None:
            tau = np.clip(tau, joint_range[:, 0], joint_range[:, 1])
    return result
