"""Self-supervised pretraining of the student's image encoder (option (b) of issue 7) on rendered frames.

Method: SimCLR-style contrastive learning (NT-Xent, Chen et al. 2020) where the two views of a sample
are the same G1 state rendered under two independently drawn looks of `g1_visual_dr` (materials and
colours of floor, tables, tray, objects and robot; lighting; camera extrinsics; table size), each then
put through its per-frame image randomisation (brightness, contrast, saturation, hue, blur, noise) and
a ±2 px shift. The encoder is pulled towards what the looks share, the scene's geometry, and away from
what they do not. The projection head is discarded; the encoder is saved in `ENCODER_FORMAT`
(`learners/student_nets.py`), which `StudentNetConfig(encoder="pretrained")` loads.

Frames come from `G1PlacePickEnv(obs_mode="dict")` driven by the scripted demonstrator (fresh starts,
40 s episodes: walk, place, grasp, turn), one state every 0.4 s.

Measure of use (`evaluate`): ridge probes from frozen features to privileged state (object, table and
palm positions relative to the robot; the stage) fit on training episodes and scored on held-out ones,
also under the held-out rig look, against the same encoder at its random initialisation.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from dexray.actors.envs import g1_obs as L
from dexray.learners.student_nets import ConvEncoder


@dataclass
class PretrainConfig:
    frames: int = 2000  # rendered states (two training looks and the rig look each)
    epochs: int = 60
    batch: int = 128
    lr: float = 1e-3
    weight_decay: float = 1e-5
    temperature: float = 0.1
    image_size: int = 64
    channels: list[int] = field(default_factory=lambda: [16, 32, 32, 64])
    feature_dim: int = 64
    proj_dim: int = 64
    stride: int = 4  # policy steps between recorded states (0.4 s)
    episode_seconds: float = 40.0  # the demonstrator walks, places, grasps and turns in ~40 s
    holdout: float = 0.2  # fraction of episodes kept out of training, for the probe
    seed: int = 0


# --- looks ------------------------------------------------------------------------------------------


class LookRenderer:
    """Head-camera frames of one model state under freshly drawn looks (g1_visual_dr's categories).

    Each look is applied to the model in place, the kinematics and camera recomputed for the current
    qpos, and the nominal look restored afterwards, so the physics never sees a randomised table."""

    def __init__(self, model, image_size: int, camera: str = "head_camera"):
        from dexray.actors.envs.g1_visual_dr import VisualDRConfig, VisualRandomizer
        from dexray.assets.g1.render import FrameRenderer

        self.m, self.camera = model, camera
        self.train = VisualRandomizer(model, VisualDRConfig.full(), camera)
        self.rig = VisualRandomizer(model, VisualDRConfig.rig(), camera)
        self.renderer = FrameRenderer(model, image_size, image_size)

    def render(self, data, rng: np.random.Generator, looks: int = 2, rig: bool = False) -> np.ndarray:
        """`looks` frames [looks, S, S, 3] under training looks, then one under the rig look if `rig`."""
        import mujoco

        frames = []
        try:
            for dr in [self.train] * looks + ([self.rig] if rig else []):
                dr.apply(rng)
                mujoco.mj_kinematics(self.m, data)
                mujoco.mj_camlight(self.m, data)
                frames.append(self.renderer.render(data, self.camera).copy())
        finally:
            self.train.restore()
            mujoco.mj_kinematics(self.m, data)
            mujoco.mj_camlight(self.m, data)
        return np.stack(frames)

    def close(self) -> None:
        self.renderer.close()


_YIQ = torch.tensor(
    [[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]], dtype=torch.float64
)
_LUMA = torch.tensor([0.299, 0.587, 0.114])


def augment_torch(frames: torch.Tensor, params: dict[str, np.ndarray], gen: torch.Generator) -> torch.Tensor:
    """`g1_visual_dr.augment` in batched torch (the numpy one took ~5 ms a frame here, too slow for training
    batches): brightness, contrast about the mean luma, saturation and hue in YIQ, 3-tap Gaussian blur,
    noise; same parameters, same formulas (tests/test_g1_student_nets.py compares the two)."""
    p = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in params.items()}
    col = lambda v: v.view(-1, 1, 1, 1)  # noqa: E731
    x = frames.float() / 255.0 + col(p["brightness"])
    mean = (x @ _LUMA).mean(dim=(1, 2)).view(-1, 1, 1, 1)
    x = (x - mean) * col(p["contrast"]) + mean
    a, s = 2.0 * np.pi * p["hue"].double(), p["saturation"].double()
    k = torch.zeros(len(a), 3, 3, dtype=torch.float64)
    k[:, 0, 0] = 1.0
    k[:, 1, 1], k[:, 1, 2], k[:, 2, 1], k[:, 2, 2] = s * a.cos(), -s * a.sin(), s * a.sin(), s * a.cos()
    m = (torch.linalg.inv(_YIQ) @ k @ _YIQ).float()
    x = torch.einsum("nhwc,ndc->nhwd", x, m)
    sigma = p["blur"].clamp_min(1e-6)
    g1 = torch.exp(-0.5 / sigma**2)
    w = col(g1 / (1.0 + 2.0 * g1))
    for dim in (1, 2):
        n = x.shape[dim]
        lo = torch.cat([x.narrow(dim, 0, 1), x.narrow(dim, 0, n - 1)], dim)
        hi = torch.cat([x.narrow(dim, 1, n - 1), x.narrow(dim, n - 1, 1)], dim)
        x = (1.0 - 2.0 * w) * x + w * (lo + hi)
    x = x + torch.randn(x.shape, generator=gen) * col(p["noise"])
    return (x.clamp(0.0, 1.0) * 255.0 + 0.5).to(torch.uint8)


def image_augment(
    frames, rng: np.random.Generator, gen: torch.Generator, look: str = "train", shift: int = 2
):
    """g1_visual_dr's per-frame image randomisation of uint8 frames [N, H, W, 3] (parameters drawn by
    its `sample_image_params`), then a random ±`shift` px translation (edges replicated)."""
    from dexray.actors.envs.g1_visual_dr import VisualDRConfig, sample_image_params

    cfg = VisualDRConfig.rig() if look == "rig" else VisualDRConfig.full()
    out = augment_torch(torch.as_tensor(frames), sample_image_params(rng, cfg, len(frames)), gen)
    if shift:
        n, h, w, _ = out.shape
        padded = F.pad(out.permute(0, 3, 1, 2).float(), (shift,) * 4, mode="replicate").to(torch.uint8)
        dy, dx = rng.integers(0, 2 * shift + 1, (2, n))
        out = torch.stack([padded[i, :, dy[i] : dy[i] + h, dx[i] : dx[i] + w] for i in range(n)]).permute(
            0, 2, 3, 1
        )
    return out


# --- frames -----------------------------------------------------------------------------------------


def collect_frames(cfg: PretrainConfig, bar=None) -> dict[str, np.ndarray]:
    """`cfg.frames` states of demonstrator episodes: ``views`` [N, 2, S, S, 3] uint8 (two training looks
    of each state), ``rig`` [N, S, S, 3] (the held-out rig look), ``privileged`` [N, 89], ``proprio``
    [N, 154], ``episode`` [N]. Image-level randomisation is left to training (`image_augment`)."""
    from dexray.actors.envs.g1_demo import ScriptedDemonstrator
    from dexray.actors.envs.g1_placepick import G1PlacePickEnv

    env = G1PlacePickEnv(obs_mode="dict", max_seconds=cfg.episode_seconds)
    demo = ScriptedDemonstrator()
    looks = LookRenderer(env.model, cfg.image_size)
    rng = np.random.default_rng(cfg.seed)
    cols: dict[str, list] = {"views": [], "rig": [], "privileged": [], "proprio": [], "episode": []}
    ep = 0
    try:
        while len(cols["views"]) < cfg.frames:
            obs, _ = env.reset(seed=cfg.seed * 100_003 + ep)
            demo.reset(env)
            t, done = 0, False
            while not done and len(cols["views"]) < cfg.frames:
                if t % cfg.stride == 0:
                    frames = looks.render(env.data, rng, looks=2, rig=True)
                    row = (frames[:2], frames[2], obs["privileged"], obs["proprio"], ep)
                    for key, v in zip(cols, row):
                        cols[key].append(v)
                    if bar is not None:
                        bar.advance(1, episode=ep)
                obs, _, term, trunc, _ = env.step(demo(env))
                t, done = t + 1, term or trunc
            ep += 1
    finally:
        looks.close()
        env.close()
    out = {k: np.asarray(v) for k, v in cols.items()}
    out["episode"] = out["episode"].astype(np.int32)
    return out


# --- training ---------------------------------------------------------------------------------------


def nt_xent(z1: torch.Tensor, z2: torch.Tensor, temperature: float) -> torch.Tensor:
    """SimCLR's loss: each view must pick its partner among the 2N − 1 other views of the batch."""
    z = F.normalize(torch.cat([z1, z2]), dim=1)
    n = z1.shape[0]
    sim = (z @ z.T / temperature).fill_diagonal_(float("-inf"))
    target = torch.cat([torch.arange(n, 2 * n), torch.arange(0, n)])
    return F.cross_entropy(sim, target)


def split(episode: np.ndarray, holdout: float) -> tuple[np.ndarray, np.ndarray]:
    """Train/held-out indices by whole episodes (the last `holdout` fraction of episodes is held out)."""
    eps = np.unique(episode)
    n_hold = max(1, int(round(holdout * len(eps)))) if len(eps) > 1 else 0
    held = np.isin(episode, eps[len(eps) - n_hold :])
    return np.flatnonzero(~held), np.flatnonzero(held)


def pretrain(cfg: PretrainConfig, data: dict[str, np.ndarray], bar=None):
    """Train an encoder on the training episodes' view pairs. Returns (encoder, initial encoder, curve,
    held-out loss before/after): curve is (update, mean training loss of the epoch) per epoch, and the
    held-out loss is NT-Xent on the held-out episodes with the same augmentation draws before and after."""
    torch.manual_seed(cfg.seed)
    enc = ConvEncoder(cfg.image_size, cfg.channels, cfg.feature_dim)
    init = ConvEncoder(cfg.image_size, cfg.channels, cfg.feature_dim)
    init.load_state_dict(enc.state_dict())
    proj = nn.Sequential(nn.Linear(cfg.feature_dim, 128), nn.ReLU(), nn.Linear(128, cfg.proj_dim))
    params = [*enc.parameters(), *proj.parameters()]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    train_idx, held_idx = split(data["episode"], cfg.holdout)
    views, held = data["views"][train_idx], data["views"][held_idx]
    n = len(views)
    batch = min(cfg.batch, n)
    per_epoch = max(1, n // batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, cfg.lr, total_steps=cfg.epochs * per_epoch, pct_start=0.1
    )

    def loss_of(v, rng, gen):
        a, b = (image_augment(v[:, i], rng, gen) for i in (0, 1))
        return nt_xent(proj(enc(a)), proj(enc(b)), cfg.temperature)

    @torch.no_grad()
    def held_loss():
        r, g = np.random.default_rng(cfg.seed + 1), torch.Generator().manual_seed(cfg.seed + 1)
        chunks = [held[i : i + batch] for i in range(0, len(held) - batch + 1, batch)] or [held]
        return float(np.mean([loss_of(c, r, g).item() for c in chunks]))

    before, curve, step = held_loss(), [], 0
    for epoch in range(cfg.epochs):
        perm = torch.randperm(n, generator=gen).numpy()
        losses = []
        for i in range(per_epoch):
            loss = loss_of(views[perm[i * batch : (i + 1) * batch]], rng, gen)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            losses.append(loss.item())
            step += 1
            if bar is not None:
                bar.advance(1, epoch=epoch, loss=losses[-1])
        curve.append((step, float(np.mean(losses))))
    return enc.eval(), init.eval(), curve, (before, held_loss())


# --- measures ---------------------------------------------------------------------------------------

_TABLES = L.slices(L.PRIVILEGED_LAYOUT)["tables"].start


def probe_targets(privileged: np.ndarray) -> dict[str, np.ndarray]:
    """The regression targets of the probe, and the stage label."""
    o = L.slices(L.PRIVILEGED_LAYOUT)["objects"].start
    return {
        "pick_object_pos": privileged[:, L.PICK_OBJECT_POSITION],
        "held_object_pos": privileged[:, o : o + 3],
        "table_edges": np.concatenate(
            [privileged[:, _TABLES : _TABLES + 3], privileged[:, _TABLES + 5 : _TABLES + 8]], 1
        ),
        "palms": privileged[:, L.slices(L.PRIVILEGED_LAYOUT)["palms"]],
        "stage": privileged[:, L.slices(L.PRIVILEGED_LAYOUT)["stage"]],
    }


@torch.no_grad()
def encode(enc: ConvEncoder, frames: np.ndarray, chunk: int = 256) -> np.ndarray:
    return np.concatenate(
        [enc(torch.as_tensor(frames[i : i + chunk])).numpy() for i in range(0, len(frames), chunk)]
    )


def ridge_r2(x_tr, y_tr, x_te, y_te, lam: float = 1.0) -> float:
    """Held-out R² (1 − SSE/SST, averaged over target columns) of a ridge fit on standardised features."""
    mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-6
    a, b = (x_tr - mu) / sd, (x_te - mu) / sd
    a, b = np.c_[a, np.ones(len(a))], np.c_[b, np.ones(len(b))]
    w = np.linalg.solve(a.T @ a + lam * np.eye(a.shape[1]), a.T @ y_tr)
    pred = b @ w
    sst = ((y_te - y_tr.mean(0)) ** 2).sum(0)
    keep = sst > 1e-9
    return float(np.mean(1 - ((y_te - pred) ** 2).sum(0)[keep] / sst[keep]))


def ridge_accuracy(x_tr, lab_tr, x_te, lab_te, lam: float = 1.0) -> float:
    """Held-out accuracy of a one-hot ridge classifier (argmax)."""
    mu, sd = x_tr.mean(0), x_tr.std(0) + 1e-6
    a, b = np.c_[(x_tr - mu) / sd, np.ones(len(x_tr))], np.c_[(x_te - mu) / sd, np.ones(len(x_te))]
    w = np.linalg.solve(a.T @ a + lam * np.eye(a.shape[1]), a.T @ lab_tr)
    return float(np.mean((b @ w).argmax(1) == lab_te.argmax(1)))


def look_invariance(feats_a: np.ndarray, feats_b: np.ndarray, seed: int = 0) -> dict[str, float]:
    """Mean cosine distance between two looks of the same state vs between different states (look A of
    one, look B of a random other), and their ratio (< 1: the looks of one state are closer)."""
    na = feats_a / np.linalg.norm(feats_a, axis=1, keepdims=True)
    nb = feats_b / np.linalg.norm(feats_b, axis=1, keepdims=True)
    same = 1 - (na * nb).sum(1)
    other = np.random.default_rng(seed).permutation(len(nb))
    other = np.where(other == np.arange(len(nb)), (other + 1) % len(nb), other)
    diff = 1 - (na * nb[other]).sum(1)
    return {
        "same_state": float(same.mean()),
        "other_state": float(diff.mean()),
        "ratio": float(same.mean() / diff.mean()),
    }


def evaluate(encoders: dict[str, ConvEncoder], data: dict[str, np.ndarray], cfg: PretrainConfig) -> dict:
    """Ridge probes from each named encoder's frozen features (and from 16×16 pixels) to privileged
    state, fit on the training episodes and scored on held-out episodes under training looks
    (``r2``) and under the held-out rig look (``r2_rig``); look invariance on the held-out episodes."""
    tr, te = split(data["episode"], cfg.holdout)
    rng, gen = np.random.default_rng(cfg.seed + 2), torch.Generator().manual_seed(cfg.seed + 2)
    a, b = (image_augment(data["views"][:, i], rng, gen).numpy() for i in (0, 1))
    rig = image_augment(data["rig"], rng, gen, look="rig", shift=0).numpy()
    y = probe_targets(data["privileged"])
    s = cfg.image_size // 16
    pixels = lambda f: f.reshape(len(f), 16, s, 16, s, 3).mean((2, 4)).reshape(len(f), -1) / 255.0  # noqa: E731
    feats = {name: (encode(e, a), encode(e, b), encode(e, rig)) for name, e in encoders.items()}
    feats["pixels16"] = (pixels(a), pixels(b), pixels(rig))
    out: dict = {"held_out_frames": int(len(te)), "train_frames": int(len(tr))}
    for name, (fa, fb, fr) in feats.items():
        row: dict = {"r2": {}, "r2_rig": {}}
        for k, v in y.items():
            if k == "stage":
                row["stage_accuracy"] = ridge_accuracy(fa[tr], v[tr], fa[te], v[te])
                row["stage_accuracy_rig"] = ridge_accuracy(fa[tr], v[tr], fr[te], v[te])
            else:
                row["r2"][k] = ridge_r2(fa[tr], v[tr], fa[te], v[te])
                row["r2_rig"][k] = ridge_r2(fa[tr], v[tr], fr[te], v[te])
        row["r2_mean"] = float(np.mean(list(row["r2"].values())))
        row["r2_rig_mean"] = float(np.mean(list(row["r2_rig"].values())))
        row["invariance"] = look_invariance(fa[te], fb[te], cfg.seed)
        row["invariance_rig"] = look_invariance(fa[te], fr[te], cfg.seed)
        out[name] = row
    return out


def loss_plot(
    path: str | Path, curve: list[tuple[int, float]], held: tuple[float, float], title: str
) -> Path:
    """Training loss per epoch, and the held-out loss before and after."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dexray.cluster.plots import save_figure

    fig, ax = plt.subplots(figsize=(4.2, 3.0))
    ax.plot([c[0] for c in curve], [c[1] for c in curve], lw=1.4, marker=".", label="train (epoch mean)")
    ax.plot([0, curve[-1][0]], list(held), "s", color="C3", label="held-out episodes")
    ax.legend(fontsize=8)
    ax.set_xlabel("update")
    ax.set_ylabel("NT-Xent loss")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=100)


def run_pretraining(
    out: str | Path, cfg: PretrainConfig, command: str, plot: str | Path | None = None, frames_file=None
) -> dict:
    """Render (or read `frames_file`), pretrain, probe, write the encoder file and the loss plot."""
    from dexray.cluster.progress import progress
    from dexray.learners.student_nets import save_encoder

    torch.set_num_threads(1)
    timings = {}
    t0 = time.perf_counter()
    if frames_file is not None and Path(frames_file).is_file():
        with np.load(frames_file) as z:
            data = {k: z[k] for k in z.files}
    else:
        with progress(cfg.frames, "render views") as bar:
            data = collect_frames(cfg, bar)
        if frames_file is not None:
            from dexray.cluster.rundir import atomic_path

            with atomic_path(frames_file) as tmp, open(tmp, "wb") as f:
                np.savez_compressed(f, **data)
    timings["frames_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    n_train = len(split(data["episode"], cfg.holdout)[0])
    steps = cfg.epochs * max(1, n_train // min(cfg.batch, n_train))
    with progress(steps, "pretrain encoder") as bar:
        enc, init, curve, (held_before, held_after) = pretrain(cfg, data, bar)
    timings["train_s"] = time.perf_counter() - t1
    probe = evaluate({"pretrained": enc, "random_init": init}, data, cfg)
    metrics = {
        "heldout_loss_initial": held_before,
        "heldout_loss_final": held_after,
        "train_loss_first_epoch": curve[0][1],
        "train_loss_last_epoch": curve[-1][1],
        "probe": probe,
        "frames": int(len(data["episode"])),
        "episodes": int(len(np.unique(data["episode"]))),
        "looks": "g1_visual_dr full (2 per state) + image augment + ±2 px shift; probe also on the rig look",
        **{k: round(v, 1) for k, v in timings.items()},
    }
    meta = {
        "method": "simclr-two-looks",
        "command": command,
        "pretrain_config": asdict(cfg),
        "metrics": metrics,
        "curve": curve,
    }
    save_encoder(out, enc, meta)
    plot = Path(plot) if plot else Path(out).with_name(Path(out).stem + "_loss.png")
    loss_plot(plot, curve, (held_before, held_after), f"SimCLR on {metrics['frames']} two-look G1 frames")
    metrics["plot"] = str(plot)
    return metrics
