"""The rig stages of the piano pipeline: Stage 1 refinement, Stage 2 residual TD3, and the evaluation.

All three play the song on the simulated rig (``actors/hardware/piano_rig.py``) with the run's gap. Stages 1
and 2 share one interaction budget in rig steps (``rig.budget_steps``, 18,000 = 30 min at 10 Hz): Stage 1
records what it used in ``stage1/refinement.json`` and HandelBot's Stage 2 gets the rest; residual RL from
π_sim or from scratch (no Stage 1) gets the whole budget. The final evaluation (5 deterministic episodes per
method) is the measurement and is not charged to the budget.

Stage 2 ("resrl"): the rig actor is this process — it runs episodes on the rig with the residual controller
and streams transitions, ``transition_batch`` at a time, to the learner, a Ray actor (``OffPolicyLearner``
with TD3), asking it for ``utd`` updates per transition without waiting; it fetches the newest actor weights
before each episode. Every ``eval_every`` training episodes one deterministic episode (no noise) scores the
current policy; the best-scoring weights (the zero residual, i.e. the base, included) are kept.

Variants (``--variant``): ``handelbot`` (base τ*, the refined trajectory), ``resrl_sim`` (base τ_sim),
``resrl_scratch`` (no initialisation: the nominal pose held), each with the config's γ and guided-noise
probability; ablations are the same variants under another name with ``--set resrl.td3.gamma=…`` or
``--set resrl.residual.guided_prob=…``.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dexray.cluster.errors import UserError
from dexray.cluster.piano import PianoConfig, load_sim_policy, load_trajectory, save_trajectory

BASES = {"handelbot": "refined", "resrl_sim": "sim", "resrl_scratch": "none"}


def _rig(cfg: PianoConfig, run, stage: str, budget: int | None = None):
    from dexray.actors.hardware.piano_rig import PianoRig

    record = Path(run.recordings_dir) / f"{stage}.mcap" if cfg.rig.record else None
    rig_cfg = replace(cfg.rig.rig, step_timeout_s=cfg.rig.rig.step_timeout_s)
    return PianoRig(cfg.rig.gap, rig_cfg, record=record, budget=budget)


def _stage_dir(run, stage: str) -> Path:
    p = Path(run.path) / stage
    p.mkdir(parents=True, exist_ok=True)
    return p


def _write_json(path: Path, obj) -> None:
    from dexray.cluster.rundir import atomic_write_text

    atomic_write_text(path, json.dumps(obj, indent=2, default=_jsonable) + "\n")


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"{type(v).__name__} is not JSON serialisable")


def sim_trajectory(run) -> dict:
    return load_trajectory(Path(run.path) / "stage0" / "trajectory_sim.npz")


# ---------------------------------------------------------------------------------------------------- Stage 1


def refine(cfg: PianoConfig, run, bar=None) -> dict:
    """Stage 1 on the rig; writes stage1/trajectory_refined.npz and stage1/refinement.json."""
    from dexray.actors.hardware.piano_controllers import OpenLoop
    from dexray.assets.piano.songs import get_song
    from dexray.learners.piano_refinement import refine as run_refinement

    song = get_song(cfg.song)
    tau = sim_trajectory(run)["fingers"]
    out = _stage_dir(run, "stage1")
    with _rig(cfg, run, "stage1", budget=cfg.rig.budget_steps) as rig:

        def execute(traj: np.ndarray) -> np.ndarray:
            return rig.run_episode(song, OpenLoop(traj), seed=rig.episodes).pressed

        def on_iteration(row: dict) -> None:
            if bar is not None:
                bar.advance(1, f1=row["f1"])

        result = run_refinement(
            tau, song, rig.scene.layout.key_y, execute, cfg.refine, rig.scene.finger_range, on_iteration
        )
        steps = rig.steps
    save_trajectory(
        out / "trajectory_refined.npz",
        {
            "fingers": result.trajectory,
            "f1": result.best_metrics["f1"],
            "iteration": result.best_iteration,
            "pressed_first": result.pressed[0],  # τ_sim as the rig played it (the first iteration)
            "pressed_best": result.pressed[result.best_iteration - 1],
        },
    )
    summary = {
        "song": song.name,
        "rig_steps": steps,
        "budget_steps": cfg.rig.budget_steps,
        "best_iteration": result.best_iteration,
        "best": result.best_metrics,
        "history": result.history,
    }
    _write_json(out / "refinement.json", summary)
    return summary


def stage1_steps(run) -> int:
    p = Path(run.path) / "stage1" / "refinement.json"
    return int(json.loads(p.read_text())["rig_steps"]) if p.is_file() else 0


# ---------------------------------------------------------------------------------------------------- Stage 2


def base_trajectory(run, base: str, scene, horizon: int) -> np.ndarray:
    if base == "refined":
        p = Path(run.path) / "stage1" / "trajectory_refined.npz"
        if not p.is_file():
            raise UserError(f"{run.path} has no refined trajectory (run `dexray piano refine` first)")
        return load_trajectory(p)["fingers"]
    if base == "sim":
        return sim_trajectory(run)["fingers"]
    if base == "none":
        return np.tile(scene.finger_nominal, (horizon, 1))
    raise UserError(f"unknown residual base {base!r}; choose from refined, sim, none")


def variant_base(variant: str) -> str:
    base = BASES.get(variant.split("-")[0])
    if base is None:
        raise UserError(
            f"unknown variant {variant!r}; start it with one of {sorted(BASES)} (e.g. handelbot-p0)"
        )
    return base


def stage2_budget(cfg: PianoConfig, run, variant: str) -> tuple[int, int]:
    """(rig steps Stage 1 used, rig steps left for this Stage-2 variant): only HandelBot ran Stage 1."""
    used = stage1_steps(run) if variant_base(variant) == "refined" else 0
    return used, cfg.rig.budget_steps - used


def _small_actor_init(learner) -> None:
    """Scale the actor's output layer by 0.01 (and its target): first residuals ≈ 0, the base plays."""
    import ray

    state = ray.get(learner.state_dict.remote(False))
    for name in ("actor", "actor_target"):
        sd = state["algo"][name]
        last = sorted({k.rsplit(".", 1)[0] for k in sd}, key=lambda n: int(n.split(".")[-1]))[-1]
        sd[f"{last}.weight"] = sd[f"{last}.weight"] * 0.01
        sd[f"{last}.bias"] = sd[f"{last}.bias"] * 0.0
    ray.get(learner.load_state_dict.remote(state))


def resrl(cfg: PianoConfig, run, variant: str = "handelbot", address: str | None = None, bar=None) -> dict:
    """Stage 2 (module doc); writes stage2/<variant>/{residual.npz, resrl.json, metrics.csv}."""
    import ray

    from dexray.actors.rollout import TrajectoryBatch
    from dexray.assets.piano.scene import build_scene
    from dexray.assets.piano.songs import get_song
    from dexray.cluster.metrics import MetricsLogger
    from dexray.cluster.rundir import RunDir
    from dexray.cluster.runtime import Demand, check_fits, connect
    from dexray.learners.learner_actor import OffPolicyLearner
    from dexray.learners.piano_residual import (
        ResidualController,
        episode_directions,
        numpy_actor,
        obs_dim,
    )

    base_kind = variant_base(variant)
    song = get_song(cfg.song)
    scene = build_scene(cfg.rig.gap.scene_params())
    base = base_trajectory(run, base_kind, scene, song.horizon)
    used, budget = stage2_budget(cfg, run, variant)
    if budget < song.horizon:
        raise UserError(f"no rig budget left for Stage 2 ({used} of {cfg.rig.budget_steps} steps used)")
    rc = cfg.resrl
    connect(address)
    check_fits([Demand("learner", {"CPU": rc.learner_cpus})])
    od, ad = obs_dim(rc.residual), 18
    learner = ray.remote(num_cpus=rc.learner_cpus)(OffPolicyLearner).remote("td3", od, ad, rc.td3, rc.seed)
    _small_actor_init(learner)
    out = _stage_dir(run, f"stage2/{variant}")
    nominal, jrange = scene.finger_nominal, scene.finger_range
    key_y = scene.layout.key_y
    rng = np.random.default_rng(rc.seed)
    history, evals = [], []
    transitions = 0
    best = {"f1": -1.0, "weights": None, "episode": -1, "rig_steps": 0}
    directions = None
    pending: list = []

    def send(chunk) -> None:
        nonlocal transitions
        o, a, r, o2, d = chunk
        n = len(r)
        batch = TrajectoryBatch(
            obs=o[None],
            actions=a[None],
            rewards=r[None],
            next_obs=o2[None],
            terminated=d[None],
            truncated=np.zeros((1, n), bool),
        )
        learner.add.remote(batch)
        transitions += n
        if transitions >= rc.learning_starts:
            pending.append(learner.train.remote(int(round(rc.utd * n))))

    def controller(weights, sigma: float, explore: bool):
        actor = numpy_actor(weights) if weights is not None and transitions >= rc.learning_starts else None
        return ResidualController(
            base,
            nominal,
            jrange,
            rc.residual,
            actor=actor,
            sigma=sigma if explore else 0.0,
            directions=directions,
            seed=int(rng.integers(1 << 31)),
            sink=send if explore else None,
            sink_every=rc.transition_batch,
        )

    start = time.monotonic()
    with (
        MetricsLogger(RunDir(out), tensorboard=False) as logger,
        _rig(cfg, run, f"stage2-{variant}", budget) as rig,
    ):
        weights, episode = None, 0

        def evaluate(tag: str) -> dict:
            ctrl = controller(weights, 0.0, False)
            ep = rig.run_episode(song, ctrl, seed=10_000 + episode)
            m = ep.metrics
            row = {"episode": episode, "rig_steps": rig.steps + used, "f1": m["f1"], "kind": tag}
            evals.append({**row, "precision": m["precision"], "recall": m["recall"]})
            logger.log(
                rig.steps + used,
                **{"eval/f1": m["f1"], "eval/precision": m["precision"], "eval/recall": m["recall"]},
            )
            if m["f1"] > best["f1"]:
                w = None if ctrl.actor is None else {k: v.copy() for k, v in weights.items()}
                best.update(f1=m["f1"], weights=w, episode=episode, rig_steps=rig.steps + used)
            return m

        evaluate("base")  # episode 0: the zero residual, the base as it plays on the rig
        while rig.steps + song.horizon <= budget:
            sigma = rc.residual.noise_start + (rc.residual.noise_end - rc.residual.noise_start) * min(
                1.0, rig.steps / max(rc.residual.noise_anneal_steps, 1)
            )
            ctrl = controller(weights, sigma, True)
            ep = rig.run_episode(song, ctrl, seed=episode)  # streams its transitions to the learner
            tr = ctrl.transitions()
            directions = episode_directions(ep.pressed, song, key_y)
            episode += 1
            metrics = {}
            if pending:
                metrics = ray.get(pending[-1])
                pending.clear()
            weights, _ = ray.get(learner.weights.remote())
            row = {
                "train/f1": ep.metrics["f1"],
                "train/return": float(tr[2].sum()),
                "train/sigma": sigma,
                "train/guided_steps": ctrl.guided_steps,
                **{f"learner/{k}": v for k, v in metrics.items()},
            }
            history.append({"episode": episode, "rig_steps": rig.steps + used, **row})
            logger.log(rig.steps + used, **row)
            if bar is not None:
                bar.advance(song.horizon, f1=ep.metrics["f1"], best=best["f1"])
            if episode % rc.eval_every == 0 and rig.steps + song.horizon <= budget:
                evaluate("policy")
        steps = rig.steps
    ray.kill(learner)
    save_residual(out / "residual.npz", best["weights"], base, variant, cfg, best)
    summary = {
        "song": song.name,
        "variant": variant,
        "base": base_kind,
        "stage1_rig_steps": used,
        "stage2_rig_steps": steps,
        "total_rig_steps": used + steps,
        "budget_steps": cfg.rig.budget_steps,
        "transitions": transitions,
        "gamma": rc.td3.gamma,
        "guided_prob": rc.residual.guided_prob,
        "best_eval_f1": best["f1"],
        "best_episode": best["episode"],
        "best_at_rig_steps": best["rig_steps"],
        "wall_s": time.monotonic() - start,
        "evals": evals,
        "history": history,
    }
    _write_json(out / "resrl.json", summary)
    return summary


def save_residual(
    path: Path, weights: dict | None, base: np.ndarray, variant: str, cfg: PianoConfig, best: dict
):
    arrays = {"base": base, "has_actor": np.asarray(weights is not None)}
    if weights is not None:
        arrays |= {f"w:{k}": v for k, v in weights.items()}
    arrays["meta"] = np.asarray(
        json.dumps({"variant": variant, "best_f1": best["f1"], "episode": best["episode"]})
    )
    save_trajectory(path, arrays)


def load_residual(path: Path):
    """(base (T, 30), actor or None) of a saved Stage-2 result."""
    from dexray.learners.piano_residual import numpy_actor

    if not path.is_file():
        raise UserError(f"no Stage-2 result at {path} (run `dexray piano resrl` first)")
    with np.load(path, allow_pickle=False) as z:
        base = z["base"]
        weights = {k[2:]: z[k] for k in z.files if k.startswith("w:")}
    return base, (numpy_actor(weights) if weights else None)


# ------------------------------------------------------------------------------------------------ evaluation

METHODS = (
    "pi_sim_open_loop",
    "pi_sim_closed_loop",
    "hybrid",
    "refined",
    "resrl_scratch",
    "resrl_sim",
    "handelbot",
)


def _controllers(cfg: PianoConfig, run, scene, song) -> dict:
    """Every method this run has what it needs for: name → controller factory."""
    from dexray.actors.hardware.piano_controllers import Hybrid, OpenLoop, SimPolicyClosedLoop
    from dexray.learners.piano_residual import ResidualController

    out = {}
    stage0 = Path(run.path) / "stage0"
    if (stage0 / "trajectory_sim.npz").is_file():
        tau = sim_trajectory(run)["fingers"]
        out["pi_sim_open_loop"] = lambda: OpenLoop(tau)
    if (stage0 / "policy_best.pt").is_file():
        act, env_kwargs, _ = load_sim_policy(stage0 / "policy_best.pt")
        out["pi_sim_closed_loop"] = lambda: SimPolicyClosedLoop(act, env_kwargs, scene)
        out["hybrid"] = lambda: Hybrid(act, env_kwargs)
    refined = Path(run.path) / "stage1" / "trajectory_refined.npz"
    if refined.is_file():
        tau_star = load_trajectory(refined)["fingers"]
        out["refined"] = lambda: OpenLoop(tau_star)
    stage2 = Path(run.path) / "stage2"
    if stage2.is_dir():
        for d in sorted(p for p in stage2.iterdir() if (p / "residual.npz").is_file()):
            base, actor = load_residual(d / "residual.npz")
            out[d.name] = lambda base=base, actor=actor: ResidualController(
                base, scene.finger_nominal, scene.finger_range, cfg.resrl.residual, actor=actor
            )
    return out


def evaluate_run(
    cfg: PianoConfig, run, methods: list[str] | None = None, episodes: int | None = None, bar=None
) -> dict:
    """Per method: mean F1 / precision / recall (overall, per hand) over deterministic rig episodes, plus the
    simulation's own F1 of π_sim; the first episode's key record for the rasters."""
    from dexray.actors.envs.piano import episode_metrics
    from dexray.assets.piano.scene import build_scene
    from dexray.assets.piano.songs import get_song

    song = get_song(cfg.song)
    scene = build_scene(cfg.rig.gap.scene_params())
    factories = _controllers(cfg, run, scene, song)
    if methods:
        missing = [m for m in methods if m not in factories]
        if missing:
            raise UserError(f"{run.path} has nothing to evaluate for {missing}; it has {sorted(factories)}")
        factories = {m: factories[m] for m in methods}
    n = episodes or cfg.rig.eval_episodes
    results: dict = {"song": song.name, "methods": {}, "rasters": {}}
    sim = sim_trajectory(run) if (Path(run.path) / "stage0" / "trajectory_sim.npz").is_file() else None
    if sim is not None:
        results["methods"]["sim"] = {
            **episode_metrics(sim["pressed"], song.goal()),
            "episodes": 1,
            "where": "simulation",
        }
        results["rasters"]["sim"] = sim["pressed"]
    cache = EvalCache(cfg, run, n)
    todo = {}
    for name, make in factories.items():
        hit = cache.get(name)
        if hit is None:
            todo[name] = make
            continue
        results["methods"][name], results["rasters"][name] = hit
        if bar is not None:
            bar.advance(n, method=name, f1=hit[0]["f1"])
    if not todo:
        return results
    with _rig(cfg, run, "eval") as rig:
        for name, make in todo.items():
            rows = []
            for e in range(n):
                ep = rig.run_episode(song, make(), seed=20_000 + e)
                rows.append(ep.metrics)
                if e == 0:
                    results["rasters"][name] = ep.pressed
                if bar is not None:
                    bar.advance(1, method=name, f1=ep.metrics["f1"])
            mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
            mean["f1_std"] = float(np.std([r["f1"] for r in rows]))
            results["methods"][name] = {**mean, "episodes": n, "where": "rig"}
            cache.put(name, results["methods"][name], results["rasters"][name])
    return results


WALL_CLOCK_KEYS = ("midi_timeout_s", "target_timeout_s", "watchdog_s", "step_timeout_s")


def _without_wall_clock(d):
    """The config without the rig's wall-time watchdogs: they stop a stalled rig but do not change what a
    completed episode scores, so a run whose timeouts were raised on a loaded machine keeps its cache."""
    if isinstance(d, dict):
        return {k: _without_wall_clock(v) for k, v in d.items() if k not in WALL_CLOCK_KEYS}
    return d


class EvalCache:
    """``<run>/eval/cache/<method>.npz``: one method's evaluation, reused while its artifact file (mtime and
    size), the episode count and the rig / residual config are unchanged, so ``dexray piano eval`` over all
    songs does not replay methods already scored after their stage finished (the rig episodes are seeded)."""

    def __init__(self, cfg: PianoConfig, run, episodes: int):
        from dexray.cluster.config import config_to_dict

        self.dir = Path(run.path) / "eval" / "cache"
        self.run = Path(run.path)
        self.base = {
            "episodes": episodes,
            "rig": _without_wall_clock(config_to_dict(cfg.rig)),
            "residual": config_to_dict(cfg.resrl.residual),
        }

    def artifact(self, method: str) -> Path:
        if method == "pi_sim_open_loop":
            return self.run / "stage0" / "trajectory_sim.npz"
        if method in ("pi_sim_closed_loop", "hybrid"):
            return self.run / "stage0" / "policy_best.pt"
        if method == "refined":
            return self.run / "stage1" / "trajectory_refined.npz"
        return self.run / "stage2" / method / "residual.npz"

    def key(self, method: str) -> str:
        import hashlib

        st = self.artifact(method).stat()
        blob = {**self.base, "method": method, "mtime_ns": st.st_mtime_ns, "size": st.st_size}
        return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()

    def get(self, method: str) -> tuple[dict, np.ndarray] | None:
        p = self.dir / f"{method}.npz"
        if not p.is_file():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                if str(z["key"]) != self.key(method):
                    return None
                return json.loads(str(z["metrics"])), z["raster"]
        except (OSError, ValueError, KeyError):
            return None

    def put(self, method: str, metrics: dict, raster: np.ndarray) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        save_trajectory(
            self.dir / f"{method}.npz",
            {"key": self.key(method), "metrics": json.dumps(metrics), "raster": np.asarray(raster, bool)},
        )
