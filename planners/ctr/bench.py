"""Foundation measurements for CTR: step and sensitivity timings, FD errors of A, B, C, D, SOCP solve
times inside CTR-MPC, and the planar-push MPC result.

    python -m dexray.planners.ctr.bench [--json OUT] [--quick]

Timings are wall-clock (``time.perf_counter``) and process CPU time (``time.process_time``) on the
calling machine, single-threaded BLAS recommended (``OMP_NUM_THREADS=1``).
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np
from scipy.spatial.transform import Rotation

from dexray.assets.ctr_systems import BIMANUAL_Q0, allegro_hand, allegro_q0, iiwa_bimanual, planar_pushing
from dexray.planners.ctr.check import fd_sensitivities, relative_errors
from dexray.planners.ctr.cqdc import CqdcParams
from dexray.planners.ctr.socp import SocpWeights
from dexray.planners.ctr.trajopt import CtrMpc, CtrTrajOpt


def _cases():
    push = planar_pushing(CqdcParams(h=0.1, kappa=1000.0))
    yield "planar_pushing", push, np.array([0.0, 0.0, 0.1, -0.2, 0.03]), np.array([-0.1, 0.04])
    bim = iiwa_bimanual(CqdcParams(h=0.05, kappa=1000.0))
    yield "iiwa_bimanual", bim, BIMANUAL_Q0.copy(), bim.q_a(BIMANUAL_Q0) + np.array([-0.05] * 3 + [0.05] * 3)
    al = allegro_hand(CqdcParams(h=0.1, kappa=1000.0))
    q = allegro_q0(al)
    x, y, z, w = Rotation.from_rotvec([0.05, -0.03, 0.1]).as_quat()
    a = al.model.jnt_qposadr[-1]
    q[a : a + 7] = [0.002, -0.001, 0.034, w, x, y, z]
    yield "allegro_hand", al, q, al.q_a(q) + np.random.default_rng(1).normal(0.0, 0.05, al.nu)


def _timeit(fn, n):
    fn()
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        fn()
    return (time.perf_counter() - w0) / n * 1e3, (time.process_time() - c0) / n * 1e3


def step_benchmarks(n: int = 20) -> dict:
    out = {}
    for name, s, q, u in _cases():
        st = s.smoothed_step(q, u)
        step_ms, step_cpu = _timeit(lambda s=s, q=q, u=u: s.smoothed_step(q, u), n)
        full_ms, full_cpu = _timeit(lambda s=s, st=st: s.sensitivities(st, "full"), n)
        froz_ms, froz_cpu = _timeit(lambda s=s, st=st: s.sensitivities(st, "frozen"), n)
        fd = fd_sensitivities(s, q, u, s.params.kappa)
        err_full = relative_errors(s.sensitivities(st, "full"), fd)
        err_frozen_model = relative_errors(
            s.sensitivities(st, "frozen"), fd_sensitivities(s, q, u, s.params.kappa, frozen=True)
        )
        err_frozen_true = relative_errors(s.sensitivities(st, "frozen"), fd)
        out[name] = {
            "nv": s.nv,
            "nu": s.nu,
            "n_contacts": st.contacts.n,
            "kappa": s.params.kappa,
            "newton_iters": st.newton_iters,
            "smoothed_step_ms": step_ms,
            "smoothed_step_cpu_ms": step_cpu,
            "sensitivities_full_ms": full_ms,
            "sensitivities_full_cpu_ms": full_cpu,
            "sensitivities_frozen_ms": froz_ms,
            "sensitivities_frozen_cpu_ms": froz_cpu,
            "fd_rel_err_full": err_full,
            "fd_rel_err_frozen_vs_frozen_model": err_frozen_model,
            "fd_rel_err_frozen_vs_true": err_frozen_true,
        }
    return out


def planar_push_mpc(angles=(-20, -10, 0, 10, 20), n_steps: int = 40, kind: str = "rctr") -> dict:
    runs, wall, solver, per_iter, cpu, compile_ms = [], [], [], [], [], []
    for deg in angles:
        s = planar_pushing(CqdcParams(h=0.1, kappa=3000.0))
        w = SocpWeights(q=[10.0, 10.0, 0.0, 0.0, 0.0], terminal=10.0, du=0.1)
        to = CtrTrajOpt(s, T=10, weights=w, kind=kind, radius=0.02, n_iter=3, max_command=0.05)
        q0 = np.array([0.0, 0.0, 0.0, -0.2, 0.0])
        a = np.deg2rad(deg)
        goal = np.array([0.3 * np.cos(a), 0.3 * np.sin(a), 0.0, 0.0, 0.0])
        t0 = time.perf_counter()
        r = CtrMpc(to, iters_per_step=2).run(q0, goal, n_steps)
        err = np.hypot(r.qs[:, 0] - goal[0], r.qs[:, 1] - goal[1])
        reached = np.flatnonzero(err < 0.01)
        runs.append(
            {
                "goal_deg": deg,
                "final_err_mm": float(err[-1] * 1e3),
                "first_step_within_10mm": int(reached[0]) if len(reached) else None,
                "wall_s": time.perf_counter() - t0,
                "fallbacks": len(r.fallbacks),
            }
        )
        wall += list(r.socp_wall_ms)
        solver += list(r.socp_solver_ms)
        cpu += list(r.socp_cpu_ms)
        compile_ms += list(r.compile_ms)
        per_iter += list(r.step_ms)
    return {
        "kind": kind,
        "settings": "kappa=3000 r=0.02 T=10 h=0.1 iters/step=2 max_command=0.05 plant=exact CQDC",
        "runs": runs,
        "socp_solve_ms_p50": float(np.percentile(wall, 50)),
        "socp_solve_ms_p99": float(np.percentile(wall, 99)),
        "socp_solve_cpu_ms_p50": float(np.percentile(cpu, 50)),
        "socp_solve_cpu_ms_p99": float(np.percentile(cpu, 99)),
        "socp_compile_ms_mean": float(np.mean(compile_ms)),
        "clarabel_ms_p50": float(np.nanpercentile(solver, 50)),
        "clarabel_ms_p99": float(np.nanpercentile(solver, 99)),
        "mpc_iteration_ms_p50": float(np.percentile(per_iter, 50)),
        "mpc_iteration_ms_p99": float(np.percentile(per_iter, 99)),
        "n_socp_solves": len(wall),
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true", help="fewer timing repeats and two MPC goals")
    args = ap.parse_args(argv)
    res = {
        "machine": f"{platform.processor() or platform.machine()} ({platform.node()})",
        "steps": step_benchmarks(5 if args.quick else 20),
        "planar_push_mpc": planar_push_mpc((0, 20) if args.quick else (-20, -10, 0, 10, 20)),
    }
    txt = json.dumps(res, indent=2)
    print(txt)
    if args.json:
        with open(args.json, "w") as f:
            f.write(txt)
    return res


if __name__ == "__main__":
    main()
