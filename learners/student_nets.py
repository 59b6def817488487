"""The G1 vision student: a conv encoder of the head-camera frame, fused with proprioception, and a
history head, mapping [B, T] sequences to actions in [−1, 1] (the teacher's actions are clipped there).

Per step the fused feature is ``z_t = encoder(rgb_t) ⊕ proprio_t`` (the digest's "vision features ⊕
proprioception → history head", §2.7–2.8, §8.1). History heads:
- ``"mlp"``: single step, ``a_t = MLP(z_t)``.
- ``"stack"``: ``a_t = MLP(z_{t−K+1} ⊕ … ⊕ z_t)``; steps before the sequence start are zeros (a zero
  slot is how the head sees an episode start; `step` carries the last K − 1 features).
- ``"lstm"``: ``a_t = MLP(h_t ⊕ z_t)``, ``h_t = LSTM(z_t, h_{t−1})``; `step` carries (h, c).

Auxiliary task state (``aux``, training only): a second head on the history feature predicts entries of
the privileged observation (``"task"``: the stage, whether the hand holds an object, the place, lift and
stand targets, palms, objects, tables and tray: what the teacher acts on and the frame must reveal;
``"all"``: all of it). The deployed student never reads the privileged state; the head only shapes the
features during distillation (`learners.dagger`: ``dagger.aux_weight``).

Encoders: ``"cnn"`` is trained end to end with the head; ``"pretrained"`` takes its weights (and its
architecture) from an encoder file of `learners/encoder_pretrain.py` (format `ENCODER_FORMAT`), optionally
frozen. Frames enter as uint8 [.., H, W, 3] and are scaled to [−0.5, 0.5] inside the module.

Files: `save_student`/`load_student` (format `STUDENT_FORMAT`, an `.npz` of weights plus a JSON meta with
the config, the observation layout, the image size and the producing command). Loading needs only this
module and torch, and refuses a file of another layout or size with one `UserError` line.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
from torch import nn

from dexray.actors.envs.g1_obs import (
    ACTION_DIM,
    ACTION_NAMES,
    OBS_LAYOUT,
    PRIVILEGED_DIM,
    PRIVILEGED_LAYOUT,
    PROPRIO_DIM,
    slices,
)
from dexray.cluster.errors import UserError
from dexray.learners.networks import mlp

STUDENT_FORMAT = "dexray-g1-student/1"
ENCODER_FORMAT = "dexray-g1-encoder/1"
ENCODERS, HISTORIES = ("cnn", "pretrained"), ("mlp", "stack", "lstm")
AUX_TASK_ENTRIES = (
    "stage", "holding", "place_target", "lift_target", "stand_target", "palms", "objects", "tables", "tray",
)  # fmt: skip


def aux_index(aux: str) -> np.ndarray:
    """Indices into the privileged vector that the auxiliary head predicts (empty for ``"none"``)."""
    if aux == "none":
        return np.zeros(0, np.int64)
    if aux == "all":
        return np.arange(PRIVILEGED_DIM)
    if aux == "task":
        where = slices(PRIVILEGED_LAYOUT)
        return np.concatenate([np.arange(where[k].start, where[k].stop) for k in AUX_TASK_ENTRIES])
    raise UserError(f"aux must be one of ('none', 'task', 'all'), not {aux!r}")


@dataclass
class StudentNetConfig:
    encoder: str = "cnn"  # "cnn" (end to end) | "pretrained" (weights from encoder_path)
    encoder_path: str | None = None
    freeze_encoder: bool = False
    history: str = "stack"  # "mlp" | "stack" | "lstm"
    history_len: int = 4  # stack window K (LSTM: the training sequence length)
    image_size: int = 64
    proprio_dim: int = PROPRIO_DIM
    action_dim: int = ACTION_DIM
    feature_dim: int = 64  # image feature size (a pretrained encoder's own size wins)
    channels: list[int] = field(default_factory=lambda: [16, 32, 32, 64])  # stride-2 conv layers
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    lstm_hidden: int = 256
    aux: str = "none"  # auxiliary privileged-state head: "none" | "task" | "all" (training only)

    def validate(self) -> None:
        aux_index(self.aux)
        if self.encoder not in ENCODERS:
            raise UserError(f"encoder must be one of {ENCODERS}, not {self.encoder!r}")
        if self.history not in HISTORIES:
            raise UserError(f"history must be one of {HISTORIES}, not {self.history!r}")
        if self.encoder == "pretrained" and not self.encoder_path:
            raise UserError(
                "encoder 'pretrained' needs encoder_path (e.g. assets/policies/g1_encoder_ssl.npz)"
            )
        if self.history_len < 1:
            raise UserError(f"history_len must be at least 1, not {self.history_len}")
        if self.image_size % 2 ** len(self.channels):
            raise UserError(f"image_size {self.image_size} must be divisible by 2^{len(self.channels)}")

    @classmethod
    def from_dict(cls, d: dict) -> StudentNetConfig:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


class ConvEncoder(nn.Module):
    """uint8 frames [N, H, W, 3] → features [N, feature_dim]: stride-2 3×3 convs (ReLU), then a linear
    layer with LayerNorm and tanh (bounded features, as DrQ/SAC-AE encoders do)."""

    def __init__(self, image_size: int = 64, channels: list[int] | None = None, feature_dim: int = 64):
        super().__init__()
        channels = list(channels or [16, 32, 32, 64])
        self.image_size, self.channels, self.feature_dim = image_size, channels, feature_dim
        layers: list[nn.Module] = []
        for c_in, c_out in zip([3, *channels[:-1]], channels):
            layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), nn.ReLU()]
        self.convs = nn.Sequential(*layers)
        side = image_size // 2 ** len(channels)
        self.fc = nn.Linear(channels[-1] * side * side, feature_dim)
        self.norm = nn.LayerNorm(feature_dim)

    def arch(self) -> dict:
        return {"image_size": self.image_size, "channels": self.channels, "feature_dim": self.feature_dim}

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        x = rgb.permute(0, 3, 1, 2).float() / 255.0 - 0.5
        return torch.tanh(self.norm(self.fc(self.convs(x).flatten(1))))


def save_encoder(path: str | Path, encoder: ConvEncoder, meta: dict) -> Path:
    """An encoder file: its weights and architecture, plus `meta` (method, command, measurements)."""
    from dexray.actors.envs.g1_files import write_npz

    arrays = {k: v.detach().cpu().numpy() for k, v in encoder.state_dict().items()}
    full = {**meta, "format": ENCODER_FORMAT, "arch": encoder.arch(), "obs_layout": OBS_LAYOUT}
    return write_npz(path, full, arrays)


def load_encoder(path: str | Path, image_size: int | None = None) -> tuple[ConvEncoder, dict]:
    """(encoder, meta) of an encoder file; refuses another format or image size in one line."""
    from dexray.actors.envs.g1_files import read_npz

    meta, arrays = read_npz(path, "dexray G1 encoder file", ENCODER_FORMAT)
    arch = meta.get("arch") or {}
    if image_size is not None and arch.get("image_size") != image_size:
        raise UserError(
            f"{path} encodes {arch.get('image_size')}px frames, this student takes {image_size}px"
        )
    enc = ConvEncoder(arch["image_size"], arch["channels"], arch["feature_dim"])
    _load_arrays(enc, arrays, path)
    return enc, meta


def _load_arrays(module: nn.Module, arrays: dict[str, np.ndarray], path) -> None:
    state = module.state_dict()
    if set(arrays) != set(state) or any(arrays[k].shape != tuple(state[k].shape) for k in state):
        raise UserError(f"{path}: its weights do not match the network its meta describes")
    module.load_state_dict({k: torch.as_tensor(arrays[k]) for k in state})


class StudentPolicy(nn.Module):
    """`forward(rgb [B,T,H,W,3] uint8, proprio [B,T,P], state=None) -> (action [B,T,A], state)`, causal
    over T; `step` is the one-step form for rollouts (same numbers as `forward` over the sequence)."""

    def __init__(self, cfg: StudentNetConfig | None = None, load_encoder_weights: bool = True):
        super().__init__()
        cfg = cfg or StudentNetConfig()
        cfg.validate()
        enc = None
        if cfg.encoder == "pretrained" and load_encoder_weights:
            enc, _ = load_encoder(cfg.encoder_path, cfg.image_size)
            # the file's architecture wins; recorded in cfg so a student file rebuilds it without the file
            cfg.channels, cfg.feature_dim = list(enc.channels), enc.feature_dim
        if enc is None:
            enc = ConvEncoder(cfg.image_size, cfg.channels, cfg.feature_dim)
        self.cfg, self.encoder = cfg, enc
        self.frozen = cfg.encoder == "pretrained" and cfg.freeze_encoder
        if self.frozen:
            self.encoder.requires_grad_(False)
        d = cfg.feature_dim + cfg.proprio_dim
        if cfg.history == "mlp":
            head_in = d
        elif cfg.history == "stack":
            head_in = d * cfg.history_len
        else:
            self.lstm = nn.LSTM(d, cfg.lstm_hidden, batch_first=True)
            head_in = cfg.lstm_hidden + d
        self.head = mlp([head_in, *cfg.hidden, cfg.action_dim], nn.ELU)
        self.register_buffer("aux_index", torch.as_tensor(aux_index(cfg.aux)), persistent=False)
        aux_sizes = [head_in, cfg.hidden[0], len(self.aux_index)]
        self.aux_head = mlp(aux_sizes, nn.ELU) if cfg.aux != "none" else None
        self.feature_size = d

    def initial_state(self, batch: int):
        """History at an episode start: None (mlp), zero features [B, K−1, D] (stack), zero (h, c) (lstm)."""
        cfg, p = self.cfg, next(self.head.parameters())
        if cfg.history == "stack":
            return p.new_zeros(batch, cfg.history_len - 1, self.feature_size)
        if cfg.history == "lstm":
            return (p.new_zeros(1, batch, cfg.lstm_hidden), p.new_zeros(1, batch, cfg.lstm_hidden))
        return None

    def reset_state(self, state, done):
        """`state` with the entries of the batch elements where `done` [B] is true back at the start."""
        if state is None:
            return None
        keep = (~torch.as_tensor(done, dtype=torch.bool)).float()
        if self.cfg.history == "stack":
            return state * keep.view(-1, 1, 1)
        return tuple(s * keep.view(1, -1, 1) for s in state)

    def features(self, rgb: torch.Tensor) -> torch.Tensor:
        """Image features of uint8 frames [..., H, W, 3] → [..., feature_dim]."""
        s = self.cfg.image_size
        if tuple(rgb.shape[-3:]) != (s, s, 3):
            raise UserError(f"the student takes {s}×{s} RGB frames, got shape {tuple(rgb.shape[-3:])}")
        lead = rgb.shape[:-3]
        flat = rgb.reshape(-1, s, s, 3)
        if self.frozen:
            with torch.no_grad():
                f = self.encoder(flat)
        else:
            f = self.encoder(flat)
        return f.reshape(*lead, -1)

    def forward(self, rgb, proprio, state=None):
        x, state = self.history_features(rgb, proprio, state)
        return torch.tanh(self.head(x)), state

    def forward_with_aux(self, rgb, proprio):
        """(action [B, T, A], predicted privileged entries [B, T, len(aux_index)]) from an empty history."""
        if self.aux_head is None:
            raise ValueError("this student has no auxiliary head (aux = 'none')")
        x, _ = self.history_features(rgb, proprio)
        return torch.tanh(self.head(x)), self.aux_head(x)

    def history_features(self, rgb, proprio, state=None):
        """The head's input [B, T, ·] (image features ⊕ proprio through the history model) and next state."""
        rgb, proprio = torch.as_tensor(rgb), torch.as_tensor(proprio, dtype=torch.float32)
        if proprio.shape[-1] != self.cfg.proprio_dim:
            raise UserError(
                f"the student takes {self.cfg.proprio_dim} proprio entries, got {proprio.shape[-1]}"
            )
        z = torch.cat([self.features(rgb), proprio], dim=-1)  # [B, T, D]
        b, t = z.shape[:2]
        if self.cfg.history == "mlp":
            x, new_state = z, None
        elif self.cfg.history == "stack":
            k = self.cfg.history_len
            past = self.initial_state(b) if state is None else state
            seq = torch.cat([past, z], dim=1)  # [B, K−1+T, D]
            x = seq.unfold(1, k, 1).transpose(2, 3).reshape(b, t, k * self.feature_size)
            new_state = seq[:, seq.shape[1] - (k - 1) :]
        else:
            h, new_state = self.lstm(z, self.initial_state(b) if state is None else state)
            x = torch.cat([h, z], dim=-1)
        return x, new_state

    @torch.no_grad()
    def step(self, rgb, proprio, state):
        """One control step: rgb [B, H, W, 3] uint8, proprio [B, P] → (action [B, A], next state)."""
        action, state = self(torch.as_tensor(rgb)[:, None], torch.as_tensor(proprio)[:, None], state)
        return action[:, 0], state


def init_from_student(policy: StudentPolicy, path: str | Path) -> dict:
    """Copy a student file's weights into ``policy`` (same encoder, history and sizes; the auxiliary head
    may differ and then keeps its fresh weights): distilling on from a student with a new teacher or
    loss. Returns the file's meta; one UserError line for a file of another network."""
    from dexray.actors.envs.g1_files import read_npz

    meta, arrays = read_npz(path, "dexray G1 student policy", STUDENT_FORMAT)
    state = policy.state_dict()
    body = [k for k in state if not k.startswith("aux_head.")]
    if any(k not in arrays or arrays[k].shape != tuple(state[k].shape) for k in body):
        raise UserError(f"{path}: its network is not this student's (encoder, history and sizes must match)")
    keep = [k for k in state if k in arrays and arrays[k].shape == tuple(state[k].shape)]
    policy.load_state_dict({**state, **{k: torch.as_tensor(arrays[k]) for k in keep}})
    return meta


def student_meta(policy: StudentPolicy, meta: dict | None = None) -> dict:
    cfg = policy.cfg
    return {
        "command": "python API",
        **(meta or {}),
        "format": STUDENT_FORMAT,
        "obs_layout": OBS_LAYOUT,
        "proprio_dim": cfg.proprio_dim,
        "action_dim": cfg.action_dim,
        "action_names": list(ACTION_NAMES),
        "image_size": cfg.image_size,
        "config": asdict(cfg),
    }


def save_student(path: str | Path, policy: StudentPolicy, meta: dict | None = None) -> Path:
    """Write a student file atomically; `meta` should hold ``command`` (what produced it) and metrics."""
    from dexray.actors.envs.g1_files import write_npz

    arrays = {k: v.detach().cpu().numpy() for k, v in policy.state_dict().items()}
    return write_npz(path, student_meta(policy, meta), arrays)


def load_student(path: str | Path, image_size: int | None = None) -> StudentPolicy:
    """The student of a file, in eval mode; one UserError line for a file of another format, observation
    layout, action size or (when `image_size` is given) frame size."""
    from dexray.actors.envs.g1_files import read_npz

    meta, arrays = read_npz(path, "dexray G1 student policy", STUDENT_FORMAT)
    if meta.get("obs_layout") != OBS_LAYOUT or meta.get("proprio_dim") != PROPRIO_DIM:
        raise UserError(
            f"{path} was trained on observation layout {meta.get('obs_layout')!r} "
            f"({meta.get('proprio_dim')} proprio entries); this env is {OBS_LAYOUT!r} ({PROPRIO_DIM})"
        )
    if meta.get("action_dim") != ACTION_DIM:
        raise UserError(f"{path} outputs {meta.get('action_dim')} actions, this env takes {ACTION_DIM}")
    if image_size is not None and meta.get("image_size") != image_size:
        raise UserError(f"{path} takes {meta.get('image_size')}px frames, this camera gives {image_size}px")
    policy = StudentPolicy(StudentNetConfig.from_dict(meta["config"]), load_encoder_weights=False)
    _load_arrays(policy, arrays, path)
    policy.meta = meta
    return policy.eval()
