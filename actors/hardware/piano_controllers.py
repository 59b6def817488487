"""Controllers that play the rig: the deployment baselines of the paper's comparison (digest §5).

* ``OpenLoop``: replay a joint-target trajectory indexed by time (π_sim open loop, refined τ*);
* ``SimPolicyClosedLoop``: run π_sim on the rig's own observations (encoders + MIDI key state), its delta
  actions applied to the measured joint angles as in simulation (π_sim closed loop);
* ``Hybrid``: a simulation runs beside the rig and the policy acts on *its* proprioception (the key state
  is the rig's MIDI); the rig receives the simulation's joint targets (hybrid execution).

The residual controller of Stage 2 lives with the learner (``learners/piano_residual.py``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dexray.actors.envs.piano import N_FINGER_JOINTS, PianoEnv, action_joints
from dexray.actors.hardware.piano_rig import RigView
from dexray.assets.piano.keyboard import NUM_KEYS
from dexray.assets.piano.scene import Scene
from dexray.assets.piano.songs import Song


class SongFrames:
    """The song's goal and finger-activity frames padded past the end, for lookahead observations."""

    def __init__(self, song: Song, lookahead: int):
        T, L = song.horizon, lookahead
        self.L = L
        self.goal = np.zeros((T + L + 1, NUM_KEYS), dtype=np.float32)
        self.goal[:T] = song.goal()
        self.fingers = np.zeros((T + L + 1, 10), dtype=np.float32)
        self.fingers[:T] = song.finger_keys() >= 0
        self.finger_keys = np.full((T + L + 1, 10), -1, dtype=np.int64)
        self.finger_keys[:T] = song.finger_keys()

    def window(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        return self.goal[t : t + self.L + 1].ravel(), self.fingers[t : t + self.L + 1].ravel()


def sim_observation(frames: SongFrames, view: RigView) -> np.ndarray:
    """The Piano-v0 observation (same layout and units) built from what the rig shows at step ``view.t``."""
    goal, fingers = frames.window(view.t)
    return np.concatenate([view.q, view.qd, view.wrist, view.keys.astype(np.float32), goal, fingers]).astype(
        np.float32
    )


class OpenLoop:
    """Replay ``trajectory`` (T, 30): the target for step t is row t, whatever the rig does."""

    def __init__(self, trajectory: np.ndarray, base: np.ndarray | None = None):
        self.trajectory = np.asarray(trajectory, dtype=float)
        self.base = base

    def reset(self, song: Song, view: RigView) -> None:
        if len(self.trajectory) < song.horizon:
            raise ValueError(f"trajectory has {len(self.trajectory)} steps, the song {song.horizon}")

    def act(self, view: RigView):
        return self.trajectory[view.t], None

    def observe(self, view: RigView, next_view: RigView) -> None:
        pass


class SimPolicyClosedLoop:
    """π_sim on the rig's observations: target = measured angles + the policy's delta (as in the env)."""

    def __init__(self, act_fn: Callable[[np.ndarray], np.ndarray], env_cfg: dict, scene: Scene):
        self.act_fn, self.cfg = act_fn, env_cfg
        self.joints = action_joints(env_cfg.get("action_fingers", "all"))
        self.scale = float(env_cfg.get("action_scale", 0.1))
        self.lo, self.hi = scene.finger_range[:, 0], scene.finger_range[:, 1]

    def reset(self, song: Song, view: RigView) -> None:
        self.frames = SongFrames(song, int(self.cfg.get("lookahead", 10)))

    def delta(self, obs: np.ndarray) -> np.ndarray:
        a = np.clip(np.asarray(self.act_fn(obs), dtype=float).reshape(-1), -1, 1) * self.scale
        d = np.zeros(N_FINGER_JOINTS)
        d[self.joints] = a
        return d

    def act(self, view: RigView):
        return np.clip(view.q + self.delta(sim_observation(self.frames, view)), self.lo, self.hi), None

    def observe(self, view: RigView, next_view: RigView) -> None:
        pass


class Hybrid:
    """Hybrid execution: the policy acts on a parallel simulation's proprioception and the rig's MIDI keys;
    the rig gets the simulation's servo targets (so the sim, not the rig, closes the proprioceptive loop)."""

    def __init__(self, act_fn: Callable[[np.ndarray], np.ndarray], env_kwargs: dict):
        self.act_fn = act_fn
        self.env = PianoEnv(**env_kwargs)
        self.scale = float(self.env.cfg["action_scale"])
        self.keys = self.env.obs_layout["keys"]

    def reset(self, song: Song, view: RigView) -> None:
        if song.name != self.env.song.name:
            raise ValueError(f"hybrid simulation plays {self.env.song.name!r}, the rig {song.name!r}")
        self.obs, _ = self.env.reset(seed=0)

    def act(self, view: RigView):
        obs = self.obs.copy()
        obs[self.keys] = view.keys
        a = np.clip(np.asarray(self.act_fn(obs), dtype=float).reshape(-1), -1, 1) * self.scale
        self.obs, *_ = self.env.step(a)
        return self.env.data.ctrl[self.env.scene.finger_ctrl].copy(), None

    def observe(self, view: RigView, next_view: RigView) -> None:
        pass
