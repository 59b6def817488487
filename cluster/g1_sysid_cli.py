"""`dexray g1 sysid`: the finger system identification of `cluster.g1_sysid` (kept light to import)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from dexray.cluster.errors import UserError


def sysid_cmd(
    out: Path = typer.Option(Path("runs/g1_sysid"), "--out", help="Output directory."),
    record: Path = typer.Option(
        None, "--record", help="Fit this recorded trajectory file (.npz, dexray-g1-hand-record/1)."
    ),
    init: Path = typer.Option(None, "--init", help="Initial guess (hand_dynamics.json); default nominal."),
    fixtures: str = typer.Option("free,object", "--fixtures", help="Rig trials to record: free, object."),
    noise: float = typer.Option(0.002, "--noise", help="Rig encoder noise std (rad)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the rig's encoder noise."),
    iterations: int = typer.Option(30, "--iterations", help="Most optimiser iterations."),
    rig_friction: float = typer.Option(
        1.0, "--rig-friction", help="Scale the rig fingers' dry friction (unfitted unless --fit-friction)."
    ),
    fit_friction: bool = typer.Option(
        False, "--fit-friction", help="Fit the fingers' dry friction too (a 4th value per joint role)."
    ),
) -> None:
    """Finger SysID (VIRAL §4.1): grasp–release on the rig, replay in sim, fit armature/stiffness/damping.

    Writes OUT/hand_dynamics.json (fitted values and fit statistics), OUT/sysid.png and, without
    --record, OUT/record.npz: the rig's log (its hand has RIG_HAND's deliberately different values).
    """
    from dexray.cluster.g1_sysid import FIXTURES, run_sysid

    names = tuple(f.strip() for f in fixtures.split(",") if f.strip())
    if not names or set(names) - set(FIXTURES):
        raise UserError(f"--fixtures takes a comma list of {', '.join(FIXTURES)}, not {fixtures!r}")
    if noise < 0 or iterations < 1 or rig_friction < 0:
        raise UserError("--noise and --rig-friction must be ≥ 0 and --iterations ≥ 1")
    s = run_sysid(out, record, init, names, noise, seed, iterations, rig_friction, fit_friction)
    brief = {k: s[k] for k in ("rmse_before_rad", "rmse_after_rad", "replays", "seconds")}
    if "max_rel_error" in s:
        brief["max_rel_error_vs_rig"] = s["max_rel_error"]
    print(json.dumps(brief, indent=2, default=float))
    print(
        f"trajectory RMSE {s['rmse_before_rad']:.4f} rad before fit -> {s['rmse_after_rad']:.4f} rad after"
        f"\nhand dynamics: {out / 'hand_dynamics.json'}\nplot: {out / 'sysid.png'}"
    )
