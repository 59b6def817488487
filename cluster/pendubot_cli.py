"""`dexray pendubot ...`: train, evaluate, run on the simulated rig, and score on the leaderboard."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from dexray.cluster.errors import UserError

app = typer.Typer(
    help="The pendubot pipeline: TQC in sim → controller on a Zenoh-linked simulated rig → MCAP."
)

SHIPPED = Path(__file__).resolve().parents[1] / "assets" / "policies" / "pendubot_tqc.npz"


def _controller(spec: str, plant: str = "accel"):
    """'energy-lqr' (the model-based baseline) or a PolicyBundle path."""
    if spec == "energy-lqr":
        from dexray.planners.pendubot_control import EnergyLQRAccel, EnergyLQRTorque

        return EnergyLQRAccel() if plant == "accel" else EnergyLQRTorque()
    from dexray.learners.bundle import PolicyBundle

    return PolicyBundle.load(spec).controller()


@app.command()
def train(
    config: Path = typer.Option(None, "--config", help="YAML file overriding the defaults."),
    set_: list[str] = typer.Option(
        [], "--set", help="Override one key, e.g. --set train.total_env_steps=50000."
    ),
    resume: Path = typer.Option(None, "--resume", help="Continue the run in this run directory."),
    init_from: Path = typer.Option(
        None,
        "--init-from",
        help="Start a new run from this run's latest networks, with an empty replay (fine-tuning).",
    ),
    relabel_replay: bool = typer.Option(
        False, "--relabel-replay", help="With --init-from: keep its replay, rewards recomputed for this run."
    ),
    plant: str = typer.Option(
        None, "--plant", help="accel (the seed's rig) or c1-torque (double_pendulum C.1)."
    ),
    run_root: Path = typer.Option(Path("runs"), "--run-root", help="Where run directories are created."),
    export: Path = typer.Option(None, "--export", help="Also copy the trained policy bundle here."),
    max_minutes: float = typer.Option(None, "--max-minutes", help="Stop (and checkpoint) after this long."),
    address: str = typer.Option(None, "--address", help="Ray cluster; default RAY_ADDRESS, else embedded."),
) -> None:
    """Train a TQC pendubot policy with rollout workers on the cluster; export a PolicyBundle."""
    import shutil

    from dexray.cluster.config import load_config
    from dexray.cluster.pendubot import PendubotTrainConfig
    from dexray.cluster.pendubot import train as run_training

    overrides = list(set_) + ([f"env.plant={plant}"] if plant else [])
    if resume is not None:
        config = config or Path(resume) / "config.yaml"
        if not Path(config).is_file():
            raise UserError(f"{resume} is not a pendubot run directory (no config.yaml)")
    if resume is not None and init_from is not None:
        raise UserError("--resume and --init-from exclude each other")
    if relabel_replay and init_from is None:
        raise UserError("--relabel-replay goes with --init-from")
    cfg = load_config(PendubotTrainConfig, config, overrides)
    run, path = run_training(
        cfg,
        run_root=str(run_root),
        resume=str(resume) if resume else None,
        address=address,
        max_seconds=max_minutes * 60 if max_minutes else None,
        init_from=str(init_from) if init_from else None,
        relabel_replay=relabel_replay,
    )
    if export is not None:
        export.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, export)
    print(f"run directory: {run.path}\npolicy: {path}\nreport: {run.report_path}")


@app.command("eval")
def eval_cmd(
    policy: str = typer.Option(str(SHIPPED), "--policy", help="A PolicyBundle path, or 'energy-lqr'."),
    plot: Path = typer.Option(None, "--plot", help="Write angle/torque traces here (PNG)."),
) -> None:
    """Swing-up from hanging to each target on the nominal analytic plant; prints JSON metrics."""
    from dexray.cluster.pendubot import evaluate_accel, plot_evaluation_traces

    controller = _controller(policy)
    print(json.dumps(evaluate_accel(controller), indent=2))
    if plot is not None:
        plot_evaluation_traces(controller, plot)
        print(f"plot: {plot}")


@app.command()
def hil(
    policy: str = typer.Option(str(SHIPPED), "--policy", help="A PolicyBundle path, or 'energy-lqr'."),
    seconds: float = typer.Option(None, "--seconds", help="Run length (default: the scenario's, 23 s)."),
    record: Path = typer.Option(None, "--record", help="Write every bus channel to this MCAP file."),
    json_out: Path = typer.Option(None, "--json", help="Write the metrics here as JSON."),
    rate_hz: float = typer.Option(1000.0, "--rate", help="Plant rate in Hz (LW-RCP: up to 2000)."),
    ideal: bool = typer.Option(False, "--ideal", help="No sim-to-real gap (θ̈1 = u exactly, exact sensing)."),
    plot: Path = typer.Option(None, "--plot", help="Write θ1/θ2/u traces from the recording (PNG)."),
    seed: int = typer.Option(0, "--seed"),
    offline: bool = typer.Option(
        False,
        "--offline",
        help="The same physics and protocol stepped in one process, faster than real time (no bus, no MCAP).",
    ),
) -> None:
    """Run the rig scenario: swing-up → 0 → −30° → +30° → 0 → push → recovery, over Zenoh."""
    from dexray.actors.hardware.pendubot_metrics import metrics_json
    from dexray.actors.hardware.pendubot_rig import RigGap, run_hil_scenario
    from dexray.cluster.rundir import atomic_write_text

    if plot is not None and record is None:
        raise UserError("--plot reads the recording: give --record OUT.mcap as well")
    if offline and record is not None:
        raise UserError("--offline has no bus to record: drop --record")
    target = policy if policy == "energy-lqr" else str(policy)
    controller = _controller(target) if policy == "energy-lqr" else target
    gap = RigGap.ideal() if ideal else RigGap()
    if offline:
        from dexray.actors.hardware.pendubot_offline import run_offline_scenario

        metrics = run_offline_scenario(controller, gap, seconds=seconds, rate_hz=rate_hz, seed=seed)
    else:
        metrics = run_hil_scenario(controller, seconds, record, rate_hz=rate_hz, gap=gap, seed=seed)
    text = metrics_json(metrics)
    if json_out is not None:
        atomic_write_text(json_out, text + "\n")
    print(text)
    if plot is not None:
        from dexray.actors.hardware.pendubot_plots import plot_hil_recording

        plot_hil_recording(record, plot)
        print(f"plot: {plot}")


@app.command()
def score(
    controller: str = typer.Option(
        "energy-lqr", "--controller", help="'energy-lqr' or a C.1 PolicyBundle path."
    ),
    quick: bool = typer.Option(False, "--quick", help="A reduced robustness battery (indicative only)."),
    json_out: Path = typer.Option(None, "--json", help="Write all scores here as JSON."),
    table: Path = typer.Option(None, "--table", help="Write the leaderboard table here (markdown)."),
    plot: Path = typer.Option(None, "--plot", help="Write the nominal run's time series here (PNG)."),
    seed: int = typer.Option(0, "--seed"),
    control_hz: int = typer.Option(
        None, "--control-hz", help="Call the policy at this rate (default: its bundle's control_hz)."
    ),
    velocity_filter: float = typer.Option(
        None, "--velocity-filter", help="Low-pass the measured rates, v̂ ← αv + (1−α)v̂ per call (α)."
    ),
    lqr_r: float = typer.Option(
        None, "--lqr-r", help="Hand the catch to the upright LQR with this control weight R (see --lqr-gate)."
    ),
    lqr_gate: float = typer.Option(
        None,
        "--lqr-gate",
        help="The LQR takes over below this cost-to-go eᵀSe, hands back above twice it; 0 removes a hold.",
    ),
    export: Path = typer.Option(
        None, "--export", help="Write the policy with these deployment settings and its scores here."
    ),
) -> None:
    """RealAIGym leaderboard criteria, v1/v2 scores and the robustness battery on the C.1 torque plant.

    A policy is scored at its bundle's rate and velocity filter unless --control-hz / --velocity-filter
    say otherwise; --lqr-r with --lqr-gate hands its catch to the upright LQR (a hold, the SAC-LQR pattern);
    --export saves it with the settings that were scored (a deployment, same weights)."""
    from dexray.actors.envs.pendubot_leaderboard import (
        HeldController,
        leaderboard,
        leaderboard_table,
        plot_timeseries,
        steps_per_call,
    )
    from dexray.cluster.rundir import atomic_write_text

    name = "dexray energy+LQR"
    ctrl = _controller(controller, plant="c1-torque")
    deploying = control_hz or velocity_filter or export or lqr_r is not None or lqr_gate is not None
    if controller == "energy-lqr" and deploying:
        raise UserError(
            "--control-hz, --velocity-filter, --lqr-r, --lqr-gate and --export apply to a policy bundle"
        )
    if controller != "energy-lqr":
        from dexray.learners.bundle import BundleController

        bundle = ctrl.bundle
        if bundle.meta.get("plant") != "c1-torque":
            raise UserError(f"{controller} was trained on plant {bundle.meta.get('plant')!r}, not c1-torque")
        deployment = _deployment(bundle.meta, control_hz, velocity_filter, lqr_r, lqr_gate)
        bundle.meta.update(deployment)
        for key in [k for k, v in deployment.items() if v is None]:  # a setting removed (--lqr-gate 0)
            del bundle.meta[key]
        ctrl = BundleController(bundle)
        ctrl = HeldController(ctrl, steps_per_call(bundle.meta["control_hz"]))  # refuses a bad rate
        name = f"dexray {bundle.meta.get('algorithm', 'policy').upper()}"
        if "lqr_hold" in bundle.meta:
            name += " + LQR hold"
    result = leaderboard(ctrl, quick=quick, seed=seed)
    text = leaderboard_table(result, name=name)
    print(text)
    if table is not None:
        atomic_write_text(table, text + "\n")
    if plot is not None:
        tr = result["sim"]["trajectory"]
        plot_timeseries(tr["t"], tr["x"], tr["u"], plot, f"{name} on C.1 (leaderboard simulation)")
    out = {**result, "sim": {k: v for k, v in result["sim"].items() if k != "trajectory"}}
    if json_out is not None:
        atomic_write_text(json_out, json.dumps(out, indent=2, default=float) + "\n")
    if export is not None:
        rob = result["robustness"]
        bundle.meta["leaderboard"] = json.dumps(
            {
                "seed": seed,
                "sim": {k: v for k, v in out["sim"].items() if k != "criteria"},
                "robustness": {k: rob[k] for k in ("mode", "score_v1", "score_v2", "tests_v1", "tests_v2")},
            },
            default=float,
        )
        print(f"policy: {bundle.save(export)}")


def _deployment(
    meta: dict,
    control_hz: int | None,
    velocity_filter: float | None,
    lqr_r: float | None = None,
    lqr_gate: float | None = None,
) -> dict:
    """The rate, velocity filter and LQR hold a bundle is called with; a new rate keeps the trained one
    on record, and a hold is designed at the rate the bundle is called at."""
    from dexray.actors.envs.pendubot_leaderboard import DT, steps_per_call

    out = {"control_hz": int(control_hz or meta.get("control_hz", 100))}
    if control_hz and "trained_hz" not in meta:
        out["trained_hz"] = int(meta.get("control_hz", 100))
    if velocity_filter is not None:
        out["velocity_filter_alpha"] = float(velocity_filter)
    if lqr_gate == 0:
        out["lqr_hold"] = None
        return out
    held = meta.get("lqr_hold")
    if held and control_hz and lqr_r is None and lqr_gate is None:  # a new rate: the same hold, redesigned
        lqr_r, lqr_gate = held["r"], held["rho_in"]
    if lqr_r is None and lqr_gate is None:
        return out
    if lqr_r is None or lqr_gate is None:
        raise UserError("an LQR hold needs both --lqr-r and --lqr-gate")
    if lqr_r <= 0 or lqr_gate < 0:
        raise UserError(f"--lqr-r must be > 0 and --lqr-gate >= 0, not {lqr_r} and {lqr_gate}")
    from dexray.planners.pendubot_control import LQRHold

    dt = steps_per_call(out["control_hz"]) * DT  # refuses a rate that does not divide 500 Hz
    out["lqr_hold"] = LQRHold.design(lqr_r, lqr_gate, dt=dt).to_meta()
    return out
