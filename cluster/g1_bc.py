"""Demonstration-initialised PPO for the G1 teacher: behaviour cloning from the scripted demonstrator.

PPO from scratch needs 1e7–1e8 env steps here (days on two cores); starting it from a policy that
already completes cycles is the standard remedy (e.g. Rajeswaran et al. 2018, "DAPG"; Nair et al. 2018).
`record` writes (observation, demonstrator action, reward) data (`actors.envs.g1_bcdata`: DART noise,
DAgger rounds); `train_bc` fits the actor mean to the labels by MSE and the critic to the Monte-Carlo
returns, in the exact network PPO trains (`GaussianActorCritic`, the teacher's [512, 256, 128] ELU MLP),
and writes `bc.pt` (the init for `dexray g1 teacher train --init-bc`) and `teacher.npz` (evaluated
like any teacher). `BCAuxLoss` is the optional decaying BC term in the PPO loss during fine-tuning.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexray.cluster.errors import UserError

INIT_FORMAT = "dexray-g1-bc-init/1"


@dataclass
class BCConfig:
    name: str = "bc"
    data: list[str] = field(default_factory=list)  # BC data files (aggregated: DAgger rounds)
    hidden: list[int] = field(default_factory=lambda: [512, 256, 128])
    epochs: int = 40
    batch_size: int = 512
    lr: float = 1e-3
    lr_final: float = 1e-4  # cosine decay to this
    gamma: float = 0.998  # the teacher PPO's, for the critic's Monte-Carlo targets
    val_fraction: float = 0.1  # whole episodes held out
    eval_episodes: int = 0  # deterministic fresh-start episodes at the end (or: `dexray g1 teacher eval`)
    eval_cycles: int = 3
    seed: int = 0


def record(
    out: str | Path,
    episodes: int,
    seed: int = 0,
    noise: float = 0.0,
    policy: str | None = None,
    beta: float = 0.0,
    env=None,
) -> dict:
    """Record a BC data file (see `g1_bcdata.record_bc_data`); returns the episodes' statistics."""
    from dexray.actors.envs.g1_bcdata import record_bc_data
    from dexray.cluster.g1 import G1EnvConfig, TeacherPolicy, current_command
    from dexray.cluster.progress import progress

    env = env or G1EnvConfig()
    act = TeacherPolicy.load(policy).act if policy else None
    with progress(episodes, "G1 BC data") as bar:
        data, stats = record_bc_data(
            episodes,
            seed=seed,
            env_kwargs=env.env_kwargs(),
            noise=noise,
            policy=act,
            beta=beta,
            policy_name=str(policy) if policy else None,
            bar=bar,
            command=current_command(),
        )
    data.save(out)
    return {**stats, "samples": len(data)}


def _split(episode: np.ndarray, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    ids = np.unique(episode)
    rng = np.random.default_rng(seed)
    n_val = int(round(fraction * len(ids))) if len(ids) > 1 else 0
    val_ids = rng.choice(ids, size=n_val, replace=False) if n_val else np.zeros(0, dtype=ids.dtype)
    val = np.isin(episode, val_ids)
    return np.flatnonzero(~val), np.flatnonzero(val)


def fit_bc(net, obs, actions, returns, cfg: BCConfig, train_idx, val_idx, log=None) -> list[dict]:
    """Minimise actor-mean MSE to the labels and critic MSE to the returns; one row per epoch."""
    import math

    import torch

    obs_t, act_t, ret_t = (torch.as_tensor(a, dtype=torch.float32) for a in (obs, actions, returns))
    opt = torch.optim.Adam(list(net.actor.parameters()) + list(net.critic.parameters()), lr=cfg.lr)
    rng = np.random.default_rng(cfg.seed)
    rows = []

    def losses(idx) -> tuple[torch.Tensor, torch.Tensor]:
        o = obs_t[idx]
        return (net.actor(o) - act_t[idx]).pow(2).mean(), (net.value(o) - ret_t[idx]).pow(2).mean()

    steps_per_epoch = max(1, len(train_idx) // cfg.batch_size)
    total = cfg.epochs * steps_per_epoch
    step = 0
    for epoch in range(cfg.epochs):
        t0 = time.monotonic()
        perm = rng.permutation(train_idx)
        sums = np.zeros(2)
        for b in range(steps_per_epoch):
            lr = cfg.lr_final + 0.5 * (cfg.lr - cfg.lr_final) * (1 + math.cos(math.pi * step / total))
            for group in opt.param_groups:
                group["lr"] = lr
            a_loss, v_loss = losses(torch.from_numpy(perm[b * cfg.batch_size : (b + 1) * cfg.batch_size]))
            opt.zero_grad(set_to_none=True)
            (a_loss + v_loss).backward()
            opt.step()
            sums += [a_loss.item(), v_loss.item()]
            step += 1
        row = {
            "epoch": epoch + 1,
            "bc/train_action_mse": sums[0] / steps_per_epoch,
            "bc/train_value_mse": sums[1] / steps_per_epoch,
            "bc/lr": lr,
            "time/epoch_s": time.monotonic() - t0,
        }
        if len(val_idx):
            with torch.no_grad():
                va, vv = losses(torch.from_numpy(val_idx))
            row["bc/val_action_mse"], row["bc/val_value_mse"] = float(va), float(vv)
        rows.append(row)
        if log is not None:
            log(epoch + 1, row)
    return rows


def train_bc(cfg: BCConfig, run_root: str = "runs", command: str | None = None):
    """Clone the demonstrator; returns (run directory, bc.pt path, evaluation of the cloned policy)."""
    import torch

    from dexray.actors.envs.g1_bcdata import BCData
    from dexray.actors.envs.g1_obs import ACTION_DIM, OBS_LAYOUT, TEACHER_DIM
    from dexray.cluster.config import save_config
    from dexray.cluster.g1 import TeacherPolicy, TeacherTrainConfig, _policy_meta, current_command
    from dexray.cluster.metrics import MetricsLogger
    from dexray.cluster.rundir import RunDir, atomic_path
    from dexray.learners.networks import GaussianActorCritic

    if not cfg.data:
        raise UserError("BC needs at least one data file (--data)")
    command = command or current_command()
    data = BCData.concat([BCData.load(p) for p in cfg.data])
    if data.meta.get("action_mode") != "delta":
        raise UserError(f"BC data of action mode {data.meta.get('action_mode')!r}; the teacher is delta")
    torch.set_num_threads(1)
    torch.manual_seed(cfg.seed)
    run = RunDir.create("g1", cfg.name, root=run_root)
    save_config(cfg, run.config_path)
    net = GaussianActorCritic(TEACHER_DIM, ACTION_DIM, list(cfg.hidden), 0.5)
    returns = data.returns(cfg.gamma)
    train_idx, val_idx = _split(data.arrays["episode"], cfg.val_fraction, cfg.seed)
    t0 = time.monotonic()
    with MetricsLogger(run, tensorboard=False) as logger:
        rows = fit_bc(
            net,
            data.arrays["obs"],
            data.arrays["action"],
            returns,
            cfg,
            train_idx,
            val_idx,
            log=lambda step, row: logger.log(step, **row),
        )
    fit_s = time.monotonic() - t0
    sources = [str(Path(p).expanduser().resolve()) for p in cfg.data]
    init = {
        "format": INIT_FORMAT,
        "obs_layout": OBS_LAYOUT,
        "obs_dim": TEACHER_DIM,
        "hidden": list(cfg.hidden),
        "actor": net.actor.state_dict(),
        "critic": net.critic.state_dict(),
        "dataset": sources,
        "samples": len(data),
        "gamma": cfg.gamma,
    }
    init_path = run.path / "bc.pt"
    with atomic_path(init_path) as tmp:
        torch.save(init, tmp)
    teacher_cfg = TeacherTrainConfig(name=cfg.name)
    teacher_cfg.ppo.hidden = list(cfg.hidden)
    policy = TeacherPolicy.from_actor_state(
        {k: v.detach().numpy() for k, v in net.state_dict().items()},
        _policy_meta(teacher_cfg, command, {"bc_samples": len(data), "bc_data": sources, "env_steps": 0}),
    )
    final = {}
    if cfg.eval_episodes > 0:
        from dexray.cluster.g1 import evaluate_teacher

        final = evaluate_teacher(policy.act, cfg.eval_episodes, cfg.eval_cycles)
    policy.meta["eval"] = final
    policy.save(run.path / "teacher.npz")
    _write_report(run, cfg, data, rows, final, fit_s, command)
    return run, init_path, final


def _write_report(run, cfg: BCConfig, data, rows, final, fit_s: float, command: str) -> None:
    from dexray.cluster.plots import plot_learning_curves
    from dexray.cluster.rundir import atomic_write_text

    keys = [k for k in ("bc/train_action_mse", "bc/val_action_mse", "bc/val_value_mse") if k in rows[-1]]
    plot_learning_curves(run.metrics_csv, run.plots_dir / "bc_curves.png", keys, x="step")
    stats = [p.get("stats", {}) for p in data.meta.get("parts", [data.meta])]
    recorded = ", ".join(f"{s.get('cycle_success', float('nan')):.3f}" for s in stats)
    lines = [
        f"# G1 teacher BC {cfg.name}",
        "",
        f"- data: {', '.join(cfg.data)} ({len(data)} samples, {len(np.unique(data.arrays['episode']))} "
        f"episodes; cycle success while recording: {recorded})",
        f"- fit: {cfg.epochs} epochs in {fit_s:.0f} s; final action MSE train "
        f"{rows[-1]['bc/train_action_mse']:.4g}, val {rows[-1].get('bc/val_action_mse', float('nan')):.4g}",
        f"- init for PPO: `{run.path / 'bc.pt'}`; policy: `{run.path / 'teacher.npz'}`",
        f"- command: `{command}`",
        "",
        "| evaluation of the cloned policy (deterministic, fresh starts) | value |",
        "|---|---|",
        *[f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |" for k, v in final.items()],
    ]
    atomic_write_text(run.report_path, "\n".join(lines) + "\n")


def load_bc_init(path: str | Path, hidden: list[int]) -> dict:
    """The actor and critic weights of a BC run, checked against the layout and network PPO uses."""
    import torch

    from dexray.actors.envs.g1_obs import OBS_LAYOUT, TEACHER_DIM

    path = Path(path)
    if path.is_dir():
        path = path / "bc.pt"
    if not path.is_file():
        raise UserError(f"BC init not found: {path}")
    try:
        init = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 (any unreadable file is the same user mistake)
        raise UserError(f"{path} is not a dexray G1 BC init ({type(err).__name__})") from None
    if not isinstance(init, dict) or init.get("format") != INIT_FORMAT:
        raise UserError(f"{path}: not a {INIT_FORMAT!r} file")
    if init.get("obs_layout") != OBS_LAYOUT or init.get("obs_dim") != TEACHER_DIM:
        raise UserError(
            f"{path} was trained on observation layout {init.get('obs_layout')!r} "
            f"({init.get('obs_dim')} inputs); this env is {OBS_LAYOUT!r} ({TEACHER_DIM})"
        )
    if list(init.get("hidden", [])) != list(hidden):
        raise UserError(f"{path} has hidden layers {init.get('hidden')}, the PPO config {list(hidden)}")
    return init


class BCAuxLoss:
    """``coef · (1 − k / decay)`` times the actor-mean MSE on a random minibatch of demonstrator data at
    PPO iteration k (counted from this run's start), none once the weight reaches 0."""

    def __init__(self, data: list[str] | str, coef: float, decay: int, seed: int = 0, batch: int = 256):
        import torch

        from dexray.actors.envs.g1_bcdata import BCData

        paths = [data] if isinstance(data, str) else list(data)
        d = BCData.concat([BCData.load(p) for p in paths])
        self.obs = torch.as_tensor(d.arrays["obs"], dtype=torch.float32)
        self.act = torch.as_tensor(d.arrays["action"], dtype=torch.float32)
        self.coef, self.decay, self.batch = coef, max(1, decay), batch
        self.gen = torch.Generator().manual_seed(seed)

    def weight(self, k: int) -> float:
        return self.coef * max(0.0, 1.0 - k / self.decay)

    def at(self, k: int):
        import torch

        w = self.weight(k)
        if w <= 0:
            return None

        def loss(policy):
            idx = torch.randint(len(self.obs), (self.batch,), generator=self.gen)
            return w * (policy.actor(self.obs[idx]) - self.act[idx]).pow(2).mean()

        return loss
