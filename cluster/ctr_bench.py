"""`dexray bench ctr`: the Contact-Trust-Region measurements as one JSON (and tables/plots in a run dir).

* ``ablation``: R-CTR vs CTR vs ETR, CTR-MPC on the exact CQDC step, on ``n_goals`` locally
  reachable hard goals per system (``planners/ctr/setups.py``): mean/std/median/p90 of the final
  object position and rotation errors, per system and method, on the goals all methods finished.
* ``sweep``: trust-region radius r × horizon H on planar pushing (Figure 10): mean final error per
  cell, the best cell and whether it is interior; ``plots/sweep_r_H.png``.
* ``second_order``: open loop vs closed loop vs closed loop without the heuristic on the MuJoCo
  plant (Section 6); ``plots/second_order_<system>.png`` histograms.
* ``socp_solve_ms_p50`` / ``_p99``: process-CPU time of one SOCP solve (cvxpy parameter map +
  Clarabel), over every re-parameterised solve of the ablation's R-CTR episodes (the first,
  compiling solve of each problem excluded), per system and pooled; wall-clock p50/p99 beside them.
* ``roadmap_build_s``, ``consecutive_edges``: the Allegro roadmap built by planner actors, then a
  long tour of its edges executed on the MuJoCo plant (``cluster/ctr.py``).

The episodes are stored as JSON lines in ``work_dir`` (default ``runs/ctr-bench``): a run given
``budget_s`` stops when it is spent and the next run resumes, so the whole study can be gathered in
pieces on a shared 2-core machine; the JSON says ``complete: false`` until every part is in.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np


def _percentiles(rows: list[dict], field: str = "socp_cpu_ms") -> dict:
    vals = np.concatenate([np.asarray(r.get(field, []), float) for r in rows]) if rows else np.zeros(0)
    if not len(vals):
        return {"p50": float("nan"), "p99": float("nan"), "n": 0}
    return {"p50": float(np.percentile(vals, 50)), "p99": float(np.percentile(vals, 99)), "n": int(len(vals))}


def bench_ctr(
    json_out: str | Path | None = None,
    work_dir: str | Path = "runs/ctr-bench",
    n_goals: int = 100,
    systems: tuple[str, ...] = ("planar_pushing", "iiwa_bimanual", "allegro_hand"),
    sweep_goals: int = 8,
    second_order_goals: int = 10,
    roadmap: bool = True,
    tour_edges: int = 150,
    budget_s: float | None = None,
    address: str | None = None,
    quick: bool = False,
) -> dict:
    """Run (or resume) every study within ``budget_s`` and return the result (also printed/written)."""
    from dexray.cluster.bench import write_result
    from dexray.planners.ctr import ablation as ab

    if quick:
        n_goals, sweep_goals, second_order_goals, tour_edges = min(n_goals, 3), 2, 1, min(tour_edges, 4)
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    (work / "plots").mkdir(exist_ok=True)
    res = ab.ResultsFile(work / ("episodes_quick.jsonl" if quick else "episodes.jsonl"))
    t0 = time.perf_counter()

    def left():
        return None if budget_s is None else max(0.0, budget_s - (time.perf_counter() - t0))

    done = {
        "ablation": ab.ablation(res, systems, n_goals, budget_s=left()),
    }
    sweep_kw = {} if not quick else {"radii": (0.01, 0.02, 0.04), "horizons": (2, 5, 10)}
    done["sweep"] = ab.sweep(res, n_goals=sweep_goals, budget_s=left(), **sweep_kw)
    done["second_order"] = ab.second_order(res, n_goals=second_order_goals, budget_s=left())
    out: dict = {"complete": False, "work_dir": str(work)}
    out["ablation"] = ab.summarise(res, "ablation")
    rctr = [r for r in res.select(study="ablation", method="rctr")]
    pooled = _percentiles(rctr)
    out["socp_solve_ms_p50"], out["socp_solve_ms_p99"] = pooled["p50"], pooled["p99"]
    out["socp_solve"] = {
        "what": "process CPU ms per re-parameterised R-CTR SOCP solve (cvxpy + Clarabel), ablation episodes",
        "pooled": pooled,
        "pooled_wall": _percentiles(rctr, "socp_wall_ms"),
        "per_system": {s: _percentiles([r for r in rctr if r["system"] == s]) for s in systems},
    }
    table = ab.sweep_table(res)
    out["sweep"] = table
    if table["best"]:
        out["sweep"]["plot"] = str(ab.plot_sweep(table, work / "plots" / "sweep_r_H.png"))
    out["second_order"] = ab.summarise(res, "second_order")
    for name in out["second_order"]:
        rows = {
            m: [r["pos_err_m"] * 1e3 for r in res.select(study="second_order", system=name, method=m)]
            for m in ("open", "closed", "closed_no_heuristic")
        }
        out["second_order"][name]["plot"] = str(
            ab.plot_histograms(rows, work / "plots" / f"second_order_{name}.png", "final position error (mm)")
        )
    out["roadmap_build_s"], out["consecutive_edges"] = None, None
    if roadmap and (left() is None or left() > 60):
        from dexray.cluster.ctr import RoadmapConfig, bench_roadmap

        rm = bench_roadmap(
            work / ("roadmap_quick" if quick else "roadmap"),
            RoadmapConfig.quick() if quick else RoadmapConfig(),
            tour_edges=tour_edges,
            address=address,
            budget_s=left(),
        )
        out["roadmap"] = rm
        out["roadmap_build_s"], out["consecutive_edges"] = rm["build_s"], rm["consecutive_edges"]
        done["roadmap"] = rm["complete"]
    else:
        done["roadmap"] = not roadmap
    out["complete"] = all(done.values())
    out["parts_complete"] = done
    out["bench_wall_s"] = time.perf_counter() - t0
    return write_result(out, json_out)


def main(argv=None) -> dict:
    import argparse

    ap = argparse.ArgumentParser(description="CTR bench (resumable); the CLI is `dexray bench ctr`.")
    ap.add_argument("--json", default=None)
    ap.add_argument("--work-dir", default="runs/ctr-bench")
    ap.add_argument("--goals", type=int, default=100)
    ap.add_argument("--systems", default="planar_pushing,iiwa_bimanual,allegro_hand")
    ap.add_argument("--budget-s", type=float, default=None)
    ap.add_argument("--no-roadmap", action="store_true")
    ap.add_argument("--tour-edges", type=int, default=150)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    return bench_ctr(
        a.json,
        a.work_dir,
        a.goals,
        tuple(a.systems.split(",")),
        roadmap=not a.no_roadmap,
        tour_edges=a.tour_edges,
        budget_s=a.budget_s,
        quick=a.quick,
    )


if __name__ == "__main__":
    main()
