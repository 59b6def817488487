"""dexray/Piano-v0: two DG-5F-layout hands play a song on an 88-key MuJoCo piano (HandelBot Stage 0).

One episode plays one song (``song=`` a song id or a ``.mid`` path) for its horizon at 10 Hz; each step holds
a delta joint-position command for 20 physics steps of 5 ms (the public code's 200 Hz). The wrists follow
the path scripted from the score (mean y / minimum x of the sounding notes, ``songs.wrist_path``); the
policy commands the fingers only.

Action (30,) rad in [−0.1, 0.1]: deltas for lateral, flex-1, flex-2 of thumb … pinky, right hand then left
(``action_fingers="index,middle,ring"``: only those fingers, 18 values, the others hold);
the servo target is the current joint position plus the delta (ManiSkill's delta mode, as the public code),
clipped to the joint range. The last joint of each finger is held at 1 rad.

Observation (float32), in this order (``PianoEnv.obs_layout`` gives the slices):
    finger_qpos 30, finger_qvel 30, wrist_xy 4 (right x, y, left x, y, relative to the home position),
    keys 88 (current activation), goal (L+1)·88 (frames t … t+L, zero past the end), fingers (L+1)·10
    (which fingers must press at frames t … t+L), with lookahead L = 10 (public code) → 1230 values.

Reward (the digest's form of RoboPianist's terms, HandelBot's 0.7 / 0.3 weights):
    r = coef_key·[0.7·mean_on g(1 − q/q_max) + 0.3·(1 − any wrong key active)]
        + coef_finger·mean_assigned tol(‖fingertip − key press point‖, (0, 1 cm), 10 cm)
        − min(1, coef_energy·Σ|τ·q̇|) − coef_action_l1·‖a / 0.1‖₁ / 30,
with g the gaussian tolerance RoboPianist uses (bounds (0, 0.05), margin 0.5; ``key_shaping="binary"`` gives
the public code's activation indicator; ``fingering_bounds`` / ``fingering_margin`` set the 1 cm / 10 cm).
The key and fingering terms lie in [0, 1] and the energy term in [−1, 0], so
r ∈ [−1 − coef_action_l1, coef_key + coef_finger] = [−1, 2] by default.

``stagger_start`` (vector env): a full reset starts env i at frame i·T/N of the song, so the envs are out of
step and every batch of a rollout worker covers the whole song instead of one window of it (Stage 0 training;
later episodes start at frame 0).

At the episode's end ``info["metrics"]`` holds the task metrics of the public code's evaluation: precision,
recall and F1 over the flattened (frame × key) matrices of activation vs goal, with zero_division = 1, overall
and for the left (keys 0–44) and right (45–87) halves, plus return, length and the mean reward terms.

Speed (``benchmark``; CPU time of one core, 16 envs, random actions, this project's 2-core machine): about
950–1000 env steps/s for the env and 750–840 in a rollout worker with the 3×256 PPO policy; 84 % of it is
inside ``mj_step`` (~46 µs per 5 ms physics step, 20 per env step). Where the cost is, and what was chosen:
  * resting keys: RoboPianist's preloaded stop keeps 88 limit rows in the solver every step (530 steps/s;
    750 with MuJoCo's constraint islands off). Keys rest on a spring balanced against gravity instead
    (``KeyParams.rest="balanced"``, the default; ``"limit"`` is RoboPianist's exact model): 1.8× faster.
  * contacts: collision detection plus contact rows are about a third of a step (1550 steps/s without
    contacts). Only the 10 distal phalanges collide, only with the keys (no key–key, finger–finger,
    hand–hand pairs). Explicit contact pairs and stripping the visual geoms were measured and not faster.
  * substeps: 20 × 5 ms is the public code's 200 Hz; 10 × 10 ms would give 1620 steps/s (not used).
  * the last finger joint is a rigid 1 rad bend, the wrists are two servoed slide joints, not arms; the 20
    physics steps of a control step run in one ``mj_step(nstep=20)`` call; Newton with ≤ 20 iterations
    (MuJoCo's 100 buy nothing here). MuJoCo's island sleeping was tried and rejected: a key held down by a
    finger fell asleep pressed and kept sounding after the finger left.

Importing this module registers ``dexray/Piano-v0`` (entry point ``PianoEnv``, vector entry point
``PianoVecEnv``); rollout workers reach it as ``"dexray.actors.envs.piano:dexray/Piano-v0"``.
"""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from dexray.actors.envs.vector import episode_info, scatter
from dexray.assets.piano import hands
from dexray.assets.piano.keyboard import NUM_KEYS, KeyParams, note_events
from dexray.assets.piano.scene import Scene, SceneParams, build_scene
from dexray.assets.piano.songs import Song, get_song, wrist_path
from dexray.cluster.errors import UserError

CONTROL_DT = 0.1
ACTION_SCALE = 0.1
N_FINGER_JOINTS = 30
LEFT_KEYS = 45  # the public code's evaluation: left = keys 0–44, right = 45–87
_VAM = 0.1  # dm_control tolerance value_at_margin
_GAUSS = np.sqrt(-2.0 * np.log(_VAM))


def tolerance(x: np.ndarray, lower: float, upper: float, margin: float) -> np.ndarray:
    """dm_control's gaussian ``tolerance``: 1 inside [lower, upper], 0.1 at ``margin`` outside it."""
    x = np.asarray(x, dtype=float)
    d = np.where(x < lower, lower - x, x - upper) / margin
    return np.where((x >= lower) & (x <= upper), 1.0, np.exp(-0.5 * (d * _GAUSS) ** 2))


def prf(tp: np.ndarray, fp: np.ndarray, fn: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Precision, recall, F1 from counts as sklearn's binary average with ``zero_division=1``."""
    tp, fp, fn = (np.asarray(v, dtype=float) for v in (tp, fp, fn))
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(tp + fp > 0, tp / (tp + fp), 1.0)
        r = np.where(tp + fn > 0, tp / (tp + fn), 1.0)
        f = np.where(2 * tp + fp + fn > 0, 2 * tp / (2 * tp + fp + fn), 1.0)
    return p, r, f


def episode_metrics(pressed: np.ndarray, goal: np.ndarray, split_key: int = LEFT_KEYS) -> dict[str, float]:
    """Precision / recall / F1 of a (T, 88) activation record against the (T, 88) goal, overall, by hand."""
    pressed, goal = np.asarray(pressed, bool), np.asarray(goal, bool)
    out = {}
    for name, sl in (("", slice(None)), ("_left", slice(0, split_key)), ("_right", slice(split_key, None))):
        a, g = pressed[:, sl], goal[:, sl]
        p, r, f = prf((a & g).sum(), (a & ~g).sum(), (~a & g).sum())
        out.update({f"precision{name}": float(p), f"recall{name}": float(r), f"f1{name}": float(f)})
    return out


class _PianoBatch:
    """N piano envs on one compiled model; the single env is N = 1, so both share every line."""

    def __init__(self, n: int, cfg: dict):
        self.n = n
        self.cfg = cfg
        self.song: Song = cfg["song"]
        self.scene: Scene = build_scene(cfg["scene_params"])
        self.model = self.scene.model
        self.datas = [mujoco.MjData(self.model) for _ in range(n)]
        self.nsub = int(round(CONTROL_DT / self.model.opt.timestep))
        if abs(self.nsub * self.model.opt.timestep - CONTROL_DT) > 1e-9:
            raise UserError(f"the physics timestep must divide {CONTROL_DT} s, not {self.model.opt.timestep}")
        sc, T, L = self.scene, self.song.horizon, cfg["lookahead"]
        self.T, self.L = T, L
        goal = self.song.goal()
        fk = self.song.finger_keys()
        self.goal = np.zeros((T + L + 1, NUM_KEYS), dtype=bool)
        self.goal[:T] = goal
        self.finger_key = np.full((T + L + 2, 10), -1, dtype=np.int64)
        self.finger_key[:T] = fk
        self.path = wrist_path(self.song, sc.layout)  # (T, 2, 2)
        self.press_points = sc.layout.press_points
        self.qmax = sc.layout.max_angle
        self.act_angle = sc.activation_angles
        self.lo, self.hi = sc.finger_range[:, 0], sc.finger_range[:, 1]
        self.t = np.zeros(n, dtype=np.int64)
        self.prev_act = np.zeros((n, NUM_KEYS), dtype=bool)
        self.obs_dim = 30 + 30 + 4 + NUM_KEYS + (L + 1) * NUM_KEYS + (L + 1) * 10
        self._acc_names = ("return", "key_press", "fingering", "energy", "false_positive_steps")
        self.acc = {k: np.zeros(n) for k in self._acc_names}
        self.counts = np.zeros((n, 3, 3))  # [env, (all, left, right), (tp, fp, fn)]
        self.history: list[list[np.ndarray]] = [[] for _ in range(n)]
        self.record = cfg.get("record", False)
        self.action_joints = action_joints(cfg["action_fingers"])

    # ---- state access
    def wrist_target(self, t: int) -> np.ndarray:
        return self.path[min(t + self.cfg["wrist_lead"], self.T - 1)]

    def key_state(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        q = self.datas[i].qpos[self.scene.key_qpos]
        return q, q >= self.act_angle

    def reset(self, idx, rngs, starts=None) -> np.ndarray:
        """Reset envs ``idx`` to frame 0, or to ``starts[j]`` (the wrists at that frame's path point)."""
        noise = self.cfg["reset_noise"]
        for j, i in enumerate(idx):
            d = self.datas[i]
            t0 = 0 if starts is None else int(starts[j])
            self.scene.reset_data(d, self.path[t0])
            if noise > 0:
                q = self.scene.finger_nominal + rngs[j].uniform(-noise, noise, N_FINGER_JOINTS)
                d.qpos[self.scene.finger_qpos] = np.clip(q, self.lo, self.hi)
                d.ctrl[self.scene.finger_ctrl] = d.qpos[self.scene.finger_qpos]
                mujoco.mj_forward(self.model, d)
            self.t[i] = t0
            self.prev_act[i] = False
            self.counts[i] = 0.0
            self.history[i] = []
            for v in self.acc.values():
                v[i] = 0.0
        return self.observe(idx)

    def observe(self, idx) -> np.ndarray:
        sc, L = self.scene, self.L
        out = np.zeros((len(idx), self.obs_dim), dtype=np.float32)
        for j, i in enumerate(idx):
            d, t = self.datas[i], int(self.t[i])
            wrist = d.qpos[sc.wrist_qpos.ravel()]
            _, act = self.key_state(i)
            fingers = self.finger_key[t : t + L + 1] >= 0
            out[j] = np.concatenate(
                [
                    d.qpos[sc.finger_qpos],
                    d.qvel[sc.finger_dof],
                    wrist,
                    act,
                    self.goal[t : t + L + 1].ravel(),
                    fingers.ravel(),
                ]
            )
        return out

    def step(self, actions: np.ndarray, idx=None):
        """Advance envs ``idx`` (default all) one control step.

        Returns obs, reward, terminated, truncated, metrics (None unless an episode ended) and extras.
        """
        sc, cfg = self.scene, self.cfg
        rows = np.arange(self.n) if idx is None else np.asarray(idx)
        a = np.asarray(actions, dtype=float).reshape(self.n, len(self.action_joints))[rows]
        a = np.clip(np.nan_to_num(a), -cfg["action_scale"], cfg["action_scale"])
        delta = np.zeros((len(rows), N_FINGER_JOINTS))
        delta[:, self.action_joints] = a
        rewards = np.zeros(len(rows))
        terms = {k: np.zeros(len(rows)) for k in ("key_press", "fingering", "energy")}
        wrong_any = np.zeros(len(rows), dtype=bool)
        events = []
        for j, i in enumerate(rows):
            d, t = self.datas[i], int(self.t[i])
            base = d.qpos[sc.finger_qpos] if cfg["delta_from"] == "qpos" else d.ctrl[sc.finger_ctrl]
            d.ctrl[sc.finger_ctrl] = np.clip(base + delta[j], self.lo, self.hi)
            d.ctrl[sc.wrist_ctrl.ravel()] = (self.wrist_target(t) - sc.home[:, :2]).ravel()
            mujoco.mj_step(self.model, d, nstep=self.nsub)
            q, act = self.key_state(i)
            goal = self.goal[t]
            # key press: 0.7 on the keys to sound, 0.3 for no wrong key
            if goal.any():
                if cfg["key_shaping"] == "binary":
                    on = act[goal].mean()
                else:
                    on = tolerance(1.0 - np.clip(q[goal] / self.qmax[goal], 0, 1), 0.0, 0.05, 0.5).mean()
            else:
                on = 0.0
            wrong = bool((act & ~goal).any())
            wrong_any[j] = wrong
            r_key = cfg["key_on"] * on + (1.0 - cfg["key_on"]) * (1.0 - wrong)
            fk = self.finger_key[t]
            assigned = np.flatnonzero(fk >= 0)
            if len(assigned):
                tips = d.site_xpos[sc.tip_sites[assigned]]
                dist = np.linalg.norm(tips - self.press_points[fk[assigned]], axis=1)
                r_finger = float(
                    tolerance(dist, 0.0, cfg["fingering_bounds"], cfg["fingering_margin"]).mean()
                )
            else:
                r_finger = 0.0
            power = np.abs(d.actuator_force[sc.finger_ctrl] * d.qvel[sc.finger_dof]).sum()
            energy = -min(1.0, cfg["coef_energy"] * power)
            r = cfg["coef_key"] * r_key + cfg["coef_finger"] * r_finger + energy
            if cfg["coef_action_l1"]:
                r -= cfg["coef_action_l1"] * np.abs(a[j] / cfg["action_scale"]).mean()
            rewards[j] = r
            terms["key_press"][j], terms["fingering"][j], terms["energy"][j] = r_key, r_finger, energy
            # task metrics
            c = self.counts[i]
            s = cfg["hand_split_key"]
            for h, sl in enumerate((slice(None), slice(0, s), slice(s, None))):
                ah, gh = act[sl], goal[sl]
                c[h] += ((ah & gh).sum(), (ah & ~gh).sum(), (~ah & gh).sum())
            self.acc["return"][i] += r
            self.acc["key_press"][i] += r_key
            self.acc["fingering"][i] += r_finger
            self.acc["energy"][i] += energy
            self.acc["false_positive_steps"][i] += wrong
            if self.record:
                self.history[i].append(act.copy())
                events.append(note_events(self.prev_act[i], act))
            self.prev_act[i] = act
            self.t[i] = t + 1
        steps = self.t[rows]
        truncated = steps >= self.T
        terminated = wrong_any & ~truncated if cfg["wrong_press_termination"] else np.zeros(len(rows), bool)
        done = truncated | terminated
        metrics = self._metrics(rows, done) if done.any() else None
        info = {"reward_terms": terms, "events": events}
        return self.observe(rows), rewards, terminated, truncated, metrics, info

    def _metrics(self, rows, done) -> dict[str, np.ndarray]:
        c = self.counts[rows]
        steps = np.maximum(self.t[rows], 1)
        m: dict[str, np.ndarray] = {}
        for h, name in enumerate(("", "_left", "_right")):
            p, r, f = prf(c[:, h, 0], c[:, h, 1], c[:, h, 2])
            m.update({f"f1{name}": f, f"precision{name}": p, f"recall{name}": r})
        m["return"] = self.acc["return"][rows].copy()
        m["length"] = self.t[rows].copy()
        for k in ("key_press", "fingering", "energy"):
            m[f"mean_{k}"] = self.acc[k][rows] / steps
        m["false_positive_rate"] = self.acc["false_positive_steps"][rows] / steps
        return {"mask": done, **m}


def _config(**kw) -> dict:
    song = get_song(kw.pop("song"))
    scene_params = kw.pop("scene_params")
    if scene_params is None:
        scene_params = SceneParams()
    elif isinstance(scene_params, dict):
        sp = dict(scene_params)
        if "keys" in sp and isinstance(sp["keys"], dict):
            sp["keys"] = KeyParams(**sp["keys"])
        if "hands" in sp and isinstance(sp["hands"], dict):
            sp["hands"] = replace(hands.HandParams(), **sp["hands"])
        known = {f.name for f in fields(SceneParams)}
        if set(sp) - known:
            raise UserError(f"unknown scene parameter(s) {sorted(set(sp) - known)}; known: {sorted(known)}")
        scene_params = SceneParams(**sp)
    if kw["key_shaping"] not in ("tolerance", "binary"):
        raise UserError(f"key_shaping must be 'tolerance' or 'binary', not {kw['key_shaping']!r}")
    if kw["delta_from"] not in ("qpos", "target"):
        raise UserError(f"delta_from must be 'qpos' or 'target', not {kw['delta_from']!r}")
    if int(kw["lookahead"]) < 0:
        raise UserError(f"lookahead must be >= 0, not {kw['lookahead']}")
    if not 0 <= kw["key_on"] <= 1:
        raise UserError(f"key_on must lie in [0, 1], not {kw['key_on']}")
    return {"song": song, "scene_params": scene_params, **kw, "lookahead": int(kw["lookahead"])}


_DEFAULTS = dict(
    lookahead=10,
    key_on=0.7,
    coef_key=1.0,
    coef_finger=1.0,
    coef_energy=5e-3,
    coef_action_l1=0.0,
    key_shaping="tolerance",
    action_scale=ACTION_SCALE,
    delta_from="qpos",
    wrist_lead=0,
    hand_split_key=LEFT_KEYS,
    reset_noise=0.0,
    wrong_press_termination=False,
    action_fingers="all",
    fingering_bounds=0.01,
    fingering_margin=0.1,
    stagger_start=False,
)


def action_joints(fingers: str = "all") -> np.ndarray:
    """Indices into the 30 finger joints that the action drives: ``"all"`` or a comma list of finger
    names (``"index,middle,ring"``: the three the public code plays with), for both hands, in the
    30-vector's order. The joints of the other fingers get a zero delta and hold where they are."""
    names = hands.FINGERS if fingers == "all" else tuple(f.strip() for f in str(fingers).split(","))
    bad = [f for f in names if f not in hands.FINGERS]
    if bad or not names:
        raise UserError(f"action_fingers must be 'all' or a comma list of {hands.FINGERS}, not {fingers!r}")
    keep = [
        3 * (5 * h + hands.FINGERS.index(f)) + j
        for h in range(2)
        for f in hands.FINGERS
        if f in names
        for j in range(3)
    ]
    return np.array(keep, dtype=np.int64)


def _spaces(cfg: dict, obs_dim: int) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    obs = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), dtype=np.float32)
    s = cfg["action_scale"]
    act = gym.spaces.Box(-s, s, (len(action_joints(cfg["action_fingers"])),), dtype=np.float32)
    return obs, act


def obs_layout(lookahead: int = 10) -> dict[str, slice]:
    """Slices of the observation vector by field."""
    sizes = [
        ("finger_qpos", 30),
        ("finger_qvel", 30),
        ("wrist_xy", 4),
        ("keys", NUM_KEYS),
        ("goal", (lookahead + 1) * NUM_KEYS),
        ("fingers", (lookahead + 1) * 10),
    ]
    out, i = {}, 0
    for name, n in sizes:
        out[name] = slice(i, i + n)
        i += n
    return out


class PianoEnv(gym.Env):
    """dexray/Piano-v0 (see the module doc). ``song`` is a song id or a .mid path.

    ``info`` every step: ``reward_terms`` (key_press, fingering, energy), ``note_on`` / ``note_off`` (MIDI
    numbers of the keys that changed); at the end ``metrics``. ``activation_history`` is the episode's
    (t, 88) activation record, ``goal`` the song's (T, 88) goal.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        song: str | Song = "twinkle",
        scene_params: SceneParams | dict | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 360,
        camera: str = "player",
        **kwargs,
    ):
        unknown = set(kwargs) - set(_DEFAULTS)
        if unknown:
            raise UserError(f"unknown Piano-v0 option(s) {sorted(unknown)}; known: {sorted(_DEFAULTS)}")
        self.cfg = _config(song=song, scene_params=scene_params, **{**_DEFAULTS, **kwargs}, record=True)
        self._batch = _PianoBatch(1, self.cfg)
        self.observation_space, self.action_space = _spaces(self.cfg, self._batch.obs_dim)
        if render_mode not in (None, "rgb_array"):
            raise UserError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
        self.render_mode, self.width, self.height, self.camera = render_mode, width, height, camera
        self._renderer = None
        self.obs_layout = obs_layout(self.cfg["lookahead"])

    @property
    def song(self) -> Song:
        return self.cfg["song"]

    @property
    def scene(self) -> Scene:
        return self._batch.scene

    @property
    def data(self) -> mujoco.MjData:
        return self._batch.datas[0]

    @property
    def t(self) -> int:
        return int(self._batch.t[0])

    @property
    def goal(self) -> np.ndarray:
        return self._batch.goal[: self._batch.T]

    @property
    def activation_history(self) -> np.ndarray:
        h = self._batch.history[0]
        return np.array(h, dtype=bool).reshape(len(h), NUM_KEYS)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        return self._batch.reset([0], [self.np_random])[0], {}

    def step(self, action):
        obs, r, term, trunc, metrics, extra = self._batch.step(np.asarray(action).reshape(1, -1))
        on, off = extra["events"][0]
        info: dict[str, Any] = {
            "reward_terms": {k: float(v[0]) for k, v in extra["reward_terms"].items()},
            "note_on": on,
            "note_off": off,
        }
        if metrics is not None:
            info["metrics"] = {k: np.asarray(v[0]).item() for k, v in metrics.items() if k != "mask"}
        return obs[0], float(r[0]), bool(term[0]), bool(trunc[0]), info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.scene.model, self.height, self.width)
        self._renderer.update_scene(self.data, camera=self.camera)
        self._colour_keys()
        return self._renderer.render()

    def _colour_keys(self) -> None:
        """HandelBot's key colours on the rendered frame: green correct, red wrong, yellow missed."""
        sc, scn = self.scene, self._renderer.scene
        _, act = self._batch.key_state(0)
        goal = self._batch.goal[max(self.t - 1, 0)] if self.t > 0 else np.zeros(NUM_KEYS, dtype=bool)
        colours = {
            (True, True): (0.1, 0.8, 0.1, 1),
            (True, False): (0.9, 0.1, 0.1, 1),
            (False, True): (0.95, 0.85, 0.1, 1),
        }
        key_geoms = {int(sc.model.geom(f"key_geom_{k}").id): k for k in range(NUM_KEYS)}
        for i in range(scn.ngeom):
            g = scn.geoms[i]
            k = key_geoms.get(int(g.objid)) if g.objtype == mujoco.mjtObj.mjOBJ_GEOM else None
            if k is not None and (act[k] or goal[k]):
                g.rgba[:] = colours[(bool(act[k]), bool(goal[k]))]

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class PianoVecEnv(VectorEnv):
    """N Piano-v0 envs on one compiled model, stepped in a loop; next-step or same-step autoreset.

    Episodes are deterministic (``reset_noise=0``), so all sub-envs of one song run in lockstep unless the
    policy samples; ``info["metrics"]`` (masked by ``info["_metrics"]``) reports finished episodes, under
    ``info["final_info"]`` in same-step mode next to ``info["final_obs"]``.
    """

    def __init__(
        self,
        num_envs: int = 1,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        song: str | Song = "twinkle",
        scene_params: SceneParams | dict | None = None,
        render_mode: str | None = None,
        **kwargs,
    ):
        unknown = set(kwargs) - set(_DEFAULTS)
        if unknown:
            raise UserError(f"unknown Piano-v0 option(s) {sorted(unknown)}; known: {sorted(_DEFAULTS)}")
        self.cfg = _config(song=song, scene_params=scene_params, **{**_DEFAULTS, **kwargs}, record=False)
        self.num_envs = int(num_envs)
        self._batch = _PianoBatch(self.num_envs, self.cfg)
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        if self.autoreset_mode == AutoresetMode.DISABLED:
            raise UserError("PianoVecEnv supports the next-step and same-step autoreset modes")
        self.metadata = {"autoreset_mode": self.autoreset_mode, "render_modes": []}
        self.render_mode = None
        self.single_observation_space, self.single_action_space = _spaces(self.cfg, self._batch.obs_dim)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs = [np.random.default_rng() for _ in range(self.num_envs)]
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._obs = np.zeros((self.num_envs, self._batch.obs_dim), dtype=np.float32)
        self.obs_layout = obs_layout(self.cfg["lookahead"])

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        ids = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            for i in ids:
                self._rngs[i] = np.random.default_rng(seeds[i])
        # a full reset with ``stagger_start`` spreads the envs' first episodes over the song (env i starts
        # at frame i·T/N), so every batch of T steps covers the whole song rather than one window of it
        starts = None
        if mask is None and self.cfg["stagger_start"]:
            starts = [i * self._batch.T // self.num_envs for i in ids]
        self._obs[ids] = self._batch.reset(ids, [self._rngs[i] for i in ids], starts)
        self._needs_reset[ids] = False
        return self._obs.copy(), {}

    def step(self, actions):
        b, n = self._batch, self.num_envs
        actions = np.asarray(actions, dtype=float).reshape(n, self.single_action_space.shape[0])
        reward, terminated, truncated = np.zeros(n), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        metrics = None
        reset_ids = np.flatnonzero(self._needs_reset)
        live = np.flatnonzero(~self._needs_reset)
        if len(reset_ids):  # next-step autoreset: envs that finished last step reset now
            self._obs[reset_ids] = b.reset(reset_ids, [self._rngs[i] for i in reset_ids])
        if len(live):
            obs, reward[live], terminated[live], truncated[live], sub, _ = b.step(actions, live)
            self._obs[live] = obs
            if sub is not None:
                metrics = {k: scatter(v, live, n) for k, v in sub.items()}
        done = terminated | truncated
        info = episode_info(
            metrics, self._obs, self.autoreset_mode, lambda ids: b.reset(ids, [self._rngs[i] for i in ids])
        )
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._needs_reset = done.copy()
        return self._obs.copy(), reward, terminated, truncated, info

    def close_extras(self, **kwargs):
        pass


# ------------------------------------------------------------------------------------------ scripted pianist


class ScriptedPianist:
    """A privileged controller that plays the score through the action interface (tests, baselines).

    Per finger: aim the lateral joint at the key it plays now or within ``approach`` frames, rest the
    fingertip on that key (``ready_depth`` into it, not sounding) until the note starts, press
    ``press_depth`` into it while the note sounds, and hover otherwise. It reads the env's song, time and
    wrist target rather than the observation.
    """

    def __init__(
        self,
        scene: Scene,
        song: Song,
        ready_depth: float = 0.0025,
        press_depth: float = 0.0085,
        approach: int = 3,
    ):
        self.scene, self.song, self.approach = scene, song, approach
        lay = scene.layout
        self.fk = np.full((song.horizon + approach + 1, 10), -1, dtype=np.int64)
        self.fk[: song.horizon] = song.finger_keys()
        self.path = wrist_path(song, lay)
        wrist_z = scene.home[0, 2]
        top = np.array([lay.white_top_z, lay.black_top_z])
        self.base_y, self.yaw, self.reach = np.zeros(10), np.zeros(10), np.zeros(10)
        self.flex = np.zeros((10, 2, 2))  # [finger, (white, black), (ready, press)]
        for fid in range(10):
            side, finger = hands.finger_of(fid)
            sgn = 1.0 if side == "right" else -1.0
            b, yaw = hands._base(finger)
            nom = hands.nominal_pose(finger)
            tip = hands.planar_tip(finger, 0.0, nom["flex1"], nom["flex2"])
            self.base_y[fid], self.yaw[fid] = sgn * b[1], sgn * yaw
            self.reach[fid] = np.hypot(*(tip - b)[:2])
            for c in range(2):
                for k, depth in enumerate((ready_depth, press_depth)):
                    self.flex[fid, c, k] = self._flex_for_height(
                        finger, nom["flex2"], top[c] - depth - wrist_z
                    )

    @staticmethod
    def _flex_for_height(finger: str, flex2: float, dz: float) -> float:
        """flex-1 angle that puts the fingertip ``dz`` above the wrist (bisection on the planar chain)."""
        lo, hi = 0.0, 1.5
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if hands.planar_tip(finger, 0.0, mid, flex2)[2] > dz else (lo, mid)
        return 0.5 * (lo + hi)

    def targets(self, data: mujoco.MjData, t: int, wrist_lead: int = 0) -> np.ndarray:
        """Joint-position targets (30,) for step t."""
        sc = self.scene
        target = sc.finger_nominal.copy()
        wrist = self.path[min(t + wrist_lead, self.song.horizon - 1)]
        window = self.fk[t : t + self.approach + 1]
        for fid in range(10):
            now = window[0, fid]
            upcoming = window[1:, fid][window[1:, fid] >= 0]
            key = now if now >= 0 else (upcoming[0] if len(upcoming) else -1)
            if key < 0:
                continue
            dy = sc.layout.key_y[key] - (wrist[fid // 5, 1] + self.base_y[fid])
            lateral = np.arcsin(np.clip(dy / self.reach[fid], -1, 1)) - self.yaw[fid]
            flex = self.flex[fid, int(sc.layout.black[key]), int(now >= 0)]
            target[3 * fid : 3 * fid + 2] = (lateral, flex)
        return np.clip(target, sc.finger_range[:, 0], sc.finger_range[:, 1])

    def __call__(self, env: PianoEnv) -> np.ndarray:
        q = env.data.qpos[env.scene.finger_qpos]
        s = env.cfg["action_scale"]
        delta = np.clip(self.targets(env.data, env.t, env.cfg["wrist_lead"]) - q, -s, s)
        return delta[env._batch.action_joints]


# ------------------------------------------------------------------------------------------------ benchmark


def benchmark(num_envs: int = 8, steps: int = 320, song: str = "twinkle", seed: int = 0, **kwargs) -> dict:
    """Env steps per second of ``PianoVecEnv`` under random actions on this core (one process)."""
    import time

    env = PianoVecEnv(num_envs, song=song, **kwargs)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    acts = rng.uniform(-ACTION_SCALE, ACTION_SCALE, (steps, num_envs, N_FINGER_JOINTS))
    t0 = time.perf_counter()
    for k in range(steps):
        env.step(acts[k])
    dt = time.perf_counter() - t0
    return {"env_steps_per_s": steps * num_envs / dt, "physics_steps_per_s": steps * num_envs * 20 / dt}
