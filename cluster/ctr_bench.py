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
    sweep_radii: tuple[float, ...] = (0.005, 0.01, 0.02, 0.04, 0.08),
    sweep_horizons: tuple[int, ...] = (2, 5, 10, 20, 30),
    second_order_goals: int = 10,
    roadmap: bool = True,
    roadmap_quick: bool = False,
    tour_edges: int = 150,
    workers: int = 2,
    budget_s: float | None = None,
    address: str | None = None,
    quick: bool = False,
) -> dict:
    """Run (or resume) every study within ``budget_s`` and return the result (also printed/written)."""
    from dexray.cluster.bench import write_result
    from dexray.planners.ctr import ablation as ab

    if quick:
        n_goals, sweep_goals = min(n_goals, 3), min(sweep_goals, 2)
        second_order_goals, tour_edges, roadmap_quick = min(second_order_goals, 1), min(tour_edges, 4), True
    work = Path(work_dir)
    (work / "plots").mkdir(parents=True, exist_ok=True)
    res = ab.ResultsFile(work / ("episodes_quick.jsonl" if quick else "episodes.jsonl"))
    t0 = time.perf_counter()

    def left():
        return None if budget_s is None else max(0.0, budget_s - (time.perf_counter() - t0))

    done = {"ablation": not n_goals or ab.ablation(res, systems, n_goals, budget_s=left())}
    if quick:
        sweep_radii, sweep_horizons = (0.01, 0.02, 0.04), (2, 5, 10)
    sweep_kw = {"radii": tuple(sweep_radii), "horizons": tuple(sweep_horizons)}
    done["sweep"] = not sweep_goals or ab.sweep(res, n_goals=sweep_goals, budget_s=left(), **sweep_kw)
    done["second_order"] = not second_order_goals or ab.second_order(
        res, n_goals=second_order_goals, budget_s=left()
    )
    out: dict = {
        "complete": False,
        "work_dir": str(work),
        "sizes": {
            "ablation_goals_per_system": n_goals,
            "systems": list(systems),
            "sweep_goals_per_cell": sweep_goals,
            "sweep_radii": list(sweep_radii),
            "sweep_horizons": list(sweep_horizons),
            "second_order_goals_per_system": second_order_goals,
            "roadmap": ("quick" if roadmap_quick else "full") if roadmap else None,
            "tour_edges": tour_edges,
            "workers": workers,
        },
    }
    out["ablation"] = ab.summarise(res, "ablation", systems=systems, n_goals=n_goals)
    rctr = [
        r
        for r in res.select(study="ablation", method="rctr")
        if r["system"] in systems and r["goal"] < n_goals
    ]
    pooled = _percentiles(rctr)
    out["socp_solve_ms_p50"], out["socp_solve_ms_p99"] = pooled["p50"], pooled["p99"]
    out["socp_solve"] = {
        "what": "process CPU ms per re-parameterised R-CTR SOCP solve (cvxpy + Clarabel), ablation episodes",
        "pooled": pooled,
        "pooled_wall": _percentiles(rctr, "socp_wall_ms"),
        "per_system": {s: _percentiles([r for r in rctr if r["system"] == s]) for s in systems},
    }
    table = ab.sweep_table(res, n_goals=sweep_goals, radii=sweep_radii, horizons=sweep_horizons)
    out["sweep"] = table
    if table["best"]:
        out["sweep"]["plot"] = str(ab.plot_sweep(table, work / "plots" / "sweep_r_H.png"))
    out["second_order"] = ab.summarise(res, "second_order", n_goals=second_order_goals)
    for name in out["second_order"]:
        rows = {
            m: [
                r["pos_err_m"] * 1e3
                for r in res.select(study="second_order", system=name, method=m)
                if r["goal"] < second_order_goals
            ]
            for m in ("open", "closed", "closed_no_heuristic")
        }
        out["second_order"][name]["plot"] = str(
            ab.plot_histograms(rows, work / "plots" / f"second_order_{name}.png", "final position error (mm)")
        )
    out["tables"] = _write_tables(work, out)
    out["roadmap_build_s"], out["consecutive_edges"] = None, None
    rm_dir = work / ("roadmap_quick" if roadmap_quick else "roadmap")
    built = (rm_dir / "run_dir.txt").is_file()  # a finished build is reported even when no time is left
    if roadmap and (built or left() is None or left() > 60):
        from dexray.cluster.ctr import RoadmapConfig, bench_roadmap

        cfg = RoadmapConfig.quick() if roadmap_quick else RoadmapConfig()
        cfg.workers = workers
        rm = bench_roadmap(
            rm_dir,
            cfg,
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


def _table(title: str, summary: dict, methods: tuple[str, ...]) -> str:
    lines = [f"## {title}", "", "| system | method | goals | pos err mean ± std (mm) | pos p90 (mm) |"
             " rot err mean ± std (mrad) | rot p90 (mrad) | within 10 mm & 30 mrad |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, per in summary.items():
        for m in methods:
            if m not in per:
                continue
            s = per[m]
            lines.append(
                f"| {name} | {m} | {s['n_goals']} | {s['mean_pos_err_m'] * 1e3:.1f} ± "
                f"{s['std_pos_err_m'] * 1e3:.1f}"
                f" | {s['p90_pos_err_m'] * 1e3:.1f} | {s['mean_rot_err_rad'] * 1e3:.0f} ± "
                f"{s['std_rot_err_rad'] * 1e3:.0f} | {s['p90_rot_err_rad'] * 1e3:.0f} |"
                f" {s['frac_within_10mm_30mrad']:.0%} |"
            )
    return "\n".join(lines) + "\n"


def _write_tables(work: Path, out: dict) -> dict:
    """Markdown tables of the ablation and the Section 6 comparison in the work directory."""
    from dexray.cluster.rundir import atomic_write_text

    paths = {}
    for key, title, methods in (
        ("ablation", "R-CTR vs CTR vs ETR (CTR-MPC on the exact CQDC step)", ("rctr", "ctr", "etr")),
        (
            "second_order",
            "Second-order MuJoCo plant: open loop vs closed loop vs closed loop without the heuristic",
            ("open", "closed", "closed_no_heuristic"),
        ),
    ):
        if out.get(key):
            path = work / f"{key}.md"
            atomic_write_text(path, _table(title, out[key], methods))
            paths[key] = str(path)
    return paths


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
    ap.add_argument("--sweep-goals", type=int, default=8)
    ap.add_argument("--second-order-goals", type=int, default=10)
    ap.add_argument("--roadmap-quick", action="store_true")
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args(argv)
    return bench_ctr(
        a.json,
        a.work_dir,
        a.goals,
        tuple(a.systems.split(",")),
        sweep_goals=a.sweep_goals,
        second_order_goals=a.second_order_goals,
        roadmap=not a.no_roadmap,
        roadmap_quick=a.roadmap_quick,
        tour_edges=a.tour_edges,
        budget_s=a.budget_s,
        quick=a.quick,
    )


if __name__ == "__main__":
    main()
