"""`dexray g1 hil`: the place-pick loop on the simulated G1 rig over Zenoh, scored as the paper scores it.

The run attempts ``--cycles`` place-pick cycles. A failed cycle (dropped, knocked, a stage timeout) ends
its episode; the plant then resets the world (a fresh start, the next seed) and the loop goes on until
``--cycles`` cycles were attempted. A safety stop (a fault or a watchdog) ends the run; so does
``--max-episodes`` (a fresh start's bootstrap pick is not a cycle: a policy failing there attempts none).
The JSON: ``cycles_attempted``, ``cycles_succeeded``, ``consecutive_cycles`` (the longest run of
successes with no failure in between, across episodes), ``cycle_time_s`` (mean of the successful
cycles), ``episodes``, ``per_episode`` rows, ``safety`` (the last episode's) and ``safety_events``
(every stop), the plant's pace (``realtime_factor``), the camera frame rate achieved, every node's
statistics and, with ``--record`` (the default), the MCAP file of every channel including the camera
frames. Numbers that do not exist (no completed cycle: no cycle time) are written as null. Scoring
details: `actors.hardware.g1_rig`.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import typer

from dexray.cluster.errors import UserError


def _jsonable(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    return x


def run_g1_hil(
    policy: str | Path,
    cycles: int,
    seed: int = 0,
    record: str | Path | None = None,
    pace: float = 1.0,
    hand: str | None = None,
    look: str = "rig",
    camera_hz: float = 25.0,
    max_episodes: int | None = None,
) -> dict:
    """Run the loop on the rig (module doc) and return the result as a dict."""
    from dexray.actors.hardware.g1_plant import PlantConfig
    from dexray.actors.hardware.g1_rig import G1Rig, RigConfig

    if cycles < 1:
        raise UserError(f"--cycles must be at least 1, got {cycles}")
    if pace < 0:
        raise UserError(f"--pace must be ≥ 0 (0: as fast as the plant can), got {pace}")
    if max_episodes is not None and max_episodes < 1:
        raise UserError(f"--max-episodes must be at least 1, got {max_episodes}")
    if hand not in (None, "rig") and not Path(hand).is_file():
        raise UserError(f"--hand is 'rig' or a hand dynamics file; no file at {hand}")
    plant = replace(PlantConfig(), pace=pace, look=look, camera_hz=camera_hz)
    with G1Rig(policy, RigConfig(plant=plant), record=record, hand_dynamics=hand) as rig:
        result = rig.run_cycles(cycles, seed=seed, max_episodes=max_episodes)
    result["safety_events"] = rig.node_stats.get("g1-safety", {}).get("events", [])
    result["nodes"] = rig.node_stats
    result["plant_config"] = vars(rig.plant_config)
    result.update(
        policy=str(policy), policy_kind=rig.controller.kind, seed=seed, cycles_requested=cycles, hand=hand
    )
    if record is not None:
        from dexray.cluster.recorder import list_channels

        result["record"] = str(record)
        result["recorder"] = rig.recorder_stats
        result["channels"] = {k: v["messages"] for k, v in list_channels(record).items()}
    return _jsonable(result)


def hil_cmd(
    policy: Path = typer.Option(..., "--policy", help="A student file or (sim-only check) a teacher.npz."),
    cycles: int = typer.Option(
        5, "--cycles", help="Place-pick cycles to attempt; a failed one is followed by a fresh start."
    ),
    json_out: Path = typer.Option(..., "--json", help="Write the result here as JSON."),
    seed: int = typer.Option(0, "--seed", help="Seed of the first fresh start (then seed + 1, ...)."),
    max_episodes: int = typer.Option(
        None, "--max-episodes", help="Stop after this many episodes (default: 2 x cycles + 3)."
    ),
    record: bool = typer.Option(True, "--record/--no-record", help="Record every channel to MCAP."),
    mcap: Path = typer.Option(None, "--mcap", help="Where the recording goes (default: the JSON's .mcap)."),
    pace: float = typer.Option(1.0, "--pace", help="Plant time per wall time at most (1: real time)."),
    hand: str = typer.Option(None, "--hand", help="Rig hand dynamics: 'rig' (RIG_HAND) or a saved file."),
    look: str = typer.Option("rig", "--look", help="Camera look: rig (held-out), train, off."),
    camera_hz: float = typer.Option(25.0, "--camera-hz", help="Camera rate (divides 50 Hz)."),
) -> None:
    """Attempt N place-pick cycles on the simulated G1 rig over Zenoh (fresh starts after failures);
    writes cycles attempted/succeeded, the longest consecutive run and the cycle time as JSON."""
    from dexray.cluster.rundir import atomic_write_text

    if look not in ("rig", "train", "off"):
        raise UserError(f"--look must be rig, train or off, not {look!r}")
    path = (mcap or json_out.with_suffix(".mcap")) if record else None
    result = run_g1_hil(
        policy,
        cycles,
        seed=seed,
        record=path,
        pace=pace,
        hand=hand,
        look=look,
        camera_hz=camera_hz,
        max_episodes=max_episodes,
    )
    text = json.dumps(result, indent=2)
    atomic_write_text(json_out, text + "\n")
    keys = ("cycles_attempted", "cycles_succeeded", "consecutive_cycles", "cycle_time_s", "episodes")
    keys += ("bootstrap_failures", "failures", "ended_by")
    print(json.dumps({k: result[k] for k in keys} | {"safety": result["safety"]}, indent=2))
    if result["ended_by"] == "safety_stop":
        print(f"safety stop ({result['safety']['fault']}): {result['safety']['reason']}")
    print(f"result: {json_out}" + (f"\nrecording: {path}" if path else ""))
