"""The paper's Section 5 measurements: R-CTR vs CTR vs ETR on locally reachable hard goals, the trust-
region radius × horizon sweep (its Figure 10), and the Section 6 comparison on the second-order plant.

Every episode is one CTR-MPC run from the system's start configuration to one goal (``setups``),
closing the loop on a plant: the exact CQDC step for Sections 5 (the paper's "local MPC under CQDC
dynamics") and the MuJoCo plant for Section 6. Episodes are appended as JSON lines to a results file
keyed by (study, system, method, parameters, goal index), so a long study can run in pieces (each
call given a time budget) and resume where it stopped; summaries read the file.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from dexray.planners.ctr.plant import CqdcPlant, MujocoPlant
from dexray.planners.ctr.setups import SystemSetup, initial_commands, make_setup, sample_goals
from dexray.planners.ctr.stabilise import contact_heuristic, execute, object_errors

METHODS = ("rctr", "ctr", "etr")


def run_episode(
    setup: SystemSetup,
    goal: np.ndarray,
    kind: str = "rctr",
    radius: float | None = None,
    T: int | None = None,
    plant=None,
    mode: str = "closed_no_heuristic",
    trajopt=None,
) -> dict:
    """One MPC episode; returns its final errors, path length, SOCP timings and fallbacks."""
    to = trajopt or setup.trajopt(kind, radius=radius, T=T)
    plant = plant or CqdcPlant(setup.system)
    U0 = initial_commands(setup, setup.q0, goal)
    if T is not None and len(U0) != T:
        U0 = np.tile(U0[0], (T, 1))
    heur = contact_heuristic(setup.system) if mode == "closed" else None
    c0 = time.process_time()
    res = execute(
        to,
        plant,
        setup.q0,
        goal,
        setup.mpc.n_steps,
        mode=mode,
        heuristic=heur,
        U0=U0,
        iters_per_step=setup.mpc.iters_per_step,
        done=None if mode == "open" else setup.done(goal),
    )
    pos, rot = object_errors(setup.system, res.qs[-1], goal)
    return {
        "pos_err_m": pos,
        "rot_err_rad": rot,
        "steps": len(res.us),
        "robot_path": res.robot_path,
        "max_penetration_m": res.max_penetration,
        "n_heuristic": res.n_heuristic,
        "fallbacks": len(res.fallbacks),
        "socp_cpu_ms": [float(x) for x in res.socp_cpu_ms],
        "socp_wall_ms": [float(x) for x in res.socp_wall_ms],
        "cpu_s": time.process_time() - c0,
        "wall_s": res.wall_s,
    }


class ResultsFile:
    """Episodes as JSON lines; ``done(key)`` tells a resumed study what to skip."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.rows: dict[str, dict] = {}
        if self.path.exists():
            for line in self.path.read_text().splitlines():
                if line.strip():
                    row = json.loads(line)
                    self.rows[row["key"]] = row

    def done(self, key: str) -> bool:
        return key in self.rows

    def add(self, key: str, row: dict) -> None:
        row = {"key": key, **row}
        self.rows[key] = row
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a") as f:  # one complete line per episode: a cut run loses at most one
            f.write(json.dumps(row) + "\n")

    def select(self, **match) -> list[dict]:
        return [r for r in self.rows.values() if all(r.get(k) == v for k, v in match.items())]


def _budget_left(t0: float, budget_s: float | None) -> bool:
    return budget_s is None or time.perf_counter() - t0 < budget_s


def ablation(
    results: ResultsFile,
    systems: Iterable[str],
    n_goals: int = 100,
    methods: Iterable[str] = METHODS,
    seed: int = 0,
    budget_s: float | None = None,
    on_episode=None,
) -> bool:
    """Run the missing (system, method, goal) episodes; False if the budget ran out first."""
    t0 = time.perf_counter()
    setups = {name: make_setup(name) for name in systems}
    goals = {name: sample_goals(su, n_goals, seed=seed) for name, su in setups.items()}
    planners: dict = {}
    # goal-major over systems and methods: a run cut by its budget still compares every method of every
    # system on the same goals (sample_goals' first k goals do not depend on n_goals)
    for i in range(n_goals):
        for name, setup in setups.items():
            for kind in methods:
                key = f"ablation/{name}/{kind}/seed{seed}/{i}"
                if results.done(key):
                    continue
                if not _budget_left(t0, budget_s):
                    return False
                if (name, kind) not in planners:
                    planners[name, kind] = setup.trajopt(kind)
                row = run_episode(setup, goals[name][i], kind, trajopt=planners[name, kind])
                results.add(key, {"study": "ablation", "system": name, "method": kind, "goal": i, **row})
                if on_episode:
                    on_episode(key, row)
    return True


def sweep(
    results: ResultsFile,
    system: str = "planar_pushing",
    radii=(0.005, 0.01, 0.02, 0.04, 0.08),
    horizons=(2, 5, 10, 20, 30),
    n_goals: int = 8,
    kind: str = "rctr",
    seed: int = 1,
    budget_s: float | None = None,
    on_episode=None,
) -> bool:
    """Trust-region radius r × horizon H (T of CtrTrajOpt) on the same goals."""
    t0 = time.perf_counter()
    setup = make_setup(system)
    goals = sample_goals(setup, n_goals, seed=seed)
    for T in horizons:
        for r in radii:
            to = None
            for i in range(n_goals):
                key = f"sweep/{system}/{kind}/r{r:g}/H{T}/seed{seed}/{i}"
                if results.done(key):
                    continue
                if not _budget_left(t0, budget_s):
                    return False
                to = to or setup.trajopt(kind, radius=r, T=T)
                row = run_episode(setup, goals[i], kind, radius=r, T=T, trajopt=to)
                row.pop("socp_wall_ms")
                results.add(
                    key,
                    {
                        "study": "sweep",
                        "system": system,
                        "method": kind,
                        "radius": r,
                        "H": T,
                        "goal": i,
                        **row,
                    },
                )
                if on_episode:
                    on_episode(key, row)
    return True


def second_order(
    results: ResultsFile,
    systems: Iterable[str] = ("iiwa_bimanual", "allegro_hand"),
    n_goals: int = 10,
    modes=("open", "closed", "closed_no_heuristic"),
    seed: int = 2,
    budget_s: float | None = None,
    on_episode=None,
) -> bool:
    """Section 6: the same goals run open loop, closed loop and closed loop without the heuristic on
    the second-order MuJoCo plant (R-CTR)."""
    t0 = time.perf_counter()
    for name in systems:
        setup = make_setup(name)
        goals = sample_goals(setup, n_goals, seed=seed)
        to, plant = None, None
        for i in range(n_goals):
            for mode in modes:
                key = f"second_order/{name}/{mode}/seed{seed}/{i}"
                if results.done(key):
                    continue
                if not _budget_left(t0, budget_s):
                    return False
                to = to or setup.trajopt("rctr")
                plant = plant or MujocoPlant(setup.system)
                row = run_episode(setup, goals[i], "rctr", plant=plant, mode=mode, trajopt=to)
                row.pop("socp_wall_ms")
                results.add(key, {"study": "second_order", "system": name, "method": mode, "goal": i, **row})
                if on_episode:
                    on_episode(key, row)
    return True


# ---- summaries ------------------------------------------------------------------------------------
def _stats(rows: list[dict]) -> dict:
    p = np.array([r["pos_err_m"] for r in rows])
    o = np.array([r["rot_err_rad"] for r in rows])
    return {
        "n_goals": len(rows),
        "mean_pos_err_m": float(p.mean()),
        "std_pos_err_m": float(p.std()),
        "median_pos_err_m": float(np.median(p)),
        "p90_pos_err_m": float(np.percentile(p, 90)),
        "mean_rot_err_rad": float(o.mean()),
        "std_rot_err_rad": float(o.std()),
        "median_rot_err_rad": float(np.median(o)),
        "p90_rot_err_rad": float(np.percentile(o, 90)),
        "frac_within_10mm_30mrad": float(np.mean((p <= 0.01) & (o <= 0.03))),  # the paper's Table 6 bounds
        "mean_robot_path": float(np.mean([r["robot_path"] for r in rows])),
        "episodes_with_fallback": int(sum(r["fallbacks"] > 0 for r in rows)),
    }


def summarise(
    results: ResultsFile,
    study: str,
    common_goals: bool = True,
    systems: Iterable[str] | None = None,
    n_goals: int | None = None,
) -> dict:
    """Per system and method: mean/std/median/p90 of the final errors, over the goals every method of
    that system finished (so the methods are compared on the same goals); ``systems`` / ``n_goals``
    restrict it to a run's sizes when the results file also holds a larger study."""
    out: dict = {}
    rows = results.select(study=study)
    if systems is not None:
        rows = [r for r in rows if r["system"] in set(systems)]
    if n_goals is not None:
        rows = [r for r in rows if r["goal"] < n_goals]
    for name in sorted({r["system"] for r in rows}):
        sys_rows = [r for r in rows if r["system"] == name]
        methods = sorted({r["method"] for r in sys_rows})
        goal_sets = [{r["goal"] for r in sys_rows if r["method"] == m} for m in methods]
        keep = set.intersection(*goal_sets) if common_goals else set.union(*goal_sets)
        out[name] = {
            m: _stats([r for r in sys_rows if r["method"] == m and r["goal"] in keep]) for m in methods
        }
    return out


def sweep_table(
    results: ResultsFile,
    system: str = "planar_pushing",
    n_goals: int | None = None,
    radii: Iterable[float] | None = None,
    horizons: Iterable[int] | None = None,
) -> dict:
    """{(H, r): mean final position error} plus the arg-min, from the sweep's episodes (restricted to
    goals < n_goals and the given grid, when the results file holds more)."""
    rows = [
        r
        for r in results.select(study="sweep", system=system)
        if (n_goals is None or r["goal"] < n_goals)
        and (radii is None or r["radius"] in set(radii))
        and (horizons is None or r["H"] in set(horizons))
    ]
    cells: dict[tuple[int, float], list[float]] = {}
    for r in rows:
        cells.setdefault((r["H"], r["radius"]), []).append(r["pos_err_m"])
    mean = {k: float(np.mean(v)) for k, v in cells.items()}
    best = min(mean, key=mean.get) if mean else None
    Hs = sorted({k[0] for k in mean})
    rs = sorted({k[1] for k in mean})
    interior = bool(best and 0 < rs.index(best[1]) < len(rs) - 1 and 0 < Hs.index(best[0]) < len(Hs) - 1)
    by_rh: dict[float, list[float]] = {}
    for (H, r), v in cells.items():
        by_rh.setdefault(round(H * r, 6), []).extend(v)
    look = sorted((rh, float(np.mean(v))) for rh, v in by_rh.items())
    k = int(np.argmin([e for _, e in look])) if look else 0
    return {
        "system": system,
        "lookahead_rH": [rh for rh, _ in look],
        "lookahead_mean_pos_err_m": [e for _, e in look],
        "best_lookahead_rH": look[k][0] if look else None,
        "best_lookahead_is_interior": bool(look and 0 < k < len(look) - 1),
        "H": Hs,
        "radius": rs,
        "mean_pos_err_m": [[mean.get((H, r), float("nan")) for r in rs] for H in Hs],
        "n_goals": [[len(cells.get((H, r), [])) for r in rs] for H in Hs],
        "best": {"H": best[0], "radius": best[1], "mean_pos_err_m": mean[best]} if best else None,
        "best_is_interior": interior,
    }


def plot_sweep(table: dict, path: str | Path) -> Path:
    """Left: heat map of the mean final error over r × H (red: best). Right: the same cells against
    the effective lookahead r·H (the paper's organising variable)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dexray.cluster.rundir import atomic_path

    err = np.array(table["mean_pos_err_m"]) * 1e3
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    im = ax.imshow(err, origin="lower", cmap="viridis_r", aspect="auto")
    ax.set_xticks(range(len(table["radius"])), [f"{r:g}" for r in table["radius"]])
    ax.set_yticks(range(len(table["H"])), [str(h) for h in table["H"]])
    ax.set_xlabel("trust-region radius r")
    ax.set_ylabel("horizon H (planner steps)")
    for i in range(err.shape[0]):
        for j in range(err.shape[1]):
            rh = table["H"][i] * table["radius"][j]
            color = "w" if err[i, j] > np.nanmedian(err) else "k"
            ax.text(j, i, f"{err[i, j]:.0f}\nrH={rh:.2g}", ha="center", va="center", fontsize=7, color=color)
    if table["best"]:
        j = table["radius"].index(table["best"]["radius"])
        i = table["H"].index(table["best"]["H"])
        ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="r", lw=2))
    fig.colorbar(im, ax=ax, label="mean final position error (mm)")
    ax.set_title(f"R-CTR MPC, {table['system']}: r × H")
    for i, H in enumerate(table["H"]):
        ax2.plot([H * r for r in table["radius"]], err[i], "o-", label=f"H={H}")
    ax2.set_xscale("log")
    ax2.set_xlabel("effective lookahead r·H")
    ax2.set_ylabel("mean final position error (mm)")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path


def plot_histograms(summary_rows: dict[str, list[float]], path: str | Path, xlabel: str) -> Path:
    """Overlaid histograms of final errors per mode (the Section 6 outlier comparison)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dexray.cluster.rundir import atomic_path

    fig, ax = plt.subplots(figsize=(6, 3.5))
    vals = [v for v in summary_rows.values() if len(v)]
    if vals:
        bins = np.linspace(0, max(max(v) for v in vals) * 1.01 + 1e-9, 20)
        for name, v in summary_rows.items():
            ax.hist(v, bins=bins, alpha=0.5, label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("episodes")
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path
