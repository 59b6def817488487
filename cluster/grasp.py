"""`dexray grasp ...`: Contact-Field grasp datasets fanned out over grasp workers on a Ray cluster.

The driver builds (or loads from the cache) each hand's Contact Field once, puts its arrays in the object
store, and hands (hand, object, shard) units to a pool of workers; every finished unit is written as
one Parquet shard by the driver, with the manifest updated after it. A rerun skips finished units; a
killed worker is restarted by Ray and its unit resubmitted, so at most that unit's work is redone.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from dexray.cluster.errors import UserError
from dexray.planners.grasp.contact_field import FieldParams
from dexray.planners.grasp.pipeline import SynthesisParams
from dexray.planners.grasp.search import SearchParams

HANDS = ("allegro", "leap", "shadow", "dclaw")


@dataclass
class GraspRunConfig:
    grasps_per_object: int = 100
    shard_size: int = 50  # grasps per work unit (and shard)
    num_workers: int = 2
    worker_cpus: float = 1.0
    seed: int = 0
    validate: bool = True
    n_contact: int = 2
    batch: int = 256
    field: dict = field(default_factory=lambda: asdict(FieldParams()))

    def synthesis(self) -> SynthesisParams:
        return SynthesisParams(batch=self.batch, search=SearchParams(n_contact=self.n_contact))


def resolve(hands: str, objects: str) -> tuple[list[str], list[str]]:
    from dexray.assets.hands.registry import list_hands
    from dexray.assets.objects import list_objects

    hand_list = list(list_hands()) if hands == "all" else [h.strip() for h in hands.split(",") if h.strip()]
    for h in hand_list:
        if h not in list_hands():
            raise UserError(f"unknown hand {h!r}; known hands: {', '.join(list_hands())}")
    obj_list = list_objects() if objects == "all" else [o.strip() for o in objects.split(",") if o.strip()]
    for o in obj_list:
        if o not in list_objects() and not o.lower().endswith((".obj", ".stl", ".ply")):
            raise UserError(f"unknown object {o!r}; library objects: {', '.join(list_objects())}")
    return hand_list, obj_list


def hand_setups(hand_names: list[str], cfg: GraspRunConfig) -> dict:
    """Per hand: synthesis parameters and its Contact Field (built once, cached by content hash)."""
    from dexray.actors.grasp_worker import HandSetup
    from dexray.planners.grasp.contact_field import cached_field
    from dexray.planners.grasp.registry import grasp_hand

    setups = {}
    for name in hand_names:
        hand, _ = grasp_hand(name)
        n_contact = min(cfg.n_contact, hand.n_fingers)
        params = replace(cfg.synthesis(), search=replace(cfg.synthesis().search, n_contact=n_contact))
        field_ = cached_field(hand.kin, hand.patches, FieldParams(**cfg.field), hand.model_hash, name=name)
        setups[name] = (HandSetup(name, params, field_.arrays(), field_.meta), hand.model_hash)
    return setups


def work_units(hands, objects, cfg: GraspRunConfig):
    from dexray.actors.grasp_worker import WorkUnit

    per = max(1, cfg.shard_size)
    shards = -(-cfg.grasps_per_object // per)
    units = []
    for h in hands:
        for o in objects:
            for s in range(shards):
                n = min(per, cfg.grasps_per_object - s * per)
                seed = int(hashlib.sha256(f"{cfg.seed}/{h}/{o}/{s}".encode()).hexdigest()[:8], 16)
                units.append(WorkUnit(h, o, s, n, seed))
    return units


def generate(hands: list[str], objects: list[str], cfg: GraspRunConfig, out: str, address: str | None = None,
             on_unit=None) -> dict:  # fmt: skip
    """Generate (or complete) the dataset at ``out``; returns the manifest's totals."""
    import ray

    from dexray.actors.grasp_worker import remote_grasp_worker
    from dexray.cluster.dataset import ShardedDataset
    from dexray.cluster.progress import progress
    from dexray.cluster.runtime import Demand, check_fits, connect
    from dexray.planners.grasp.registry import grasp_object
    from dexray.planners.grasp.validate import PROTOCOL

    objs = {o: grasp_object(o) for o in objects}  # validates every object before anything is written
    setups = hand_setups(hands, cfg)
    identity = {
        "hands": {h: setups[h][1] for h in hands},
        "objects": {o: objs[o].content_hash for o in objects},
        "config": asdict(cfg) | {"num_workers": None, "worker_cpus": None},  # scheduling is not identity
        "validation": PROTOCOL if cfg.validate else None,  # rows validated otherwise must not be mixed in
    }
    ds = ShardedDataset(out, "grasps", identity, info={"code_version": _version()})
    units = [u for u in work_units(hands, objects, cfg) if not ds.done(u.id)]
    total = sum(u.grasps for u in work_units(hands, objects, cfg))
    if units:
        connect(address)
        check_fits([Demand("grasp worker", {"CPU": cfg.worker_cpus}, cfg.num_workers)])
        # one object-store copy of the Contact Fields; workers (and restarted workers) fetch it by reference
        setup_ref = ray.put({h: setups[h][0] for h in hands})
        worker_cls = remote_grasp_worker(num_cpus=cfg.worker_cpus)
        workers = [
            worker_cls.options(scheduling_strategy="SPREAD").remote([setup_ref], cfg.validate)
            for _ in range(min(cfg.num_workers, len(units)))
        ]
        done_before = total - sum(u.grasps for u in units)
        with progress(total, "grasp dataset", start=done_before) as bar:
            _run_pool(workers, units, ds, bar, on_unit)
        for w in workers:
            ray.kill(w)
    totals = _totals(ds)
    ds.set_totals(totals)
    return totals


def _run_pool(workers, units, ds, bar, on_unit) -> None:
    """Keep every worker busy; a unit whose worker died goes back to the queue (Ray restarts the actor)."""
    import ray

    queue = list(units)
    running = {}
    for w in workers:
        if queue:
            u = queue.pop(0)
            running[w.generate.remote(u)] = (w, u)
    while running:
        ready, _ = ray.wait(list(running), num_returns=1)
        ref = ready[0]
        worker, unit = running.pop(ref)
        try:
            table, stats = ray.get(ref)
        except ray.exceptions.RayActorError:
            queue.insert(0, unit)  # lost with its worker: redo it
            stats = None
        if stats is not None:
            ds.write(unit.id, table, stats)
            bar.advance(unit.grasps, valid_per_s=stats["valid"] / max(stats["synthesis_s"], 1e-9))
            if on_unit is not None:
                on_unit(unit, workers)
        if queue:
            u = queue.pop(0)
            running[worker.generate.remote(u)] = (worker, u)


def _totals(ds) -> dict:
    shards = ds.manifest["shards"].values()
    synth = sum(s["synthesis_s"] for s in shards)
    valid = sum(s["valid"] for s in shards)
    stage_s: dict[str, float] = {}
    for s in shards:
        for k, v in s["stage_s"].items():
            stage_s[k] = stage_s.get(k, 0.0) + v
    return {
        "grasps": valid,
        "synthesis_s": synth,
        "validation_s": sum(s["validation_s"] for s in shards),
        "valid_grasps_per_worker_s": valid / synth if synth else 0.0,
        "stage_fraction": {k: v / max(sum(stage_s.values()), 1e-9) for k, v in stage_s.items()},
    }


def _version() -> str:
    from importlib.metadata import version

    return version("dexray")


def statistics(table) -> list[dict]:
    """Per hand and object: count, simulation success, penetration, diversity (PC1 explained variance)."""
    hands = np.array(table.column("hand").to_pylist())
    objs = np.array(table.column("object_id").to_pylist())
    q_all = table.column("q").to_pylist()
    pen = table.column("penetration_mm").to_numpy()
    spen = table.column("self_penetration_mm").to_numpy()
    sim = table.column("sim_success").to_numpy(zero_copy_only=False)
    rows = []
    for h in sorted(set(hands)):
        for o in sorted(set(objs[hands == h])):
            sel = np.flatnonzero((hands == h) & (objs == o))
            q = np.array([q_all[i] for i in sel])
            rows.append(
                {
                    "hand": h,
                    "object": o,
                    "grasps": len(sel),
                    "sim_success_rate": float(sim[sel].mean()),
                    "median_penetration_mm": float(np.median(pen[sel])),
                    "p95_penetration_mm": float(np.percentile(pen[sel], 95)),
                    "max_self_penetration_mm": float(spen[sel].max()),
                    "pc1_explained_variance": pc1_ratio(q),
                }
            )
    return rows


def pc1_ratio(q: np.ndarray) -> float:
    """Explained-variance ratio of the first principal component of q (lower is more diverse)."""
    if len(q) < 2:
        return float("nan")
    s = np.linalg.svd(q - q.mean(0), compute_uv=False)
    return float(s[0] ** 2 / max((s**2).sum(), 1e-12))


def timing_rows(manifest: dict) -> list[dict]:
    """Valid grasps per worker-second and the per-stage time split, per hand and object."""
    per: dict[tuple, dict] = {}
    for unit, s in manifest["shards"].items():
        h, o, _ = unit.split("/")
        acc = per.setdefault((h, o), {"valid": 0, "synthesis_s": 0.0, "stage_s": {}})
        acc["valid"] += s["valid"]
        acc["synthesis_s"] += s["synthesis_s"]
        for k, v in s["stage_s"].items():
            acc["stage_s"][k] = acc["stage_s"].get(k, 0.0) + v
    return [
        {
            "hand": h,
            "object": o,
            "valid_grasps_per_worker_s": a["valid"] / max(a["synthesis_s"], 1e-9),
            "stage_s": a["stage_s"],
        }  # fmt: skip
        for (h, o), a in sorted(per.items())
    ]
