"""HandelBot Stage 2 on the rig side: the residual policy, its observation, guided noise and the MIDI reward.

ŝ_t = s*_t + π_res(o_t) (digest §1.5): the residual moves the lateral, flex-1 and flex-2 joints of index,
middle and ring (the public code's 9 joints per hand, 18 here), bounded by ``bound`` (tanh × bound). The
learner is TD3 (``learners/td3.py``) in a Ray actor; this module is what the rig actor runs.

Observation o_t (compact, 91 values, for cheap CPU updates; the public code feeds the same information as
raw 88-key vectors): the base target s*_t of the 18 joints relative to the nominal pose, the measured angles
relative to s*_t, which of the six fingers play at frames t … t+L (L = 3), and for each finger the MIDI
state of its target key and the two keys either side (from the last step's note events), plus the phase
t / T. Reward: the key-press reward computed from MIDI alone, 0.7·mean(target keys sound) +
0.3·(no other key sounds).

Exploration: ε ~ N(0, σ²) per joint (σ annealed), and with probability ``guided_prob`` per step the sign of
each lateral joint's ε is set to the sign of Δ_t, the Stage-1 directional error of that finger at step t
from the previous episode's MIDI (windowed as Stage 1's chunk update), so noise on the lateral joints points
towards the key the finger should press; a = μ(o) + clip(ε̂, −clip, clip), clipped to [−1, 1].
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dexray.actors.envs.piano import N_FINGER_JOINTS, action_joints
from dexray.actors.hardware.piano_rig import RigView
from dexray.assets.piano.keyboard import NUM_KEYS
from dexray.assets.piano.songs import Song
from dexray.learners.piano_refinement import RefinementConfig, chunk_updates, directional_errors

RESIDUAL_FINGERS = "index,middle,ring"
PLAYING_FINGERS = np.array([1, 2, 3, 6, 7, 8])  # finger ids of index, middle, ring, right then left
KEY_WINDOW = (-2, -1, 0, 1, 2)


@dataclass
class ResidualConfig:
    bound: tuple[float, float, float] = (0.1, 0.15, 0.15)  # rad: lateral, flex-1, flex-2
    lookahead: int = 3
    noise_start: float = 0.2  # σ in normalised action units at the start …
    noise_end: float = 0.05  # … annealed linearly to this over noise_anneal_steps rig steps
    noise_anneal_steps: int = 8000
    noise_clip: float = 0.5  # the paper's clip(ε̂, −0.5, 0.5)
    guided_prob: float = 0.5
    key_on: float = 0.7


def residual_joints() -> np.ndarray:
    """The 18 joint columns (of 30) the residual drives."""
    return action_joints(RESIDUAL_FINGERS)


def obs_dim(cfg: ResidualConfig) -> int:
    return 18 + 18 + (cfg.lookahead + 1) * 6 + 6 * len(KEY_WINDOW) + 1


def key_reward(keys: np.ndarray, goal: np.ndarray, key_on: float = 0.7) -> float:
    """HandelBot's key-press reward from the key state alone (binary, as the public code on the robot)."""
    keys, goal = np.asarray(keys, bool), np.asarray(goal, bool)
    on = float(keys[goal].mean()) if goal.any() else 0.0
    return key_on * on + (1.0 - key_on) * float(not (keys & ~goal).any())


def guided_noise(
    eps: np.ndarray, direction: np.ndarray, prob: float, rng: np.random.Generator
) -> tuple[np.ndarray, bool]:
    """Flip each playing finger's lateral noise to ``sign(direction[f])`` with probability ``prob``.

    ``eps`` (18,) in residual-joint order (lateral is every third), ``direction`` (10,) per finger id.
    """
    if prob <= 0 or rng.random() >= prob:
        return eps, False
    out = eps.copy()
    d = np.sign(direction[PLAYING_FINGERS])
    lat = np.arange(6) * 3
    out[lat] = np.where(d != 0, d * np.abs(eps[lat]), eps[lat])
    return out, True


def episode_directions(pressed: np.ndarray, song: Song, key_y: np.ndarray) -> np.ndarray:
    """(T, 10) Stage-1 directional errors of an episode, windowed like Stage 1's chunk update (signs)."""
    cfg = RefinementConfig()
    raw = directional_errors(pressed, song.finger_keys(), key_y, cfg)
    per_chunk = chunk_updates(raw, cfg.chunk, cfg.lookahead)
    return np.sign(np.repeat(per_chunk, cfg.chunk, axis=0)[: song.horizon])


class ResidualObservation:
    """Builds o_t (module doc) for one song and base trajectory."""

    def __init__(self, song: Song, base: np.ndarray, nominal: np.ndarray, cfg: ResidualConfig):
        self.T, self.L = song.horizon, cfg.lookahead
        self.joints = residual_joints()
        self.base = np.asarray(base, dtype=float)
        self.nominal = nominal[self.joints]
        fk = song.finger_keys()
        pad = np.full((self.L + 1, 10), -1, dtype=np.int64)
        self.fk = np.concatenate([fk, pad])
        self.playing = (self.fk[:, PLAYING_FINGERS] >= 0).astype(np.float32)
        # the key each playing finger is about: its note now, else its next within the lookahead
        aim = np.full((self.T + 1, 6), -1, dtype=np.int64)
        for t in range(self.T + 1):
            window = self.fk[t : t + self.L + 1, PLAYING_FINGERS]
            for j in range(6):
                hit = window[:, j][window[:, j] >= 0]
                aim[t, j] = hit[0] if len(hit) else -1
        self.aim = aim

    def __call__(self, t: int, view: RigView) -> np.ndarray:
        t = min(t, self.T - 1)
        b = self.base[t, self.joints]
        aim = self.aim[t]
        idx = np.clip(aim[:, None] + np.array(KEY_WINDOW)[None], 0, NUM_KEYS - 1)
        around = np.where(aim[:, None] >= 0, view.keys[idx], False).astype(np.float32)
        return np.concatenate(
            [
                b - self.nominal,
                view.q[self.joints] - b,
                self.playing[t : t + self.L + 1].ravel(),
                around.ravel(),
                [t / self.T],
            ]
        ).astype(np.float32)


class ResidualController:
    """The rig actor's controller: base trajectory + bounded residual, exploring, collecting transitions.

    ``actor(obs) -> a`` in [−1, 1]^18 (None: zero residual); ``sigma`` > 0 adds (guided) noise of that std;
    ``directions`` (T, 10) feed the guided noise; ``sink(chunk)`` receives every ``sink_every`` transitions
    as they happen (the rig actor streams them to the learner).
    """

    def __init__(
        self,
        base: np.ndarray,
        nominal: np.ndarray,
        joint_range: np.ndarray,
        cfg: ResidualConfig,
        actor: Callable[[np.ndarray], np.ndarray] | None = None,
        sigma: float = 0.0,
        directions: np.ndarray | None = None,
        seed: int = 0,
        sink: Callable[[tuple[np.ndarray, ...]], None] | None = None,
        sink_every: int = 32,
    ):
        self.base = np.asarray(base, dtype=float)
        self.nominal, self.cfg, self.actor = nominal, cfg, actor
        self.lo, self.hi = joint_range[:, 0], joint_range[:, 1]
        self.sigma, self.directions = sigma, directions
        self.rng = np.random.default_rng(seed)
        self.sink, self.sink_every, self.sent = sink, sink_every, 0
        self.joints = residual_joints()
        self.scale = np.tile(np.asarray(cfg.bound, dtype=float), 6)
        self.guided_steps = 0

    def reset(self, song: Song, view: RigView) -> None:
        self.song = song
        self.goal = song.goal()
        self.obs_fn = ResidualObservation(song, self.base, self.nominal, self.cfg)
        self.obs, self.actions, self.rewards, self.next_obs = [], [], [], []
        self._o = self.obs_fn(0, view)

    def act(self, view: RigView):
        t = view.t
        a = np.zeros(18) if self.actor is None else np.asarray(self.actor(self._o), dtype=float).reshape(18)
        if self.sigma > 0:
            eps = self.rng.normal(0.0, self.sigma, 18)
            d = self.directions[t] if self.directions is not None else np.zeros(10)
            eps, guided = guided_noise(eps, d, self.cfg.guided_prob, self.rng)
            self.guided_steps += int(guided)
            a = a + np.clip(eps, -self.cfg.noise_clip, self.cfg.noise_clip)
        a = np.clip(a, -1.0, 1.0)
        self._a = a
        fingers = self.base[t].copy()
        fingers[self.joints] += a * self.scale
        return np.clip(fingers, self.lo, self.hi), self.base[t]

    def observe(self, view: RigView, next_view: RigView) -> None:
        t = view.t
        r = key_reward(next_view.keys, self.goal[t], self.cfg.key_on)
        o2 = self.obs_fn(t + 1, next_view)
        self.obs.append(self._o)
        self.actions.append(self._a.astype(np.float32))
        self.rewards.append(r)
        self.next_obs.append(o2)
        self._o = o2
        if self.sink is not None and (
            len(self.rewards) - self.sent >= self.sink_every or t + 1 == self.song.horizon
        ):
            self.sink(self.transitions(self.sent))
            self.sent = len(self.rewards)

    def transitions(self, start: int = 0) -> tuple[np.ndarray, ...]:
        """(obs, actions, rewards, next_obs, terminated) from transition ``start`` on; the horizon is a time
        limit, not a terminal state (the public code bootstraps at the end, "always")."""
        n = len(self.rewards) - start
        return (
            np.asarray(self.obs[start:], np.float32).reshape(n, -1),
            np.asarray(self.actions[start:], np.float32).reshape(n, 18),
            np.asarray(self.rewards[start:], np.float32),
            np.asarray(self.next_obs[start:], np.float32).reshape(n, -1),
            np.zeros(n, bool),
        )


def numpy_actor(weights: dict[str, np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
    """The TD3 actor (``DeterministicActor``: ReLU MLP, tanh output) from its state dict, in numpy."""
    names = sorted(
        {k.rsplit(".", 1)[0] for k in weights if k.endswith(".weight")}, key=lambda n: int(n.split(".")[-1])
    )
    layers = [(np.asarray(weights[f"{n}.weight"]).T, np.asarray(weights[f"{n}.bias"])) for n in names]

    def act(obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        for i, (w, b) in enumerate(layers):
            x = x @ w + b
            if i < len(layers) - 1:
                x = np.maximum(x, 0.0)
        return np.tanh(x)

    return act


def expand(residual18: np.ndarray) -> np.ndarray:
    out = np.zeros(N_FINGER_JOINTS)
    out[residual_joints()] = residual18
    return out
