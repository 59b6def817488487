"""The student's ablation study: every variant is a valid training config that fits the two-core
cluster, and the table reads what the evaluations wrote."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pytest

from dexray.cluster.config import load_config
from dexray.cluster.g1_student import StudentTrainConfig
from dexray.cluster.runtime import Demand, check_fits

STUDY = Path(__file__).resolve().parents[1] / "assets" / "studies" / "g1_student_ablations"
TEACHER = Path(__file__).resolve().parents[1] / "assets" / "policies" / "g1_teacher_ppo.npz"
RUN_SH_BASE = ["student.aux=task", "dagger.capacity=200000", "dagger.updates_per_batch=16"]


@pytest.fixture(scope="module")
def ablations():
    spec = importlib.util.spec_from_file_location("g1_student_ablations", STUDY / "ablations.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_variant_is_a_valid_config_that_fits_two_cores_and_differs_from_the_base(ablations):
    variants = ablations.variants()
    assert len(variants) == 16 and variants["base"] == {}
    configs = {}
    for name, overrides in variants.items():
        sets = [f"teacher={TEACHER}", *RUN_SH_BASE, *(f"{k}={v}" for k, v in overrides.items())]
        cfg = load_config(StudentTrainConfig, None, sets)
        cfg.validate()
        check_fits([Demand("worker", {"CPU": cfg.worker_cpus}, cfg.num_workers)], [{"CPU": 2.0}])
        configs[name] = cfg
    assert configs["alpha1"].alpha == 1.0 and configs["base"].alpha == 0.5
    assert configs["dr-none"].dr == "off" and configs["lstm8"].student.history == "lstm"
    assert (
        configs["ssl"].student.encoder == "pretrained" and Path(configs["ssl"].student.encoder_path).is_file()
    )
    # the scaling runs keep 8 envs and the base's gradient steps per env sample
    for n in (1, 2, 4, 8):
        w = configs[f"w{n}"]
        assert w.num_workers * w.envs_per_worker == 8
        per_sample = w.dagger.updates_per_batch / (8 * w.steps_per_collection)
        base = configs["base"]
        assert per_sample == base.dagger.updates_per_batch / (4 * base.steps_per_collection)


def test_the_table_reads_the_evaluations_and_leaves_gaps_for_what_did_not_run(ablations, tmp_path):
    def write_eval(name, look, episodes, bootstrap_failures, stage):
        first = 1 - bootstrap_failures / episodes
        m = {"episodes": episodes, "first_visit_success": first, "stage_reached_mean": stage}
        (tmp_path / f"eval-{name}-{look}.json").write_text(json.dumps({**m, "cycle_success": math.nan}))

    write_eval("base", "full", 10, 3, 4.5)
    write_eval("base", "rig", 10, 8, 3.0)
    table = ablations.collect(tmp_path)
    assert set(table) == {"alpha", "encoder", "history", "randomisation", "workers"}
    base = table["alpha"]["base"]
    assert base["full"]["first_visits"] == pytest.approx(0.7) and base["rig"]["stage_reached"] == 3.0
    assert table["alpha"]["alpha1"]["full"] == {} and table["alpha"]["alpha1"]["run"] is None
    text = ablations.markdown(table)
    assert "| alpha | base | – | – | 0.7 | 4.5 | 0.2 | 3 |" in text
    assert ablations.plot(table, tmp_path / "ablations.png").stat().st_size > 1000
