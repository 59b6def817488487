"""`dexray/G1PlacePickVision-v0`: the teacher task seen through the G1's head camera, for the student.

`G1VisionEnv` wraps `G1PlacePickEnv(obs_mode="dict")` (``env.base``) and adds ``obs["rgb"]``, a uint8
[H, W, 3] frame of ``head_camera`` rendered offscreen by one `FrameRenderer` per env (reused; shadows
and multisampling are off in the scene model). Action space, reward, termination and info are the base
env's; ``proprio`` and ``privileged`` are too (the privileged part is there for the teacher, who labels
every step of DAgger; the student must not read it). `teacher_obs(obs)` builds the teacher's input.

Visual domain randomisation (`g1_visual_dr`, per episode from the seed passed to `reset`, on its own
generator so the base env draws exactly what it draws alone) is applied to the model before the base
env's reset; the per-frame image augmentation when a frame is emitted.

Camera latency (the digest's "simulated transmission delays"): the frame of step t shows the scene
`L` seconds before the end of that step, L quantised to the controller period (0.02 s): L = D policy
steps + s periods. The frame is rendered inside the WBC loop of the step that holds that instant (a hook
in the base env's control loop), then held for D steps, so one frame is rendered per policy step
whatever the latency. At reset the reset state's frame stands in for the frames before the episode. L
is `latency_s` (nominal 0.06 s: a 30 fps camera's exposure, USB transfer and the bus) unless the
latency category is randomised, then U over `latency_range_s` = [0, 0.16] s per episode (0–8 periods,
up to 1.6 policy steps).

Rendering cost (`dexray bench g1-render`): on Mesa's llvmpipe a head-camera frame costs nearly the
same at 48, 64 or 96 px (≈4.3, 4.7, 6.3 ms of CPU), because the vertex work of the scene's ~75 geoms
dominates; so the primitives are tessellated with 16 slices and 8 stacks instead of MuJoCo's 28/16
(`tessellation`: ≈1.4× fewer CPU seconds per frame, a mean change of 0.15 grey levels at 64 px);
MuJoCo's default shadows and multisampling cost ≈180 ms. The image size is then the student's cost more
than the renderer's: 64 px by default, where the circulating objects are 5 px wide from the stand pose
(4 at 48 px, 7 at 96 px, whose 2.25× pixels the CNN pays for, with ≈10% fewer env steps/s).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, fields
from typing import Any

import gymnasium as gym
import numpy as np

from dexray.actors.envs.g1_placepick import G1PlacePickConfig, G1PlacePickEnv
from dexray.actors.envs.g1_visual_dr import (
    RIG_LOOK,
    VisualDRConfig,
    VisualRandomizer,
    augment,
    sample_image_params,
)
from dexray.assets.g1.robot import HEAD_CAMERA
from dexray.cluster.errors import UserError

ENV_ID = "dexray/G1PlacePickVision-v0"
DEFAULT_IMAGE_SIZE = 64
_SEED_SALT = 0x56495331  # the DR generator's stream, apart from the base env's


@dataclass(frozen=True)
class VisionConfig:
    """The student's camera: square image size, camera, latency and visual randomisation."""

    image_size: int = DEFAULT_IMAGE_SIZE
    camera: str = HEAD_CAMERA
    latency_s: float = 0.06  # nominal (latency not randomised)
    latency_range_s: tuple[float, float] = (0.0, 0.16)  # per episode when dr.latency
    tessellation: tuple[int, int] = (16, 8)  # MuJoCo's quality numslices/numstacks (its default 28/16)
    dr: VisualDRConfig = field(default_factory=VisualDRConfig)

    @classmethod
    def from_any(cls, v: VisionConfig | dict | None) -> VisionConfig:
        if v is None:
            return cls()
        if isinstance(v, cls):
            return v
        if not isinstance(v, dict):
            raise UserError(f"vision options must be a dict or VisionConfig, not {type(v).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(v) - known)
        if unknown:
            raise UserError(f"unknown vision option(s) {unknown}; known: {sorted(known)}")
        kw = dict(v)
        if "dr" in kw:
            kw["dr"] = VisualDRConfig.from_dict(kw["dr"])
        for key in ("latency_range_s", "tessellation"):
            if key in kw:
                kw[key] = tuple(kw[key])
        cfg = cls(**kw)
        cfg.validate()
        return cfg

    def validate(self) -> None:
        if not 8 <= int(self.image_size) <= 640:
            raise UserError(f"image_size must be 8–640 px, not {self.image_size}")
        lo, hi = self.latency_range_s
        if not 0.0 <= lo <= hi or self.latency_s < 0.0:
            raise UserError(
                f"latencies must be ≥ 0 with lo ≤ hi, not {self.latency_s}, {self.latency_range_s}"
            )


def teacher_obs(obs: dict) -> np.ndarray:
    """The teacher's observation (proprio ‖ privileged) of one obs or a batch [B, ...]."""
    return np.concatenate([np.asarray(obs["proprio"]), np.asarray(obs["privileged"])], axis=-1)


class G1VisionEnv(gym.Env):
    """The vision env (module docstring): {"rgb", "proprio", "privileged"} observations."""

    metadata = G1PlacePickEnv.metadata

    def __init__(self, vision: VisionConfig | dict | None = None, render_mode: str | None = None, **kwargs):
        self.vision = VisionConfig.from_any(vision)
        self.vision.validate()
        if kwargs.setdefault("obs_mode", "dict") != "dict":
            raise UserError(f"{ENV_ID} observes with obs_mode 'dict', not {kwargs['obs_mode']!r}")
        self.base = G1PlacePickEnv(render_mode=render_mode, **kwargs)
        self.render_mode = render_mode
        self.model, self.data = self.base.model, self.base.data
        self.dr = VisualRandomizer(self.model, self.vision.dr, self.vision.camera)
        self.control_dt = self.base.wbc.control_dt
        self.n_control = self.base.n_control
        n = int(self.vision.image_size)
        self.action_space = self.base.action_space
        self.observation_space = gym.spaces.Dict(
            {"rgb": gym.spaces.Box(0, 255, (n, n, 3), dtype=np.uint8), **self.base.observation_space.spaces}
        )
        self._renderer = None
        self._rng = np.random.default_rng()
        self._frames: deque = deque(maxlen=1)
        self.dr_params: dict = {}
        self.latency_periods = 0

    @property
    def cfg(self) -> G1PlacePickConfig:
        return self.base.cfg

    # -- camera ----------------------------------------------------------------------------------------
    def render_camera(self) -> np.ndarray:
        """The head camera's raw frame now (no augmentation)."""
        if self._renderer is None:
            from dexray.assets.g1.render import FrameRenderer

            n = int(self.vision.image_size)
            q = self.model.vis.quality  # read when the renderer's context is made
            q.numslices, q.numstacks = (int(v) for v in self.vision.tessellation)
            self._renderer = FrameRenderer(self.model, n, n)
        return self._renderer.render(self.data, self.vision.camera)

    def _draw_latency(self) -> int:
        v, dr = self.vision, self.vision.dr
        if dr.look == "rig" and dr.latency:
            seconds = RIG_LOOK["latency_s"]
        elif dr.latency:
            lo, hi = (round(s / self.control_dt) for s in v.latency_range_s)
            return int(self._rng.integers(lo, hi + 1))
        else:
            seconds = v.latency_s
        return round(seconds / self.control_dt)

    def _hook(self, i: int) -> None:
        if i == self._render_at:
            self._step_frame = self.render_camera()

    def _emit(self) -> np.ndarray:
        frame = self._frames[0]  # the oldest held: D steps back
        if not self.vision.dr.image:
            return frame.copy()
        return augment(frame, sample_image_params(self._rng, self.vision.dr, 1), self._rng)

    # -- gym API ---------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng([int(seed), _SEED_SALT])
        self.dr_params = self.dr.apply(self._rng)
        self.latency_periods = self._draw_latency()
        delay, sub = divmod(self.latency_periods, self.n_control)
        self._render_at = self.n_control - 1 - sub
        obs, info = self.base.reset(seed=seed, options=options)
        self._frames = deque([self.render_camera()] * (delay + 1), maxlen=delay + 1)
        return {"rgb": self._emit(), **obs}, info

    def step(self, action):
        self._step_frame = None
        self.base.control_hook = self._hook
        try:
            obs, reward, terminated, truncated, info = self.base.step(action)
        finally:
            self.base.control_hook = None
        self._frames.append(self._step_frame if self._step_frame is not None else self.render_camera())
        return {"rgb": self._emit(), **obs}, reward, terminated, truncated, info

    @property
    def latency_s(self) -> float:
        return self.latency_periods * self.control_dt

    def render(self):
        return self.base.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.base.close()


def G1VisionVecEnv(num_envs: int, autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP, **kwargs):
    """N vision envs in one process (a SyncVectorEnv; each renders with its own context)."""
    kwargs.pop("max_episode_steps", None)
    VisionConfig.from_any(kwargs.get("vision"))  # bad options fail here, once
    return gym.vector.SyncVectorEnv(
        [lambda: G1VisionEnv(**kwargs) for _ in range(int(num_envs))], autoreset_mode=autoreset_mode
    )


__all__ = [
    "DEFAULT_IMAGE_SIZE",
    "ENV_ID",
    "G1VisionEnv",
    "G1VisionVecEnv",
    "VisionConfig",
    "teacher_obs",
]
