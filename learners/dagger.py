"""DAgger + BC distillation of the G1 teacher into the vision student (VIRAL §2.6): no Ray inside.

Loss: MSE between the student's action and the teacher's label, over sequence windows, whichever policy
drove the env (the teacher always labels). The mixture ρ = α·ρ_teacher + (1 − α)·ρ_student lives in the
data: rollout workers drive a fraction α of the envs with the teacher (`actors.student_rollout`), every
labelled step goes into one aggregated dataset (DAgger's aggregation, FIFO-bounded), and each update draws
windows uniformly from it, so the two streams enter the loss in proportion to the steps they produced.

With an auxiliary head (`StudentNetConfig.aux`) the loss adds ``aux_weight`` times the MSE of the
predicted privileged entries: the simulator knows where the objects, tables and targets are, and saying
so to the encoder directly is cheaper than leaving it to infer them from the action error alone.

Windows are ``seq_len`` consecutive steps of one env, never across an episode boundary. A window that
starts mid-episode begins with an empty history (the rollout's history was longer), so its first
``burn_in`` positions are left out of the loss unless the window starts an episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import Tensor

from dexray.actors.envs.g1_obs import PICK_OBJECT_POSITION, PRIVILEGED_DIM
from dexray.cluster.errors import UserError
from dexray.learners.image_augment import augment_frames


@dataclass
class DAggerConfig:
    """The student's learner (digest §3: Adam, learning rate 2e-4; the rest is ours, §8.4)."""

    lr: float = 2e-4
    batch_size: int = 16  # windows per gradient step
    # steps per window; 0: 2K for a stack of K, K for an LSTM (its training length), 4 for the MLP
    seq_len: int = 0
    # leading positions of a mid-episode window left out of the loss (the history the window cannot
    # reproduce); −1: K − 1 for a stack, K // 2 for an LSTM, 0 for the MLP
    burn_in: int = -1
    grad_clip: float = 1.0  # max global gradient norm
    capacity: int = 20_000  # env steps kept in the aggregated dataset (oldest dropped first)
    updates_per_batch: int = 4  # gradient steps per `update(batch)`
    aux_weight: float = 0.5  # weight of the auxiliary privileged-state MSE (with student.aux ≠ "none")
    # env steps aggregated before the first gradient step: a student started from an earlier file
    # (`--init-student`) or resumed without its dataset would otherwise overfit its first few batches
    warmup_steps: int = 0
    # augmentation of every sampled window (`learners.image_augment`): shift in px, colour jitter strength
    augment_shift_px: int = 0
    augment_colour: float = 0.0

    def resolved(self, net_cfg) -> DAggerConfig:
        """A copy with the automatic window length and burn-in filled in for the student's history head."""
        k, history = int(net_cfg.history_len), net_cfg.history
        seq_len = self.seq_len or {"stack": 2 * k, "lstm": k}.get(history, 4)
        burn_in = self.burn_in if self.burn_in >= 0 else {"stack": k - 1, "lstm": k // 2}.get(history, 0)
        return replace(self, seq_len=seq_len, burn_in=min(burn_in, seq_len - 1))

    def validate(self) -> None:
        if self.lr <= 0 or self.batch_size < 1 or self.seq_len < 1 or self.updates_per_batch < 0:
            raise UserError("dagger: lr > 0, batch_size ≥ 1, seq_len ≥ 1 and updates_per_batch ≥ 0 required")
        if self.aux_weight < 0:
            raise UserError(f"dagger.aux_weight must be ≥ 0, not {self.aux_weight}")
        if self.warmup_steps < 0:
            raise UserError(f"dagger.warmup_steps must be ≥ 0, not {self.warmup_steps}")
        if self.augment_shift_px < 0 or not 0 <= self.augment_colour <= 5:
            raise UserError("dagger.augment_shift_px must be ≥ 0 and dagger.augment_colour in [0, 5]")
        if not 0 <= self.burn_in < self.seq_len:
            raise UserError(
                f"dagger.burn_in must be in [0, seq_len) = [0, {self.seq_len}), not {self.burn_in}"
            )
        if self.capacity < self.seq_len or self.grad_clip <= 0:
            raise UserError("dagger.capacity must hold at least one window and grad_clip must be > 0")


class AggregateDataset:
    """DAgger's aggregated data: segments of ``seg_len`` consecutive labelled steps of one env, in a ring.

    A rollout batch ``[T, N, ...]`` adds N segments of length T (T fixed by the first batch). Per segment
    it keeps the window starts that do not cross an episode end, so sampling is one index draw.
    """

    def __init__(self, capacity_steps: int, seq_len: int, seed: int = 0):
        self.capacity_steps, self.seq_len = int(capacity_steps), int(seq_len)
        self.rng = np.random.default_rng(seed)
        self.arrays: dict[str, np.ndarray] = {}
        self.valid: np.ndarray | None = None  # [S, T − seq_len + 1] window start allowed
        self.next, self.count, self.added = 0, 0, 0

    @property
    def seg_len(self) -> int:
        return self.arrays["labels"].shape[1] if self.arrays else 0

    @property
    def size(self) -> int:
        """Env steps held."""
        return self.count * self.seg_len

    def _allocate(self, seg: dict[str, np.ndarray]) -> None:
        t = seg["labels"].shape[1]
        if t < self.seq_len:
            raise UserError(
                f"steps per collection ({t}) must be at least the window length seq_len ({self.seq_len})"
            )
        n_seg = max(1, self.capacity_steps // t)
        self.arrays = {k: np.zeros((n_seg, *v.shape[1:]), v.dtype) for k, v in seg.items()}
        self.valid = np.zeros((n_seg, t - self.seq_len + 1), bool)

    def add(self, rgb, proprio, labels, done, first, student_driven, privileged) -> None:
        """Add one rollout batch (time-major ``[T, N, ...]`` arrays) as N segments."""
        seg = {
            "rgb": np.swapaxes(np.asarray(rgb, np.uint8), 0, 1),
            "proprio": np.swapaxes(np.asarray(proprio, np.float32), 0, 1),
            "privileged": np.swapaxes(np.asarray(privileged, np.float32), 0, 1),
            "labels": np.swapaxes(np.asarray(labels, np.float32), 0, 1),
            "done": np.swapaxes(np.asarray(done, bool), 0, 1),
            "first": np.swapaxes(np.asarray(first, bool), 0, 1),
            "student_driven": np.swapaxes(np.asarray(student_driven, bool), 0, 1),
        }
        if not self.arrays:
            self._allocate(seg)
        if seg["labels"].shape[1] != self.seg_len:
            raise ValueError(
                f"batch of {seg['labels'].shape[1]} steps; this dataset holds {self.seg_len}-step segments"
            )
        n_seg = self.valid.shape[0]
        w = self.seq_len
        # a start s is valid when no episode ends inside [s, s + w − 2] (it may end at the last position)
        ends = np.concatenate([np.zeros((seg["done"].shape[0], 1), np.int64), np.cumsum(seg["done"], 1)], 1)
        starts = np.arange(self.valid.shape[1])
        valid = ends[:, starts + w - 1] - ends[:, starts] == 0
        for i in range(seg["labels"].shape[0]):
            j = self.next
            for k, v in seg.items():
                self.arrays[k][j] = v[i]
            self.valid[j] = valid[i]
            self.next = (j + 1) % n_seg
            self.count = min(self.count + 1, n_seg)
        self.added += seg["labels"].shape[0] * seg["labels"].shape[1]

    def sample(self, batch_size: int) -> dict[str, np.ndarray] | None:
        """``batch_size`` windows ``[B, seq_len, ...]`` plus ``loss_mask`` inputs; None while empty."""
        if self.valid is None:
            return None
        flat = np.flatnonzero(self.valid[: self.count].ravel())
        if flat.size == 0:
            return None
        pick = self.rng.choice(flat, size=batch_size, replace=flat.size < batch_size)
        seg, start = np.divmod(pick, self.valid.shape[1])
        idx = start[:, None] + np.arange(self.seq_len)[None, :]
        out = {k: v[seg[:, None], idx] for k, v in self.arrays.items()}
        out["starts_episode"] = self.arrays["first"][seg, start]
        return out

    def state_dict(self) -> dict:
        """The held segments oldest first (a smaller or larger capacity on load keeps the newest)."""
        n_seg = 0 if self.valid is None else self.valid.shape[0]
        order = (self.next - self.count + np.arange(self.count)) % max(n_seg, 1)
        return {
            "arrays": {k: v[order] for k, v in self.arrays.items()},
            "valid": None if self.valid is None else self.valid[order],
            "added": self.added,
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        arrays, valid = dict(state["arrays"]), state["valid"]
        if arrays and "privileged" not in arrays:  # a checkpoint from before the auxiliary targets
            arrays["privileged"] = np.zeros((*arrays["labels"].shape[:2], PRIVILEGED_DIM), np.float32)
        self.arrays, self.valid, self.count, self.next = {}, None, 0, 0
        if valid is not None and len(valid):
            self._allocate({k: v[:1] for k, v in arrays.items()})
            keep = min(len(valid), self.valid.shape[0])
            for k, v in arrays.items():
                self.arrays[k][:keep] = v[-keep:]
            self.valid[:keep] = valid[-keep:]
            self.count, self.next = keep, keep % self.valid.shape[0]
        self.added = int(state["added"])
        self.rng.bit_generator.state = state["rng"]


class DAggerBC:
    """The Learner (`update`, `get_weights`, `state_dict`/`load_state_dict`) training a `StudentPolicy`."""

    def __init__(self, net_cfg, cfg: DAggerConfig | None = None, seed: int = 0):
        from dexray.learners.student_nets import StudentPolicy

        self.cfg = (cfg or DAggerConfig()).resolved(net_cfg)
        self.cfg.validate()
        torch.manual_seed(seed)
        self.net_cfg = net_cfg
        self.policy = StudentPolicy(net_cfg)
        self.optimizer = torch.optim.Adam(
            [p for p in self.policy.parameters() if p.requires_grad], lr=self.cfg.lr
        )
        self.dataset = AggregateDataset(self.cfg.capacity, self.cfg.seq_len, seed=seed)
        self.updates = 0
        self.augment_rng = torch.Generator().manual_seed(seed)
        # where the object-to-pick's position sits in the auxiliary prediction (empty if not predicted)
        pick = np.arange(PICK_OBJECT_POSITION.start, PICK_OBJECT_POSITION.stop)
        self.pick_position = np.flatnonzero(np.isin(self.policy.aux_index.numpy(), pick))

    def add(self, batch) -> None:
        """Aggregate a rollout batch (`actors.student_rollout.StudentBatch`)."""
        self.dataset.add(
            batch.rgb, batch.proprio, batch.labels, batch.terminated | batch.truncated, batch.first,
            batch.student_driven, batch.privileged,
        )  # fmt: skip

    def _errors(
        self, windows: dict[str, np.ndarray], augment: bool = False
    ) -> tuple[Tensor, Tensor, Tensor | None]:
        """Per-step action MSE ``[B, T]``, the loss mask (see the module doc) and the auxiliary head's
        squared errors ``[B, T, len(aux_index)]`` (None without an auxiliary head)."""
        rgb, proprio = torch.as_tensor(windows["rgb"]), torch.as_tensor(windows["proprio"])
        if augment:
            c = self.cfg
            rgb = augment_frames(rgb, c.augment_shift_px, c.augment_colour, self.augment_rng)
        aux_error = None
        if self.policy.aux_head is None:
            action, _ = self.policy(rgb, proprio)
        else:
            action, aux = self.policy.forward_with_aux(rgb, proprio)
            target = torch.as_tensor(windows["privileged"])[..., self.policy.aux_index]
            aux_error = (aux - target) ** 2
        per_step = ((action - torch.as_tensor(windows["labels"])) ** 2).mean(-1)
        positions = torch.arange(per_step.shape[1])[None, :]
        starts = torch.as_tensor(windows["starts_episode"])[:, None]
        return per_step, ((positions >= self.cfg.burn_in) | starts).float(), aux_error

    def train_step(self, windows: dict[str, np.ndarray]) -> dict[str, float]:
        """One Adam step on ``windows`` (`AggregateDataset.sample`); returns loss split by who drove."""
        self.policy.train()
        per_step, mask, aux_error = self._errors(windows, augment=True)
        loss = (per_step * mask).sum() / mask.sum()
        aux_loss = None if aux_error is None else (aux_error.mean(-1) * mask).sum() / mask.sum()
        total = loss if aux_loss is None else loss + self.cfg.aux_weight * aux_loss
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.cfg.grad_clip)
        self.optimizer.step()
        self.updates += 1
        with torch.no_grad():
            driven = torch.as_tensor(windows["student_driven"]).float() * mask
            teacher = (1 - torch.as_tensor(windows["student_driven"]).float()) * mask
            out = {
                "loss": float(loss),
                "grad_norm": float(grad_norm),
                "student_driven_fraction": float(driven.sum() / mask.sum()),
            }
            if aux_loss is not None:
                out["aux_loss"] = float(aux_loss)
                if len(self.pick_position):  # how well the frame locates the object to pick up
                    sq = aux_error[..., self.pick_position].sum(-1)
                    out["aux_pick_position_rmse_m"] = float(((sq * mask).sum() / mask.sum()).sqrt())
            for name, m in (("loss_teacher_driven", teacher), ("loss_student_driven", driven)):
                out[name] = float((per_step * m).sum() / m.sum()) if m.sum() > 0 else math.nan
        return out

    def update(self, batch=None) -> dict[str, float]:
        """Aggregate ``batch`` (if given), then `updates_per_batch` steps on windows drawn from all data
        (none while the aggregate holds fewer than `warmup_steps`)."""
        if batch is not None:
            self.add(batch)
        sums: dict[str, list[float]] = {}
        n_updates = self.cfg.updates_per_batch if self.dataset.size >= self.cfg.warmup_steps else 0
        for _ in range(n_updates):
            windows = self.dataset.sample(self.cfg.batch_size)
            if windows is None:
                break
            for k, v in self.train_step(windows).items():
                sums.setdefault(k, []).append(v)
        metrics = {k: float(np.nanmean(v)) if np.isfinite(v).any() else math.nan for k, v in sums.items()}
        metrics["dataset_steps"] = float(self.dataset.size)
        metrics["updates"] = float(self.updates)
        return metrics

    def evaluate(self, windows: dict[str, np.ndarray]) -> float:
        """The masked MSE on ``windows`` without a gradient step (held-out checks, tests)."""
        self.policy.eval()
        with torch.no_grad():
            per_step, mask, _ = self._errors(windows)
            return float((per_step * mask).sum() / mask.sum())

    def get_weights(self) -> dict[str, np.ndarray]:
        return {k: v.detach().cpu().numpy().copy() for k, v in self.policy.state_dict().items()}

    def state_dict(self, include_dataset: bool = True) -> dict:
        state = {
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "updates": self.updates,
            "augment_rng": self.augment_rng.get_state(),
        }
        if include_dataset:
            state["dataset"] = self.dataset.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        self.policy.load_state_dict(state["policy"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.updates = int(state["updates"])
        if "augment_rng" in state:  # checkpoints from before augmentation lack it
            self.augment_rng.set_state(state["augment_rng"])
        if "dataset" in state:
            self.dataset.load_state_dict(state["dataset"])
