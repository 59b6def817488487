"""The G1 teacher pipeline: policy file and its layout check, resume refusals, the bench, and (slow) a
short PPO run on the embedded cluster with checkpoints, --resume, metrics and plots."""

import math

import numpy as np
import pytest
import torch

from dexray.actors.envs.g1_obs import ACTION_DIM, TEACHER_DIM
from dexray.cluster.errors import UserError
from dexray.cluster.g1 import (
    G1EnvConfig,
    TeacherPolicy,
    TeacherTrainConfig,
    _policy_meta,
    bench_g1,
    summarize_episodes,
    train_teacher,
)
from dexray.cluster.rundir import RunDir, save_checkpoint
from dexray.learners.networks import GaussianActorCritic


def _policy():
    net = GaussianActorCritic(TEACHER_DIM, ACTION_DIM, [512, 256, 128], 0.5)
    state = {k: v.detach().numpy() for k, v in net.state_dict().items()}
    return net, TeacherPolicy.from_actor_state(state, _policy_meta(TeacherTrainConfig(), "test"))


def test_the_teacher_file_acts_like_the_trained_actor_and_checks_its_layout(tmp_path):
    net, policy = _policy()
    obs = np.random.default_rng(0).standard_normal((5, TEACHER_DIM)).astype(np.float32)
    with torch.no_grad():
        want = net.actor(torch.from_numpy(obs)).clamp(-1, 1).numpy()
    loaded = TeacherPolicy.load(policy.save(tmp_path / "teacher.npz"))
    np.testing.assert_allclose(loaded.act(obs), want, atol=1e-5)
    assert loaded.meta["obs_layout"] == "dexray-g1-placepick-obs-v1" and loaded.meta["hidden"] == [
        512,
        256,
        128,
    ]
    other = TeacherPolicy(policy.layers, {**policy.meta, "obs_layout": "dexray-g1-placepick-obs-v0"})
    with pytest.raises(UserError, match="observation layout 'dexray-g1-placepick-obs-v0'"):
        TeacherPolicy.load(other.save(tmp_path / "old.npz"))
    with pytest.raises(UserError, match="not found"):
        TeacherPolicy.load(tmp_path / "nope.npz")


def test_resuming_a_checkpoint_of_another_observation_layout_is_refused(tmp_path):
    run = RunDir.create("g1", "old", root=tmp_path)
    save_checkpoint(run, 10, {"obs_layout": "dexray-g1-placepick-obs-v0", "obs_dim": 200, "learner": {}})
    with pytest.raises(UserError, match="observation layout 'dexray-g1-placepick-obs-v0'"):
        train_teacher(TeacherTrainConfig(), run_root=str(tmp_path), resume=str(run.path))
    empty = RunDir.create("g1", "empty", root=tmp_path)
    with pytest.raises(UserError, match="no checkpoint"):
        train_teacher(TeacherTrainConfig(), run_root=str(tmp_path), resume=str(empty.path))


def test_cycle_success_counts_cycles_over_attempts():
    rows = [
        {
            "cycles": 3.0,
            "cycles_attempted": 3.0,
            "cycle_time_s": 16.0,
            "bootstrap_failed": 0.0,
            "failed": 0.0,
        },
        {
            "cycles": 1.0,
            "cycles_attempted": 2.0,
            "cycle_time_s": 18.0,
            "bootstrap_failed": 0.0,
            "failed": 1.0,
        },
        {
            "cycles": 0.0,
            "cycles_attempted": 0.0,
            "cycle_time_s": math.nan,
            "bootstrap_failed": 1.0,
            "failed": 1.0,
        },
    ]
    s = summarize_episodes(rows)
    assert s["cycle_success"] == pytest.approx(0.8) and s["consecutive_cycles_max"] == 3
    assert s["cycle_time_s"] == pytest.approx(17.0) and s["bootstrap_failures"] == 1
    assert s["first_visit_success"] == pytest.approx(2 / 3)
    assert s["episode_success"] == pytest.approx(1 / 3)


def test_bench_reports_env_and_mj_step_rates_from_one_run():
    r = bench_g1(seconds=0.3, episodes=1, max_cycles=1)
    for key in (
        "teacher_cycle_success",
        "consecutive_cycles",
        "cycle_time_s",
        "env_steps_per_s",
        "mj_step_per_s",
    ):
        assert key in r
    assert r["physics_steps_per_env_step"] == 25
    # an env step is 25 physics steps plus 5 WBC calls and the observation: slower than 25 mj_steps
    assert 0 < r["env_steps_per_s"] < r["mj_step_per_s"] / 25
    assert r["env_overhead_vs_mj_step"] > 1.0
    assert r["demonstrator_episodes"] == 1 and r["teacher_cycle_success"] is None


@pytest.mark.slow
def test_a_short_teacher_run_checkpoints_resumes_and_plots(tmp_path):
    cfg = TeacherTrainConfig(
        name="tiny",
        env=G1EnvConfig(max_cycles=1, max_seconds=2.0),
        num_workers=1,
        envs_per_worker=2,
        steps_per_iteration=16,
        total_env_steps=64,
        checkpoint_every=1,
        eval_episodes=1,
    )
    run, path, final = train_teacher(cfg, run_root=str(tmp_path))
    from dexray.cluster.metrics import read_metrics_csv

    cols = read_metrics_csv(run.metrics_csv)
    assert cols["step"][-1] == 64 and np.isfinite(cols["episode/return_mean"]).any()
    assert (run.plots_dir / "learning_curves.png").is_file() and run.report_path.is_file()
    assert TeacherPolicy.load(path).meta["env_steps"] == 64 and final["episodes"] == 1
    cfg.total_env_steps = 96
    run2, path2, _ = train_teacher(cfg, run_root=str(tmp_path), resume=str(run.path))
    assert run2.path == run.path and TeacherPolicy.load(path2).meta["env_steps"] == 96
    assert read_metrics_csv(run.metrics_csv)["step"][-1] == 96


def test_the_shipped_finetune_config_loads_over_the_paper_defaults():
    """assets/configs/g1_teacher_finetune.yaml (the shipped PPO teacher's and the study's base) keeps the
    paper's PPO settings and changes only the step size, the noise and the PPO batch."""
    from pathlib import Path

    from dexray.cluster.config import load_config

    path = Path(__file__).resolve().parents[1] / "assets" / "configs" / "g1_teacher_finetune.yaml"
    cfg = load_config(TeacherTrainConfig, path, ["init_bc=clone/bc.pt"])
    paper = TeacherTrainConfig().ppo
    assert cfg.ppo.gamma == paper.gamma == 0.998 and cfg.ppo.entropy_coef == paper.entropy_coef == 0.01
    assert cfg.ppo.hidden == paper.hidden == [512, 256, 128] and cfg.ppo.value_loss_coef == 1.0
    assert cfg.ppo.schedule == "adaptive" and cfg.ppo.desired_kl == 0.003 and cfg.ppo.init_std == 0.2
    assert tuple(cfg.ppo.lr_bounds) == (1e-7, 1e-4) and cfg.total_env_steps == 100_000
    assert cfg.steps_per_iteration == 512 and TeacherTrainConfig().steps_per_iteration == 64
    assert cfg.init_bc == "clone/bc.pt" and cfg.env.max_cycles == 6 and cfg.bc_coef == 0.0
