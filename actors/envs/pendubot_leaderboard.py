"""RealAIGym pendubot leaderboard on the double_pendulum C.1 torque plant, vectorised over runs.

Reproduces the published rules (double_pendulum ``analysis/leaderboard.py``, ``analysis/benchmark.py``,
``analysis/benchmark_scores.py`` and the pendubot ``simulation_v1/v2`` and ``robustness_v2`` scripts) for any
controller with the shared interface ``reset(n)``, ``__call__(x[n, 4], target[n]) -> u[n]`` (joint-1
torque, N·m):

- simulation: RK4 at dt = 2 ms for 10 s (5000 controller calls) from hanging at rest, C.1 model 1.0 with
  Ir, b, cf = 0 and a 6 N·m limit. Criteria are taken on the saved rows (t_k, x_k, u_k), k < 5000, as the
  leaderboard's CSV has them; success is the "height" test with has_to_stay.
- robustness: every run of every test is simulated in one numpy batch. Measurement, torque response, noise,
  clipping and perturbation follow ``Simulator.controller_step`` in that order. v2 success is the final state
  within (0.35, 0.35, 1, 1) of the upright; v1 success is any state within (0.1, 0.1, 0.5, 0.5). Both come
  from the same runs; v1 uses the v2 ranges (the anchors give no separate v1 ranges).

Angles here are dexray's (θ1 from the upward vertical, hanging at θ1 = π); double_pendulum's q1 = θ1 + π.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from dexray.actors.envs.pendubot_dynamics import TorqueParams, tip_height, torque_rk4, wrap_angle
from dexray.cluster.errors import UserError

DT = 0.002
T_FINAL = 10.0
X0 = np.array([np.pi, 0.0, 0.0, 0.0])  # double_pendulum's x0 = [0, 0, 0, 0]

CRITERIA = ("swingup_time", "max_tau", "energy", "integ_tau", "tau_cost", "tau_smoothness", "velocity_cost")
# (weight, norm) per criterion: simulation_v1/create_leaderboard.py and simulation_v2/create_leaderboard.py
SCORE_V1 = {
    "swingup_time": (0.2, 10.0),
    "max_tau": (0.1, 6.0),
    "energy": (0.1, 100.0),
    "integ_tau": (0.1, 60.0),
    "tau_cost": (0.1, 360.0),
    "tau_smoothness": (0.2, 12.0),
    "velocity_cost": (0.2, 1000.0),
}
SCORE_V2 = {
    "swingup_time": (1.0, 20.0),
    "max_tau": (0.0, 1.0),
    "energy": (1.0, 60.0),
    "integ_tau": (0.0, 1.0),
    "tau_cost": (1.0, 20.0),
    "tau_smoothness": (1.0, 0.1),
    "velocity_cost": (1.0, 400.0),
}

# Published entries (anchors note, real_ai_gym_leaderboard @81ea5bc): design C.1, pendubot.
PUBLISHED_SIM_V2 = {
    "History-SAC": 0.682,
    "AR-EAPO": 0.659,
    "evolsac": 0.596,
    "iLQR-Riccati": 0.536,
    "TVLQR": 0.526,
    "mcpilco": 0.48,
}
PUBLISHED_ROBUSTNESS_V2 = {
    "AR-EAPO": 0.913,
    "evolsac": 0.786,
    "History-SAC": 0.770,
    "TVLQR": 0.767,
    "mcpilco": 0.614,
}

ROBUSTNESS_TESTS = ("model", "velocity_noise", "torque_noise", "torque_response", "delay", "perturbation")
MODEL_VARS = ("Ir", "m1r1", "I1", "b1", "cf1", "m2r2", "m2", "I2", "b2", "cf2")
EPS_V2, EPS_V1 = np.array([0.35, 0.35, 1.0, 1.0]), np.array([0.1, 0.1, 0.5, 0.5])


def leaderboard_params() -> TorqueParams:
    """C.1 model 1.0 as the leaderboard simulates it: Ir, damping, Coulomb friction zero; 6 N·m on joint 1."""
    return TorqueParams()


@dataclass
class Disturbances:
    """Per-run non-ideal effects, arrays over runs (double_pendulum ``Simulator`` semantics)."""

    vel_noise: np.ndarray  # Gaussian σ on measured velocities [rad/s]
    torque_noise: np.ndarray  # Gaussian σ on the joint-1 torque [N·m]
    k_resp: np.ndarray  # u_out = u_last + k (u − u_last)
    delay_steps: np.ndarray  # measurement delay of positions and velocities, in dt steps
    pert_mu: np.ndarray  # [n, 2, P] pulse centres [s] per joint
    pert_sigma: np.ndarray  # [n, 2, P] pulse widths [s]
    pert_amp: np.ndarray  # [n, 2, P] pulse amplitudes [N·m], 0 for none

    @classmethod
    def none(cls, n: int, pulses: int = 1) -> Disturbances:
        z = np.zeros(n)
        zp = np.zeros((n, 2, pulses))
        return cls(z, z.copy(), np.ones(n), np.zeros(n, dtype=int), zp, np.ones_like(zp), zp.copy())

    def perturbation(self, t: float) -> np.ndarray:
        """Summed Gaussian torque pulses on both joints at time t, [n, 2]."""
        g = np.exp(-((t - self.pert_mu) ** 2) / (2 * self.pert_sigma**2))
        return (self.pert_amp * g).sum(-1)


@dataclass
class SimResult:
    t: np.ndarray  # [N] times of the saved rows
    x: np.ndarray | None  # [n, N + 1, 4] true states x_0..x_N (None unless recorded)
    u: np.ndarray | None  # [n, N, 2] applied torques (controller output after response, noise, clip, pulses)
    u_con: np.ndarray | None  # [n, N] controller outputs
    x_final: np.ndarray  # [n, 4]
    hit_v1: np.ndarray  # [n] some state within EPS_V1 of the upright


def within_upright(x: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """States [..., 4] within ``eps`` of the upright (angles wrapped): the battery's success tests."""
    e = np.concatenate([wrap_angle(x[..., :2]), x[..., 2:]], axis=-1)
    return np.all(np.abs(e) < eps, axis=-1)


def simulate(
    controller,
    n: int,
    params: TorqueParams | None = None,
    dist: Disturbances | None = None,
    rng: np.random.Generator | None = None,
    dt: float = DT,
    t_final: float = T_FINAL,
    x0: np.ndarray = X0,
    record: bool = True,
) -> SimResult:
    """Closed-loop runs of ``controller`` on the torque plant, one numpy batch of n runs."""
    p = params or leaderboard_params()
    dist = dist or Disturbances.none(n)
    rng = rng or np.random.default_rng(0)
    steps = int(round(t_final / dt))
    limit = np.array([p.torque_limit, 0.0])
    x = np.broadcast_to(np.asarray(x0, dtype=float), (n, 4)).copy()
    depth = int(dist.delay_steps.max()) + 1
    ring = np.repeat(x[None], depth, axis=0)  # ring[k % depth] = x_k, pre-filled with x0
    rows = np.arange(n)
    u_last = np.zeros((n, 2))
    hit_v1 = within_upright(x, EPS_V1)
    X = np.empty((n, steps + 1, 4)) if record else None
    U = np.empty((n, steps, 2)) if record else None
    U_con = np.empty((n, steps)) if record else None
    if record:
        X[:, 0] = x
    controller.reset(n)
    target = np.zeros(n)
    for k in range(steps):
        t = k * dt
        x_meas = ring[np.maximum(k - dist.delay_steps, 0) % depth, rows]
        x_meas[:, 2:] += dist.vel_noise[:, None] * rng.standard_normal((n, 2))
        u_con = np.asarray(controller(x_meas, target), dtype=float).reshape(n)
        u = u_last + dist.k_resp[:, None] * (np.stack([u_con, np.zeros(n)], axis=1) - u_last)
        u[:, 0] += dist.torque_noise * rng.standard_normal(n)
        u = np.clip(u, -limit, limit) + dist.perturbation(t)
        x = torque_rk4(x, u[:, 0], dt, p, 1, u[:, 1])
        u_last = u
        ring[(k + 1) % depth] = x
        hit_v1 |= within_upright(x, EPS_V1)
        if record:
            X[:, k + 1], U[:, k], U_con[:, k] = x, u, u_con
    return SimResult(np.arange(steps) * dt, X, U, U_con, x, hit_v1)


def swingup_time(t: np.ndarray, x: np.ndarray, params: TorqueParams | None = None, height: float = 0.9):
    """The "height" method with has_to_stay, vectorised: (time [n], success [n]).

    As in double_pendulum: scanning back from the second-last row, the swing-up time is the first row of the
    final run of rows with the tip above height·(l1 + l2); a run whose second-last row is not up gets t[-1]
    and fails. Non-finite states fail.
    """
    p = params or leaderboard_params()
    up = tip_height(x, p) > height * (p.l1 + p.l2)
    mid = up[:, 1:-1]
    trailing = np.logical_and.accumulate(mid[:, ::-1], axis=1).sum(axis=1)
    index = up.shape[1] - 1 - trailing
    time = t[index]
    success = (time < t[-1]) & np.isfinite(x).all(axis=(1, 2))
    return time, success


def criteria(t: np.ndarray, x: np.ndarray, u: np.ndarray, params: TorqueParams | None = None) -> dict:
    """The leaderboard criteria on saved rows: t [N], x [n, N, 4], u [n, N, 2] (or [n, N], joint 1 only)."""
    u = np.asarray(u, dtype=float)
    if u.ndim == 2:
        u = np.stack([u, np.zeros_like(u)], axis=-1)
    d = np.diff(t)[None, :, None]
    st, success = swingup_time(t, x, params)
    return {
        "success": success,
        "swingup_time": st,
        "max_tau": np.abs(u).max(axis=(1, 2)),
        "energy": np.abs(np.diff(x[..., :2], axis=1) * u[:, :-1]).sum(axis=(1, 2)),
        "integ_tau": (np.abs(u[:, :-1]) * d).sum(axis=(1, 2)),
        "tau_cost": (u[:, :-1] ** 2 * d).sum(axis=(1, 2)),
        "tau_smoothness": np.diff(u, axis=1).std(axis=1).sum(axis=1),
        "velocity_cost": (x[:, :-1, 2:] ** 2 * d).sum(axis=(1, 2)),
    }


def score(crit: dict, version: str = "v2") -> np.ndarray:
    """v1: succ·(1 − Σ w c/n); v2: succ·(1 − (1/K) Σ tanh(π w c/n)), K = number of nonzero weights."""
    table = {"v1": SCORE_V1, "v2": SCORE_V2}[version]
    terms = np.stack([w * np.asarray(crit[k], dtype=float) / nrm for k, (w, nrm) in table.items()])
    if version == "v1":
        s = 1.0 - terms.sum(axis=0)
    else:
        s = 1.0 - np.tanh(np.pi * terms).sum(axis=0) / sum(w != 0 for w, _ in table.values())
    return np.asarray(crit["success"], dtype=float) * s


def sim_leaderboard(controller, params: TorqueParams | None = None) -> dict:
    """The simulation board: one nominal run, its criteria and both scores (plus the trajectory)."""
    p = params or leaderboard_params()
    res = simulate(controller, 1, p)
    n = len(res.t)
    crit = criteria(res.t, res.x[:, :n], res.u, p)
    out = {k: float(v[0]) for k, v in crit.items()}
    out["success"] = bool(crit["success"][0])
    out["score_v1"], out["score_v2"] = float(score(crit, "v1")[0]), float(score(crit, "v2")[0])
    out["trajectory"] = {"t": res.t, "x": res.x[0], "u": res.u[0], "u_con": res.u_con[0]}
    return out


class HeldController:
    """Zero-order hold: calls ``inner`` every ``every`` leaderboard steps and repeats its output in between.

    A policy trained at 100 Hz (``PendubotTorque-v0``) is scored this way at the leaderboard's 2 ms.
    """

    def __init__(self, inner, every: int):
        self.inner, self.every = inner, int(every)
        self._k, self._u = 0, None

    def reset(self, n: int) -> None:
        self.inner.reset(n)
        self._k, self._u = 0, None

    def __call__(self, x, target):
        if self._u is None or self._k % self.every == 0:
            self._u = np.asarray(self.inner(x, target), dtype=float).reshape(len(x))
        self._k += 1
        return self._u


def steps_per_call(control_hz: float) -> int:
    """Leaderboard steps (2 ms) per call of a controller at ``control_hz``, which must divide 500 Hz."""
    steps = 1.0 / (float(control_hz) * DT) if control_hz > 0 else 0.0
    if steps < 1 or abs(steps - round(steps)) > 1e-9:
        raise UserError(
            f"control_hz must divide the plant's 500 Hz (500, 250, 100, 50 ...), not {control_hz}"
        )
    return int(round(steps))


def _control_hz(controller) -> float | None:
    """A controller's own rate if it declares one (``control_hz``, or a PolicyBundle's ``meta``)."""
    hz = getattr(controller, "control_hz", None)
    if hz is None:
        hz = getattr(getattr(controller, "bundle", None), "meta", {}).get("control_hz")
    return None if hz is None else float(hz)


def evaluate_controller(
    controller, control_hz: float | None = None, params: TorqueParams | None = None
) -> dict:
    """The simulation board for any controller, JSON-ready: criteria, success, score_v1, score_v2.

    A controller slower than the leaderboard's 500 Hz (given here, or declared as above) is held between its
    updates; ``control_hz`` in the result says which rate was scored.
    """
    hz = control_hz if control_hz is not None else _control_hz(controller)
    every = 1 if hz is None else steps_per_call(hz)
    scored = controller if every == 1 else HeldController(controller, every)
    out = {k: v for k, v in sim_leaderboard(scored, params).items() if k != "trajectory"}
    out["control_hz"] = 1.0 / (DT * every)
    return out


def _par_list(x0: float, lo: float, hi: float, n: int) -> np.ndarray:
    """double_pendulum's get_par_list: relative range around x0 (odd count), or [0, hi] when x0 = 0."""
    if x0 != 0:
        n = n + 1 if n % 2 == 0 else n
        return np.linspace(lo, hi, n) * x0
    return np.linspace(0, hi, n) * x0


@dataclass(frozen=True)
class Battery:
    """Robustness test sizes: the published full battery or a quick one for tests."""

    n_var: int = 21
    repetitions: int = 10
    perturbation_runs: int = 50
    quick: bool = False

    @classmethod
    def quick_battery(cls) -> Battery:
        return cls(n_var=5, repetitions=3, perturbation_runs=10, quick=True)


def _battery_runs(p: TorqueParams, b: Battery, rng: np.random.Generator):
    """Every run of every test as one batch: params (array fields), Disturbances, test/key per run, values."""
    nv = b.n_var
    model_lists = {
        "Ir": np.linspace(0.0, 1e-4, nv),
        "m1r1": _par_list(p.m1 * p.r1, 0.75, 1.25, nv),
        "I1": _par_list(p.I1, 0.75, 1.25, nv),
        "b1": np.linspace(-0.1, 0.1, nv),
        "cf1": np.linspace(-0.2, 0.2, nv),
        "m2r2": _par_list(p.m2 * p.r2, 0.75, 1.25, nv),
        "m2": _par_list(p.m2, 0.75, 1.25, nv),
        "I2": _par_list(p.I2, 0.75, 1.25, nv),
        "b2": np.linspace(-0.1, 0.1, nv),
        "cf2": np.linspace(-0.2, 0.2, nv),
    }
    values = {
        "velocity_noise": np.linspace(0.0, 0.5, nv),
        "torque_noise": np.linspace(0.0, 1.1, nv),
        "torque_response": np.linspace(0.1, 2.0, nv),
        "delay": np.linspace(0.0, 0.04, nv),
    }
    per = {k: [] for k in ("Ir", "m1", "r1", "I1", "b1", "cf1", "m2", "r2", "I2", "b2", "cf2")}
    labels, keys = [], []

    def add(test, key, **changes):
        for name in per:
            per[name].append(changes.get(name, getattr(p, name)))
        labels.append(test)
        keys.append(key)

    for var, vals in model_lists.items():
        for v in vals:
            if var == "m1r1":
                add("model", var, r1=v / p.m1)
            elif var == "m2r2":
                add("model", var, r2=v / p.m2)
            else:
                add("model", var, **{var: v})
    for test in ("velocity_noise", "torque_noise"):
        for i in range(nv):
            for _ in range(b.repetitions):
                add(test, i)
    for test in ("torque_response", "delay"):
        for i in range(nv):
            add(test, i)
    for i in range(b.perturbation_runs):
        add("perturbation", i)
    n = len(labels)
    labels, keys = np.array(labels), np.array(keys, dtype=object)
    dist = Disturbances.none(n, pulses=3)
    for test, field_name in (("velocity_noise", "vel_noise"), ("torque_noise", "torque_noise")):
        sel = labels == test
        getattr(dist, field_name)[sel] = values[test][keys[sel].astype(int)]
    sel = labels == "torque_response"
    dist.k_resp[sel] = values["torque_response"][keys[sel].astype(int)]
    sel = labels == "delay"
    dist.delay_steps[sel] = (values["delay"][keys[sel].astype(int)] / DT).astype(int)  # int(delay / dt)
    sel = np.flatnonzero(labels == "perturbation")
    mu, sigma, amp = _random_pulses(len(sel), rng)
    dist.pert_mu[sel], dist.pert_sigma[sel], dist.pert_amp[sel] = mu, sigma, amp
    params = replace(p, **{k: np.asarray(v, dtype=float) for k, v in per.items()})
    return params, dist, labels, keys, {**{f"model:{k}": v for k, v in model_lists.items()}, **values}


def _random_pulses(
    m: int, rng, n_per_joint=3, min_t_dist=1.0, sigma_minmax=(0.05, 0.1), amp_minmax=(0.5, 5.0)
):
    """get_random_gauss_perturbation_array for m runs: 3 pulses per joint, ≥ 1 s apart, shuffled."""
    k = 2 * n_per_joint
    wiggle = (T_FINAL - (k + 1) * min_t_dist) / k
    mu = np.cumsum(min_t_dist + rng.random((m, k)) * wiggle, axis=1)
    mu = rng.permuted(mu, axis=1).reshape(m, 2, n_per_joint)
    sigma = sigma_minmax[0] + rng.random((m, 2, n_per_joint)) * (sigma_minmax[1] - sigma_minmax[0])
    span = amp_minmax[1] - amp_minmax[0]
    amp = rng.uniform(-span, span, (m, 2, n_per_joint))
    amp += amp_minmax[0] * np.sign(amp)
    return mu, sigma, amp


def robustness(
    controller, battery: Battery = Battery(), params: TorqueParams | None = None, seed: int = 0
) -> dict:
    """The robustness battery in one batch: per-test scores under the v1 and v2 success rules, both totals."""
    p = params or leaderboard_params()
    rng = np.random.default_rng(seed)
    bparams, dist, labels, keys, values = _battery_runs(p, battery, rng)
    t0 = time.perf_counter()
    res = simulate(controller, len(labels), bparams, dist, rng, record=False)
    elapsed = time.perf_counter() - t0
    succ = {"v2": within_upright(res.x_final, EPS_V2), "v1": res.hit_v1}
    tests = {}
    for rule, s in succ.items():
        per = {}
        for test in ROBUSTNESS_TESTS:
            sel = labels == test
            if test in ("velocity_noise", "torque_noise"):
                reps = s[sel].reshape(battery.n_var, battery.repetitions)
                per[test] = float(np.mean(reps.mean(axis=1) > 0.5))
            else:
                per[test] = float(s[sel].mean())
        tests[rule] = per
    return {
        "mode": "quick" if battery.quick else "full",
        "battery": {
            "n_var": battery.n_var,
            "repetitions": battery.repetitions,
            "perturbation_runs": battery.perturbation_runs,
        },
        "runs": int(len(labels)),
        "seconds": elapsed,
        "tests_v1": tests["v1"],
        "tests_v2": tests["v2"],
        "score_v1": float(np.mean([tests["v1"][k] for k in ROBUSTNESS_TESTS[:5]])),
        "score_v2": float(np.mean([tests["v2"][k] for k in ROBUSTNESS_TESTS])),
        "model_success_v2": {
            var: succ["v2"][(labels == "model") & (keys == var)].astype(int).tolist() for var in MODEL_VARS
        },
        "values": {k: np.round(v, 6).tolist() for k, v in values.items()},
    }


def leaderboard(controller, quick: bool = False, seed: int = 0) -> dict:
    """Simulation scores (v1, v2) and the robustness battery for one controller; says whether it was quick."""
    sim = sim_leaderboard(controller)
    rob = robustness(controller, Battery.quick_battery() if quick else Battery(), seed=seed)
    return {"mode": rob["mode"], "sim": sim, "robustness": rob}


def leaderboard_table(result: dict, name: str = "dexray energy+LQR") -> str:
    """Markdown: our scores placed among the published sim-v2 and robustness-v2 entries (C.1 pendubot)."""
    sim, rob = result["sim"], result["robustness"]
    lines = []
    for title, published, ours in (
        ("Simulation v2 (C.1)", PUBLISHED_SIM_V2, sim["score_v2"]),
        (f"Robustness v2 (C.1, {rob['mode']} battery)", PUBLISHED_ROBUSTNESS_V2, rob["score_v2"]),
    ):
        rows = sorted([*published.items(), (f"**{name}**", ours)], key=lambda kv: -kv[1])
        lines += [f"### {title}", "", "| rank | controller | score |", "|---:|---|---:|"]
        lines += [f"| {i} | {c} | {s:.3f} |" for i, (c, s) in enumerate(rows, 1)]
        lines.append("")
    c = sim
    lines.append(
        f"Ours: success {c['success']}, swing-up {c['swingup_time']:.2f} s, energy {c['energy']:.1f} J, "
        f"max τ {c['max_tau']:.2f} N·m, τ cost {c['tau_cost']:.2f}, smoothness {c['tau_smoothness']:.4f}, "
        f"velocity cost {c['velocity_cost']:.1f}; sim v1 {c['score_v1']:.3f}; "
        f"robustness v1 {rob['score_v1']:.3f}."
    )
    if rob["mode"] == "quick":
        lines.append(
            "Quick battery (fewer values per test): robustness scores are indicative, "
            "not leaderboard numbers."
        )
    return "\n".join(lines)


def plot_timeseries(t, x, u, path, title: str | None = None, limit: float | None = 6.0) -> None:
    """Angles, velocities and torque against time, written as a PNG (Agg canvas, no global backend change)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t, x, u = np.asarray(t), np.asarray(x), np.asarray(u)
    x = x[: len(t)]
    u = u.reshape(len(u), -1)[: len(t), 0]
    fig = Figure(figsize=(8, 7), tight_layout=True)
    FigureCanvasAgg(fig)
    ax = fig.subplots(3, 1, sharex=True)
    ax[0].plot(t, wrap_angle(x[:, 0]), label="θ1 (wrapped)")
    ax[0].plot(t, wrap_angle(x[:, 1]), label="θ2 (wrapped)")
    ax[0].set_ylabel("angle [rad]")
    ax[1].plot(t, x[:, 2], label="θ̇1")
    ax[1].plot(t, x[:, 3], label="θ̇2")
    ax[1].set_ylabel("velocity [rad/s]")
    ax[2].plot(t, u, label="u")
    if limit:
        for s in (-limit, limit):
            ax[2].axhline(s, color="grey", lw=0.8, ls="--")
    ax[2].set_ylabel("input")
    ax[2].set_xlabel("time [s]")
    for a in ax:
        a.legend(loc="upper right")
        a.grid(alpha=0.3)
    if title:
        ax[0].set_title(title)
    fig.savefig(path, dpi=100)
