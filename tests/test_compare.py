"""`dexray compare`: runs' metrics against samples and wall-clock, summary rows, user errors."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from dexray.cluster.cli import app
from dexray.cluster.compare import compare_runs, run_curve, run_label
from dexray.cluster.errors import UserError

KEY = "episode/cycle_success_mean"


def _run(root, name, rows):
    """A run directory whose metrics.csv has (env_steps, wall_time, sample_s, update_s, success) rows."""
    d = root / f"20261225-010203-{name}"
    d.mkdir()
    lines = ["step,wall_time,env_steps,time/sample_s,time/update_s,episode/cycle_success_mean"]
    lines += [f"{int(s)},{w},{s},{a},{b},{'' if v is None else v}" for s, w, a, b, v in rows]
    (d / "metrics.csv").write_text("\n".join(lines) + "\n")
    return d


def test_curves_count_wall_clock_from_the_first_iteration_and_summarise(tmp_path):
    # the first iteration took 8 + 2 s and was logged at t = 1000 s; a resumed run repeats a row
    fast = _run(tmp_path, "w2", [(500, 1000.0, 8, 2, None), (500, 1000.0, 8, 2, None),
                                 (1000, 1010.0, 8, 2, 0.5), (1500, 1020.0, 8, 2, 0.75)])  # fmt: skip
    slow = _run(tmp_path, "w1", [(500, 50.0, 16, 4, 0.25), (1000, 70.0, 16, 4, 0.5)])
    assert run_label(fast) == "w2" and run_label(tmp_path) == tmp_path.name
    c = run_curve(fast, "episode/cycle_success_mean")
    assert list(c["samples"]) == [500, 1000, 1500]
    assert c["minutes"] == pytest.approx([10 / 60, 20 / 60, 30 / 60])
    out = compare_runs({"w2": fast, "w1": slow}, "episode/cycle_success_mean", tmp_path / "cmp.png")
    assert (tmp_path / "cmp.png").stat().st_size > 10_000
    w2, w1 = out["runs"]["w2"], out["runs"]["w1"]
    assert w2["env_steps"] == 1500 and w2["env_steps_per_s"] == pytest.approx(1500 / 30)
    assert w2["last"] == 0.75 and w2["best"] == 0.75
    assert w1["env_steps_per_s"] == pytest.approx(1000 / 40) and w1["last"] == 0.5


def test_cli_prints_a_table_writes_json_and_rejects_mistakes_in_one_line(tmp_path):
    a = _run(tmp_path, "rsi", [(512, 10.0, 1, 1, 0.9)])
    b = _run(tmp_path, "norsi", [(512, 10.0, 1, 1, 0.1)])
    runner = CliRunner()
    res = runner.invoke(app, ["compare", str(a), str(b), "--key", KEY, "--json", str(tmp_path / "c.json")])
    assert res.exit_code == 0, res.output
    assert "| rsi | 512 |" in res.output and "| norsi | 512 |" in res.output
    assert json.loads((tmp_path / "c.json").read_text())["runs"]["norsi"]["last"] == 0.1
    res = runner.invoke(app, ["compare", str(a), str(b), "--label", "only-one"])
    assert isinstance(res.exception, UserError)
    assert "--label was given 1 times for 2 runs" in str(res.exception)
    with pytest.raises(UserError, match="has no column 'nope'"):
        compare_runs({"a": a}, "nope")
    with pytest.raises(UserError, match="metrics file not found"):
        run_curve(tmp_path, "episode/cycle_success_mean")
