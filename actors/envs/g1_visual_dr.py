"""Visual domain randomisation of the G1 scene for the student (VIRAL's randomisation tables, digest §3).

`VisualRandomizer(model)` remembers the model's nominal look and, once per episode, `apply(rng)` restores
it and redraws the randomised categories *in place* (no recompiling; rendering reads the model every
frame). Apply it before the env's reset: table sizes take effect at `mj_resetData`, where MuJoCo computes
the poses of static bodies' geoms (as the env's table heights do). `augment(frames, params)` is the
per-frame image augmentation, in numpy. Every draw comes from the generator passed in, so a seed fixes
an episode's look; all categories are always drawn (then only the enabled ones are applied), so leaving
one out does not change what the others draw for a seed.

Categories and ranges (VIRAL gives brightness, contrast, camera position, table height and dome-light
intensity; the rest is dexray's choice, as §8.4 asks):

=============  ==========================================================================================
image          per frame: brightness +U(-0.2, 0.2), contrast ×U(0.8, 1.2) about the mean luma,
               saturation ×U(0.8, 1.2), hue rotation U(-0.05, 0.05) of the colour circle (±18°, in YIQ),
               Gaussian blur σ U(0, 0.8) px on half of the frames (3-tap), Gaussian noise σ U(0, 0.02)
               (values in [0, 1]).
extrinsics     head camera position +U(-0.02, 0.02) m per axis (in its torso mount frame) and rotation
               U(-2°, 2°) about each camera axis (roll about the optical axis, pitch, yaw), applied to the
               nominal cam_pos/cam_quat each episode.
latency        camera latency U(0, 0.16) s per episode, in 0.02 s controller periods (nominal 0.06 s when
               off): drawn and applied by the vision env (`g1_vision.VisionConfig`).
lighting       "dome" intensity I ~ U(500, 2000) mapped to a gain I/1000 on the nominal diffuse and
               specular of the scene's lights and the headlight (1000 is Isaac Sim's default dome
               intensity, so the nominal scene is I = 1000); ambient ×gain×U(0.7, 1.3); colour temperature
               U(3000, 8000) K as an RGB tint relative to 6500 K; per light gain ×U(0.8, 1.2) and direction
               x/y ±0.15. VIRAL's dome presets (indoor, clear, cloudy, night, studio) are spanned by the
               intensity × temperature × ambient draws. Shadows stay off (their cost, DESIGN.md), so
               "shadow patterns" are not varied.
material       colours (HSV draws) of the floor (tint of its checker texture, ≤ 1), each table top
               ("tablecloth") and its legs, the tray, each object, and the robot (a tint of its nominal
               colours, one for the links and one for the hands); floor material specular U(0.1, 0.8),
               shininess U(0.1, 0.9) (the only material in the scene; geoms without one have no per-geom
               specular in MuJoCo). Floor reflectance stays 0 by default (`floor_reflectance`): a
               reflective floor renders the scene twice (≈1.8× the CPU per frame, measured).
table          table depth U(0.60, 0.70) m, width U(1.10, 1.30) m, top thickness U(0.02, 0.05) m; each
               table keeps its front edge and top surface where they are, so the task geometry (spots,
               stand poses, privileged table frames) is unchanged. The nominal depth 0.60 m is the lower
               bound because the scenery objects stand up to 0.51 m in from the front edge; the height
               is the env's own U(0.68, 0.81) m (`table_height_range`). A resized top moves the contact
               points of the objects resting on it, so they settle differently by < 2 mm (tested).
=============  ==========================================================================================

`VisualDRConfig.rig()` is the held-out look of the G1 rig: a fixed set of values at or near the edges of
these ranges (bright warm light, other colours, a camera offset), never drawn in training as a whole.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, fields, replace

import mujoco
import numpy as np

from dexray.assets.g1.robot import HEAD_CAMERA
from dexray.cluster.errors import UserError

CATEGORIES = ("image", "extrinsics", "latency", "lighting", "material", "table")
LOOKS = ("train", "rig")
_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)
# RGB <-> YIQ (NTSC): hue is a rotation of (I, Q), saturation a scale of it
_YIQ = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]], dtype=np.float64)
_YIQ_INV = np.linalg.inv(_YIQ)

# the held-out rig look (see `VisualDRConfig.rig`)
RIG_LOOK = {
    "image": {
        "brightness": -0.12,
        "contrast": 1.15,
        "saturation": 0.85,
        "hue": 0.04,
        "blur": 0.6,
        "noise": 0.015,
    },
    "extrinsics": {"pos": (0.018, -0.016, 0.012), "rot_deg": (1.8, -1.6, 1.4)},
    "lighting": {"intensity": 1900.0, "temperature_k": 3300.0, "ambient_ratio": 0.75, "dir": (0.12, -0.1)},
    "material": {
        "floor": (0.85, 0.72, 0.55),
        "table_top": ((0.16, 0.34, 0.30), (0.52, 0.28, 0.22)),
        "table_leg": ((0.12, 0.12, 0.14), (0.55, 0.55, 0.52)),
        "tray": (0.82, 0.80, 0.74),
        "object_hue_shift": 0.3,
        "robot_tint": (1.9, 1.9, 1.8),
        "hand_tint": (0.6, 0.6, 0.7),
        "floor_specular": 0.8,
        "floor_shininess": 0.9,
        "floor_reflectance": 0.0,
    },
    "table": {"depth": 0.69, "width": 1.12, "thickness": 0.048},
    "latency_s": 0.12,
}


@dataclass(frozen=True)
class VisualDRConfig:
    """Which categories are randomised and their ranges (module docstring). Default: all on."""

    image: bool = True
    extrinsics: bool = True
    latency: bool = True
    lighting: bool = True
    material: bool = True
    table: bool = True
    look: str = "train"  # "train": draw per episode; "rig": the fixed held-out look
    # image (per frame)
    brightness: tuple[float, float] = (-0.2, 0.2)
    contrast: tuple[float, float] = (0.8, 1.2)
    saturation: tuple[float, float] = (0.8, 1.2)
    hue: tuple[float, float] = (-0.05, 0.05)  # fraction of the colour circle
    blur_sigma: tuple[float, float] = (0.0, 0.8)  # px
    blur_prob: float = 0.5
    noise_std: tuple[float, float] = (0.0, 0.02)
    # extrinsics (per episode)
    cam_pos: float = 0.02  # m, ± per axis
    cam_rot_deg: float = 2.0  # ± about each camera axis
    # lighting (per episode)
    light_intensity: tuple[float, float] = (500.0, 2000.0)
    light_nominal: float = 1000.0
    light_temperature_k: tuple[float, float] = (3000.0, 8000.0)
    ambient_ratio: tuple[float, float] = (0.7, 1.3)
    light_gain: tuple[float, float] = (0.8, 1.2)
    light_dir: float = 0.15
    # material (per episode)
    floor_reflectance: tuple[float, float] = (0.0, 0.0)  # (0, 0.1) to include, at ≈1.8× render cost
    # table (per episode)
    table_depth: tuple[float, float] = (0.60, 0.70)
    table_width: tuple[float, float] = (1.10, 1.30)
    table_thickness: tuple[float, float] = (0.02, 0.05)

    def __post_init__(self):
        if self.look not in LOOKS:
            raise UserError(f"VisualDRConfig.look must be one of {LOOKS}, not {self.look!r}")

    @classmethod
    def full(cls) -> VisualDRConfig:
        return cls()

    @classmethod
    def off(cls) -> VisualDRConfig:
        """The nominal look: nothing randomised, nominal latency."""
        return cls(**dict.fromkeys(CATEGORIES, False))

    @classmethod
    def rig(cls) -> VisualDRConfig:
        """The G1 rig's held-out look (`RIG_LOOK`): deterministic apart from per-frame sensor noise."""
        return cls(look="rig")

    def without(self, *categories: str) -> VisualDRConfig:
        """This config with `categories` not randomised (the ablation)."""
        bad = sorted(set(categories) - set(CATEGORIES))
        if bad:
            raise UserError(
                f"unknown randomisation categor{'y' if len(bad) == 1 else 'ies'} {bad}; "
                f"known: {', '.join(CATEGORIES)}"
            )
        return replace(self, **dict.fromkeys(categories, False))

    def enabled(self) -> tuple[str, ...]:
        return tuple(c for c in CATEGORIES if getattr(self, c))

    @classmethod
    def from_dict(cls, d: dict | VisualDRConfig | str | None) -> VisualDRConfig:
        """From a dict of fields, or one of "full", "off", "rig", "without:<cat>[,<cat>]" (the training
        look without those categories: the ablations) or "rig-without:<cat>[,<cat>]" (the rig's look with
        those categories nominal: which part of the look gap a student fails on)."""
        if d is None:
            return cls()
        if isinstance(d, cls):
            return d
        if isinstance(d, str):
            if d in ("full", "off", "rig"):
                return getattr(cls, d)()
            for prefix, base in (("without:", cls), ("rig-without:", cls.rig)):
                if d.startswith(prefix):
                    return base().without(*[c for c in d[len(prefix) :].split(",") if c])
            raise UserError(
                f"unknown visual DR preset {d!r}; "
                "use full, off, rig, without:<category> or rig-without:<category>"
            )
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise UserError(f"unknown VisualDRConfig option(s) {unknown}; known: {sorted(known)}")
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**kw)


# -- colour helpers -----------------------------------------------------------------------------------
def _hsv(rng: np.random.Generator, s: tuple[float, float], v: tuple[float, float]) -> np.ndarray:
    return np.array(colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(*s), rng.uniform(*v)))


def temperature_tint(kelvin: float) -> np.ndarray:
    """RGB of a black body at `kelvin` relative to 6500 K (Tanner Helland's fit), so 6500 K is white."""

    def rgb(t: float) -> np.ndarray:
        t = t / 100.0
        r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
        g = (
            99.4708025861 * math.log(t) - 161.1195681661
            if t <= 66
            else 288.1221695283 * (t - 60) ** -0.0755148492
        )
        b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5177312231 * math.log(t - 10) - 305.0447927307)
        return np.clip(np.array([r, g, b]), 1.0, 255.0)

    return rgb(kelvin) / rgb(6500.0)


def _quat_from_axis_angles(angles_rad) -> np.ndarray:
    """Rotation by `angles` about the camera's x (pitch), y (yaw) and z (roll, the optical axis) axes."""
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for axis, a in zip(np.eye(3), angles_rad):
        qa, out = np.zeros(4), np.zeros(4)
        mujoco.mju_axisAngle2Quat(qa, axis, float(a))
        mujoco.mju_mulQuat(out, q, qa)
        q = out
    return q


# -- the randomiser ------------------------------------------------------------------------------------
_MODEL_FIELDS = (
    "geom_rgba",
    "geom_size",
    "geom_pos",
    "geom_aabb",
    "geom_rbound",
    "mat_rgba",
    "mat_specular",
    "mat_shininess",
    "mat_reflectance",
    "light_diffuse",
    "light_ambient",
    "light_specular",
    "light_dir",
    "cam_pos",
    "cam_quat",
)
_HEADLIGHT = ("ambient", "diffuse", "specular")


class VisualRandomizer:
    """Per-episode visual randomisation of one G1 scene model, in place (see the module docstring)."""

    def __init__(self, model: mujoco.MjModel, cfg: VisualDRConfig | None = None, camera: str = HEAD_CAMERA):
        self.model, self.cfg = model, cfg or VisualDRConfig()
        self.nominal = {f: getattr(model, f).copy() for f in _MODEL_FIELDS}
        self.nominal_headlight = {k: np.array(getattr(model.vis.headlight, k)) for k in _HEADLIGHT}
        self.camera = int(model.camera(camera).id)
        self._index()

    def _index(self) -> None:
        m = self.model
        body_name = [m.body(int(b)).name for b in m.geom_bodyid]
        names = [m.geom(g).name for g in range(m.ngeom)]
        self.floor = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE]
        self.floor_mats = sorted({int(m.geom_matid[g]) for g in self.floor if m.geom_matid[g] >= 0})
        self.tables: list[dict] = []
        for t in ("table_a", "table_b"):
            if t not in body_name:
                continue
            top = names.index(f"{t}_top")
            legs = [g for g in range(m.ngeom) if names[g].startswith(f"{t}_leg_")]
            body = int(m.geom_bodyid[top])
            self.tables.append(
                {"top": top, "legs": legs, "inward": float(np.sign(m.body_pos[body, 0]) or 1.0)}
            )
        self.tray = [g for g in range(m.ngeom) if body_name[g] == "tray"]
        self.objects: dict[str, list[int]] = {}
        for g, b in enumerate(body_name):
            if b.startswith("obj_"):
                self.objects.setdefault(b[4:], []).append(g)
        scenery = set(self.floor) | set(self.tray) | {g for v in self.objects.values() for g in v}
        scenery |= {g for t in self.tables for g in [t["top"], *t["legs"]]}
        robot = [g for g in range(m.ngeom) if g not in scenery]
        self.hands = [g for g in robot if "_hand_" in names[g]]
        self.robot = [g for g in robot if "_hand_" not in names[g]]

    # -- public --------------------------------------------------------------------------------------
    def restore(self) -> None:
        """Put the nominal look back."""
        for f, v in self.nominal.items():
            getattr(self.model, f)[:] = v
        for k, v in self.nominal_headlight.items():
            setattr(self.model.vis.headlight, k, v)

    def apply(self, rng: np.random.Generator) -> dict:
        """Restore the nominal look, then draw (train look) or set (rig look) the enabled categories.

        Returns the episode's parameters (all categories, applied or not)."""
        self.restore()
        params = self.rig_params() if self.cfg.look == "rig" else self.sample(rng)
        for cat in ("extrinsics", "lighting", "material", "table"):
            if getattr(self.cfg, cat):
                getattr(self, f"_apply_{cat}")(params[cat])
        return params

    def sample(self, rng: np.random.Generator) -> dict:
        """One episode's parameters (every category, in a fixed order)."""
        c, nl = self.cfg, self.model.nlight
        extr = {
            "pos": rng.uniform(-c.cam_pos, c.cam_pos, 3),
            "rot_deg": rng.uniform(-c.cam_rot_deg, c.cam_rot_deg, 3),
        }
        light = {
            "intensity": rng.uniform(*c.light_intensity),
            "temperature_k": rng.uniform(*c.light_temperature_k),
            "ambient_ratio": rng.uniform(*c.ambient_ratio),
            "gain": rng.uniform(*c.light_gain, nl),
            "dir": rng.uniform(-c.light_dir, c.light_dir, (nl, 2)),
        }
        mat = {
            "floor": _hsv(rng, (0.0, 0.5), (0.55, 1.0)),
            "floor_specular": rng.uniform(0.1, 0.8),
            "floor_shininess": rng.uniform(0.1, 0.9),
            "floor_reflectance": rng.uniform(*c.floor_reflectance),
            "table_top": [_hsv(rng, (0.0, 0.7), (0.3, 0.95)) for _ in range(2)],
            "table_leg": [_hsv(rng, (0.0, 0.5), (0.1, 0.6)) for _ in range(2)],
            "tray": _hsv(rng, (0.0, 0.8), (0.2, 0.9)),
            "objects": {n: _hsv(rng, (0.2, 0.9), (0.25, 0.95)) for n in sorted(self.objects)},
            "robot_tint": _hsv(rng, (0.0, 0.25), (0.5, 2.0)),
            "hand_tint": _hsv(rng, (0.0, 0.25), (0.5, 2.0)),
        }
        table = {
            "depth": rng.uniform(*c.table_depth, 2),
            "width": rng.uniform(*c.table_width, 2),
            "thickness": rng.uniform(*c.table_thickness, 2),
        }
        return {"extrinsics": extr, "lighting": light, "material": mat, "table": table}

    def rig_params(self) -> dict:
        """The fixed rig look (`RIG_LOOK`) in the form `sample` returns."""
        r, nl = RIG_LOOK, self.model.nlight
        mat = dict(r["material"])
        shift = mat.pop("object_hue_shift")
        objects = {}
        for n in sorted(self.objects):
            rgb = self.nominal["geom_rgba"][self.objects[n][0], :3]
            h, s, v = colorsys.rgb_to_hsv(*rgb)
            objects[n] = np.array(colorsys.hsv_to_rgb((h + shift) % 1.0, min(1.0, s * 1.2), v))
        mat["objects"] = objects
        light = dict(r["lighting"])
        light["gain"] = np.ones(nl)
        light["dir"] = np.tile(np.asarray(light["dir"]), (nl, 1))
        table = {k: np.full(2, v) for k, v in r["table"].items()}
        extr = {k: np.asarray(v) for k, v in r["extrinsics"].items()}
        return {"extrinsics": extr, "lighting": light, "material": mat, "table": table}

    # -- categories ----------------------------------------------------------------------------------
    def _apply_extrinsics(self, p: dict) -> None:
        m, c = self.model, self.camera
        m.cam_pos[c] = self.nominal["cam_pos"][c] + p["pos"]
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, self.nominal["cam_quat"][c], _quat_from_axis_angles(np.radians(p["rot_deg"])))
        m.cam_quat[c] = q / np.linalg.norm(q)

    def _apply_lighting(self, p: dict) -> None:
        m = self.model
        gain = p["intensity"] / self.cfg.light_nominal
        tint = temperature_tint(p["temperature_k"])
        for i in range(m.nlight):
            g = gain * p["gain"][i]
            m.light_diffuse[i] = self.nominal["light_diffuse"][i] * g * tint
            m.light_specular[i] = self.nominal["light_specular"][i] * g
            d = self.nominal["light_dir"][i].copy()
            d[:2] += p["dir"][i]
            m.light_dir[i] = d / np.linalg.norm(d)
        hl = self.nominal_headlight
        m.vis.headlight.diffuse = hl["diffuse"] * gain * tint
        m.vis.headlight.specular = hl["specular"] * gain
        m.vis.headlight.ambient = hl["ambient"] * gain * p["ambient_ratio"] * tint

    def _apply_material(self, p: dict) -> None:
        m = self.model
        for mat in self.floor_mats:
            m.mat_rgba[mat, :3] = p["floor"]
            m.mat_specular[mat] = p["floor_specular"]
            m.mat_shininess[mat] = p["floor_shininess"]
            m.mat_reflectance[mat] = p["floor_reflectance"]
        for g in self.floor:  # a geom rgba other than MuJoCo's default would override its material's
            if m.geom_matid[g] < 0:
                m.geom_rgba[g, :3] = p["floor"]
        for t, top, leg in zip(self.tables, p["table_top"], p["table_leg"]):
            m.geom_rgba[t["top"], :3] = top
            m.geom_rgba[t["legs"], :3] = leg
        m.geom_rgba[self.tray, :3] = p["tray"]
        for name, geoms in self.objects.items():
            m.geom_rgba[geoms, :3] = p["objects"][name]
        for geoms, tint in ((self.robot, p["robot_tint"]), (self.hands, p["hand_tint"])):
            nominal = self.nominal["geom_rgba"][geoms, :3]
            m.geom_rgba[geoms, :3] = np.clip(nominal * np.asarray(tint), 0.0, 1.0)

    def _apply_table(self, p: dict) -> None:
        """Resize each table keeping its front edge and top surface: top and legs move in the body frame."""
        nom = self.nominal
        for i, t in enumerate(self.tables):
            top = t["top"]
            hx0, _, ht0 = nom["geom_size"][top]
            top_z = nom["geom_pos"][top, 2] + ht0  # the top surface in the body frame
            hx, hy, ht = p["depth"][i] / 2, p["width"][i] / 2, p["thickness"][i] / 2
            cx = t["inward"] * (hx - hx0)  # the body sits at the nominal centre; the front edge stays
            self._box(top, (hx, hy, ht), (cx, 0.0, top_z - ht))
            leg_h = (top_z - 2 * ht) / 2
            for g in t["legs"]:
                sx, sy = np.sign(nom["geom_pos"][g, :2])
                lx, ly = nom["geom_size"][g, :2]
                self._box(g, (lx, ly, leg_h), (cx + sx * (hx - 0.05), sy * (hy - 0.05), leg_h))

    def _box(self, g: int, half, pos) -> None:
        m = self.model
        m.geom_size[g] = half
        m.geom_pos[g] = pos
        m.geom_aabb[g] = [0.0, 0.0, 0.0, *half]
        m.geom_rbound[g] = float(np.linalg.norm(half))


# -- per-frame image augmentation ----------------------------------------------------------------------
def sample_image_params(rng: np.random.Generator, cfg: VisualDRConfig, n: int) -> dict[str, np.ndarray]:
    """Per-frame augmentation parameters for `n` frames (the rig look: its fixed values, random noise)."""
    if cfg.look == "rig":
        r = RIG_LOOK["image"]
        out = {k: np.full(n, r[k], dtype=np.float32) for k in ("brightness", "contrast", "saturation", "hue")}
        out["blur"] = np.full(n, r["blur"], dtype=np.float32)
        out["noise"] = np.full(n, r["noise"], dtype=np.float32)
        return out
    blur = rng.uniform(*cfg.blur_sigma, n) * (rng.random(n) < cfg.blur_prob)
    return {
        "brightness": rng.uniform(*cfg.brightness, n).astype(np.float32),
        "contrast": rng.uniform(*cfg.contrast, n).astype(np.float32),
        "saturation": rng.uniform(*cfg.saturation, n).astype(np.float32),
        "hue": rng.uniform(*cfg.hue, n).astype(np.float32),
        "blur": blur.astype(np.float32),
        "noise": rng.uniform(*cfg.noise_std, n).astype(np.float32),
    }


def _colour_matrices(saturation: np.ndarray, hue: np.ndarray) -> np.ndarray:
    """[n, 3, 3] RGB→RGB: scale (I, Q) by `saturation` and rotate them by `hue` turns, in YIQ."""
    n = len(saturation)
    a = 2.0 * np.pi * hue.astype(np.float64)
    s = saturation.astype(np.float64)
    k = np.zeros((n, 3, 3))
    k[:, 0, 0] = 1.0
    k[:, 1, 1], k[:, 1, 2] = s * np.cos(a), -s * np.sin(a)
    k[:, 2, 1], k[:, 2, 2] = s * np.sin(a), s * np.cos(a)
    return (_YIQ_INV @ k @ _YIQ).astype(np.float32)


def _blur(x: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Separable 3-tap Gaussian with per-frame σ (edges replicated); σ = 0 leaves a frame unchanged."""
    s = np.maximum(sigma.astype(np.float32), 1e-6)
    g1 = np.exp(-0.5 / s**2)
    w = (g1 / (1.0 + 2.0 * g1))[:, None, None, None]
    for axis in (1, 2):
        x = np.moveaxis(x, axis, 1)
        y = x * (1.0 - 2.0 * w)
        y[:, 1:] += w * x[:, :-1]
        y[:, :-1] += w * x[:, 1:]
        y[:, :1] += w * x[:, :1]
        y[:, -1:] += w * x[:, -1:]
        x = np.moveaxis(y, 1, axis)
    return x


def augment(frames: np.ndarray, params: dict[str, np.ndarray], rng: np.random.Generator) -> np.ndarray:
    """Augmented copies of uint8 `frames` [H, W, 3] or [n, H, W, 3] (`rng` draws the pixel noise).

    Order: brightness (added), contrast (about each frame's mean luma), saturation and hue (one colour
    matrix), blur, noise; values clipped to [0, 1] and rounded back to uint8."""
    single = frames.ndim == 3
    x = frames[None] if single else frames
    n = x.shape[0]
    x = x.astype(np.float32) * np.float32(1.0 / 255.0)
    x = x + params["brightness"][:, None, None, None]
    mean = (x @ _LUMA).mean(axis=(1, 2))[:, None, None, None]
    x = (x - mean) * params["contrast"][:, None, None, None] + mean
    x = x @ _colour_matrices(params["saturation"], params["hue"]).transpose(0, 2, 1)[:, None]
    if np.any(params["blur"] > 0):
        x = _blur(x, params["blur"])
    if np.any(params["noise"] > 0):
        x = x + rng.standard_normal(x.shape, dtype=np.float32) * params["noise"][:, None, None, None]
    out = (np.clip(x, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    assert out.shape[0] == n
    return out[0] if single else out


__all__ = [
    "CATEGORIES",
    "RIG_LOOK",
    "VisualDRConfig",
    "VisualRandomizer",
    "augment",
    "sample_image_params",
    "temperature_tint",
]
