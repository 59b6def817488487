"""Grasp-dataset workers: (hand, object, shard) work units → validated grasp rows.

A worker holds, per hand, the Contact Field (its arrays arrive once through the object store and are
used read-only, zero-copy) and, per object, the prepared surface and a synthesiser. ``generate(unit)``
runs synthesis passes until the unit has its grasps, validates every one in MuJoCo, and returns the rows
as an Arrow table: the driver writes the shard, so workers never share paths and may run on any node.
The class knows nothing about Ray; ``remote_grasp_worker`` wraps it.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
import pyarrow as pa

from dexray.planners.grasp.pipeline import GraspBatch, GraspSynthesizer, SynthesisParams


@dataclass(frozen=True)
class WorkUnit:
    hand: str
    object_id: str
    shard: int
    grasps: int
    seed: int
    max_passes: int = 200

    @property
    def id(self) -> str:
        return f"{self.hand}/{self.object_id}/{self.shard:04d}"


@dataclass(frozen=True)
class HandSetup:
    """What a worker needs per hand: synthesis parameters and the Contact Field's arrays."""

    name: str
    params: SynthesisParams
    field_arrays: dict
    field_meta: dict


class GraspWorker:
    def __init__(self, hands, validate: bool = True, validation=None):
        """``hands``: {name: HandSetup}, or ``[ref]`` to such a dict in Ray's object store."""
        import torch

        torch.set_num_threads(1)
        if isinstance(hands, list):
            import ray

            hands = ray.get(hands[0])
        self.hands = hands
        self.validate = validate
        self.validation = validation
        self._hand_cache, self._synth, self._validators = {}, {}, {}

    def _hand(self, name: str):
        from dexray.planners.grasp.contact_field import ContactField
        from dexray.planners.grasp.registry import grasp_hand

        if name not in self._hand_cache:
            setup = self.hands[name]
            hand, asset = grasp_hand(name)
            field = ContactField.from_arrays(setup.field_arrays, setup.field_meta)
            self._hand_cache[name] = (hand, asset, field)
        return self._hand_cache[name]

    def _synthesizer(self, hand_name: str, object_id: str):
        from dexray.planners.grasp.registry import grasp_object

        key = (hand_name, object_id)
        if key not in self._synth:
            hand, asset, field = self._hand(hand_name)
            obj = grasp_object(object_id)
            self._synth[key] = (
                GraspSynthesizer(hand, field, obj.surface, obj.parts, self.hands[hand_name].params),
                obj,
            )
        return self._synth[key]

    def _validator(self, hand_name: str, object_id: str):
        from dexray.planners.grasp.validate import GraspValidator, ValidationParams

        key = (hand_name, object_id)
        if key not in self._validators:
            hand, asset, _ = self._hand(hand_name)
            _, obj = self._synthesizer(hand_name, object_id)
            params = self.validation or ValidationParams()
            self._validators[key] = GraspValidator(hand, asset.mjcf, obj.parts, params)
        return self._validators[key]

    def generate(self, unit: WorkUnit) -> tuple[pa.Table, dict]:
        synth, obj = self._synthesizer(unit.hand, unit.object_id)
        start = time.perf_counter()
        batches, seconds, counts, candidates, passes = [], {}, {}, 0, 0
        have = 0
        while have < unit.grasps and passes < unit.max_passes:
            batch, stats = synth.run(unit.seed * 100_003 + passes)
            passes += 1
            candidates += stats.candidates
            for k, v in stats.seconds.items():
                seconds[k] = seconds.get(k, 0.0) + v
            for k, v in stats.counts.items():
                counts[k] = counts.get(k, 0) + v
            batches.append(batch)
            have += len(batch)
        synth_s = time.perf_counter() - start
        grasps = GraspBatch.concatenate(batches)
        n = min(len(grasps), unit.grasps)
        sim = self._simulate(unit, grasps, n)
        stats = {
            "passes": passes,
            "candidates": candidates,
            "valid": int(n),
            "synthesis_s": synth_s,
            "validation_s": sim["seconds"],
            "stage_s": seconds,
            "stage_counts": counts,
            "sim_success_rate": float(np.mean(sim["success"])) if n else float("nan"),
        }
        return self._table(unit, obj, grasps, n, sim), stats

    def _simulate(self, unit: WorkUnit, grasps: GraspBatch, n: int) -> dict:
        start = time.perf_counter()
        if not self.validate or n == 0:
            return {"success": np.zeros(n, bool), "directions": np.zeros(n, np.int8),
                    "displacement": np.full(n, np.nan), "seconds": 0.0}  # fmt: skip
        v = self._validator(unit.hand, unit.object_id)
        out = [
            v.validate(grasps.q[i], grasps.object_pos[i], grasps.object_quat[i], grasps.contact_body[i],
                       grasps.contact_local[i], grasps.contact_points[i], grasps.contact_normals[i])
            for i in range(n)
        ]  # fmt: skip
        return {
            "success": np.array([r["success"] for r in out]),
            "directions": np.array([r["directions_passed"] for r in out], np.int8),
            "displacement": np.array([r["max_displacement_m"] for r in out]),
            "seconds": time.perf_counter() - start,
        }

    def _table(self, unit: WorkUnit, obj, g: GraspBatch, n: int, sim: dict) -> pa.Table:
        def lists(a):  # [n, ...] → list<float32> rows: one schema for every hand (q and k differ)
            a = np.asarray(a[:n], np.float32).reshape(n, -1)
            offsets = pa.array(np.arange(n + 1, dtype=np.int32) * a.shape[1])
            return pa.ListArray.from_arrays(offsets, pa.array(a.ravel(), pa.float32()))

        return pa.table(
            {
                "hand": pa.array([unit.hand] * n),
                "object_id": pa.array([unit.object_id] * n),
                "object_hash": pa.array([obj.content_hash] * n),
                "object_pos": lists(g.object_pos),
                "object_quat": lists(g.object_quat),
                "q": lists(g.q),
                "contact_points": lists(g.contact_points),
                "contact_normals": lists(g.contact_normals),
                "contact_fingers": pa.array([list(map(int, f)) for f in g.fingers[:n]], pa.list_(pa.int8())),
                "residual": pa.array(g.residual[:n], pa.float32()),
                "penetration_mm": pa.array(1000 * g.penetration[:n], pa.float32()),
                "self_penetration_mm": pa.array(1000 * g.self_penetration[:n], pa.float32()),
                "sim_success": pa.array(sim["success"][:n], pa.bool_()),
                "sim_directions_passed": pa.array(sim["directions"][:n], pa.int8()),
                "sim_max_displacement_m": pa.array(sim["displacement"][:n], pa.float32()),
                "seed": pa.array([unit.seed] * n, pa.int64()),
                "unit": pa.array([unit.id] * n),
            }
        )


def remote_grasp_worker(num_cpus: float = 1.0, max_restarts: int = -1):
    """The Ray actor class; a killed worker is restarted (its unit is resubmitted by the driver)."""
    import ray

    return ray.remote(num_cpus=num_cpus, max_restarts=max_restarts, max_task_retries=0)(GraspWorker)


def unit_dict(unit: WorkUnit) -> dict:
    return asdict(unit)


class GraspBenchWorker(GraspWorker):
    """Throughput runs for ``dexray bench grasp``: synthesis passes against the clock, then a validation
    sample; and the DexGraspNet-style baseline on the same core."""

    def throughput(self, hand: str, object_id: str, seconds: float, seed: int, validate_n: int = 0) -> dict:
        synth, obj = self._synthesizer(hand, object_id)
        batches, passes, stage = [], 0, {}
        start = time.perf_counter()
        while time.perf_counter() - start < seconds or passes == 0:
            batch, stats = synth.run(seed * 100_003 + passes)
            passes += 1
            batches.append(batch)
            for k, v in stats.seconds.items():
                stage[k] = stage.get(k, 0.0) + v
        elapsed = time.perf_counter() - start
        grasps = GraspBatch.concatenate(batches)
        n = min(validate_n, len(grasps))
        unit = WorkUnit(hand, object_id, 0, n, seed)
        sim = self._simulate(unit, grasps, n) if n else {"success": np.zeros(0, bool)}
        return {
            "valid": len(grasps),
            "seconds": elapsed,
            "passes": passes,
            "stage_s": stage,
            "penetration_mm": (1000 * grasps.penetration).tolist(),
            "sim_success": np.asarray(sim["success"], bool).tolist(),
            "q": grasps.q.tolist(),
        }

    def baseline(self, hand: str, object_id: str, seconds: float, seed: int) -> dict:
        from dexray.planners.grasp.baseline import BaselineParams, baseline_valid_per_s

        synth, obj = self._synthesizer(hand, object_id)
        p = synth.params  # the same problem as the pipeline's: its contact count and stability check
        params = BaselineParams(n_contact=p.search.n_contact)
        return baseline_valid_per_s(synth.hand, obj, params, seconds, seed, p.stability_mu,
                                    p.stability_threshold)  # fmt: skip


def remote_bench_worker(num_cpus: float = 1.0):
    import ray

    return ray.remote(num_cpus=num_cpus)(GraspBenchWorker)
