"""`dexray bench grasp`: valid grasps per second on the two-core cluster, against a baseline in the same run.

For each (hand, object) pair, K workers (one per core) run synthesis passes for ``seconds``; a grasp
counts when it passed every filter (contact reach, FCL hand–object ≤ 2 mm and hand–hand, GSWO stability),
and throughput is the total over the workers divided by the wall-clock time. A sample of the grasps is then
validated in MuJoCo for the simulation success rate. The DexGraspNet-style energy-optimisation baseline
(``planners/grasp/baseline.py``) runs on the same workers for the same time and through the same filters.
"""

from __future__ import annotations

import numpy as np

PAIRS = (("allegro", "capsule_tiny"), ("shadow", "capsule_tiny"))


def bench_grasp(pairs=PAIRS, seconds: float = 30.0, workers: int = 2, validate_n: int = 40,
                baseline_seconds: float = 30.0) -> dict:  # fmt: skip
    import ray

    from dexray.actors.grasp_worker import remote_bench_worker
    from dexray.cluster.bench import machine_info
    from dexray.cluster.grasp import GraspRunConfig, hand_setups, pc1_ratio
    from dexray.cluster.runtime import Demand, check_fits
    from dexray.planners.grasp.validate import PROTOCOL

    check_fits([Demand("grasp worker", {"CPU": 1.0}, workers)])
    cfg = GraspRunConfig()
    hands = sorted({h for h, _ in pairs})
    setup_ref = ray.put({h: s for h, (s, _) in hand_setups(hands, cfg).items()})
    pool = [remote_bench_worker().remote([setup_ref], True) for _ in range(workers)]
    results = []
    for hand, obj in pairs:
        runs = ray.get([w.throughput.remote(hand, obj, seconds, seed=i, validate_n=validate_n // workers)
                        for i, w in enumerate(pool)])  # fmt: skip
        wall = max(r["seconds"] for r in runs)
        pen = np.concatenate([r["penetration_mm"] for r in runs])
        sim = np.concatenate([r["sim_success"] for r in runs])
        q = [np.asarray(r["q"], float) for r in runs if r["q"]]
        q = np.concatenate(q) if q else np.zeros((0, 1))
        stage = {}
        for r in runs:
            for k, v in r["stage_s"].items():
                stage[k] = stage.get(k, 0.0) + v
        total = sum(stage.values()) or 1.0
        results.append(
            {
                "hand": hand,
                "object": obj,
                "valid_grasps": int(sum(r["valid"] for r in runs)),
                "valid_grasps_per_s": sum(r["valid"] for r in runs) / wall,
                "sim_success_rate": float(sim.mean()) if len(sim) else float("nan"),
                "sim_validated": int(len(sim)),
                "median_penetration_mm": float(np.median(pen)) if len(pen) else float("nan"),
                "pc1_explained_variance": pc1_ratio(q) if len(q) > 1 else float("nan"),
                "stage_fraction": {k: v / total for k, v in stage.items()},
            }
        )
    base_hand, base_obj = pairs[0]
    base = ray.get(
        [w.baseline.remote(base_hand, base_obj, baseline_seconds, seed=i) for i, w in enumerate(pool)]
    )
    base_valid = sum(b["valid"] for b in base)
    base_wall = max(b["seconds"] for b in base)
    base_rate = base_valid / base_wall
    for w in pool:
        ray.kill(w)
    ours = next(r["valid_grasps_per_s"] for r in results if (r["hand"], r["object"]) == (base_hand, base_obj))
    return {
        "machine": machine_info(),
        "workers": workers,
        "seconds_per_pair": seconds,
        "results": results,
        "baseline": "DexGraspNet-style energy optimisation (planners/grasp/baseline.py), same filters",
        "baseline_pair": [base_hand, base_obj],
        "baseline_valid_grasps_per_s": base_rate,
        "baseline_valid_grasps": int(base_valid),
        "baseline_candidates": int(sum(b["candidates"] for b in base)),
        "baseline_seconds": base_wall,  # a started batch finishes, so this may exceed the budget
        "baseline_passed": {k: sum(b["passed"][k] for b in base) for k in base[0]["passed"]},
        "validation_protocol": PROTOCOL,
        # with no valid baseline grasp in the window, one grasp in it bounds the ratio from below
        "ratio_over_baseline": ours / base_rate if base_valid else None,
        "ratio_over_baseline_lower_bound": ours / (max(base_valid, 1) / base_wall),
    }
