"""Stages 1 and 2 and the evaluation on the rig, end to end on a small budget (Stage 0's output stubbed).

τ_sim here is the scripted pianist's rollout (so the test does not depend on a PPO run), π_sim a tiny
untrained policy (for the closed-loop and hybrid rows); everything after that is the real pipeline.
"""

import json

import numpy as np
import pytest

from dexray.actors.envs.piano import PianoEnv, ScriptedPianist
from dexray.cluster.config import load_config, save_config
from dexray.cluster.piano import PianoConfig, deterministic_rollout, save_sim_policy, save_trajectory
from dexray.cluster.rundir import RunDir

SONG = "hot_cross_buns"
OVERRIDES = [
    f"song={SONG}",
    "rig.budget_steps=1120",  # 7 episodes of 160 steps for stages 1 + 2
    "rig.eval_episodes=1",
    "refine.max_iterations=2",
    "resrl.learning_starts=160",
    "resrl.eval_every=2",
    "resrl.td3.actor_hidden=[32,32]",
    "resrl.td3.critic_hidden=[32,32]",
    "resrl.td3.batch_size=64",
]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    import torch

    from dexray.learners.ppo import PPO, PPOConfig

    cfg = load_config(PianoConfig, None, OVERRIDES)
    run = RunDir.create("piano", SONG, root=tmp_path_factory.mktemp("runs"))
    save_config(cfg, run.config_path)
    env_kwargs = cfg.env.kwargs(SONG)
    env = PianoEnv(**env_kwargs)
    pianist = ScriptedPianist(env.scene, env.song)

    def scripted(obs):
        return pianist(env) / env.cfg["action_scale"]

    rollout = deterministic_rollout(scripted, env)
    (run.path / "stage0").mkdir()
    save_trajectory(run.path / "stage0" / "trajectory_sim.npz", {**rollout, "env_steps": 0, "iteration": 0})
    torch.manual_seed(0)
    ppo = PPO(env.observation_space.shape[0], env.action_space.shape[0], PPOConfig(hidden=[32, 32]))
    save_sim_policy(run.path / "stage0" / "policy_best.pt", ppo, env_kwargs, {"song": SONG})
    return run, cfg, rollout


def test_refine_resrl_eval(run, tmp_path):
    from dexray.cluster.piano_eval import evaluate_many
    from dexray.cluster.piano_stages import refine, resrl
    from dexray.cluster.recorder import list_channels

    run, cfg, rollout = run
    assert rollout["f1"] > 0.95
    s1 = refine(cfg, run)
    assert s1["rig_steps"] == 2 * 160 and len(s1["history"]) == 2
    assert s1["best"]["f1"] == max(h["f1"] for h in s1["history"])
    assert (run.path / "stage1" / "trajectory_refined.npz").is_file()
    assert "dexray/piano/keyboard/midi" in list_channels(run.path / "recordings" / "stage1.mcap")

    s2 = resrl(cfg, run, "handelbot")
    # HandelBot's Stage 2 gets what Stage 1 left of the budget: base eval + 3 training episodes + 1 eval
    assert s2["stage1_rig_steps"] == 320 and s2["total_rig_steps"] <= cfg.rig.budget_steps
    assert s2["transitions"] == 3 * 160 and len(s2["history"]) == 3
    assert [e["kind"] for e in s2["evals"]] == ["base", "policy"]
    assert s2["history"][-1]["learner/updates"] > 0  # the learner actor trained on streamed transitions
    assert s2["best_eval_f1"] == max(e["f1"] for e in s2["evals"])
    guided = [h["train/guided_steps"] for h in s2["history"]]
    assert 0 < sum(guided) < 3 * 160  # guided noise in about half the steps (p = 0.5)
    assert (run.path / "stage2" / "handelbot" / "residual.npz").is_file()

    out = tmp_path / "eval.json"
    report = evaluate_many([run.path], json_out=out, episodes=1)
    data = json.loads(out.read_text())
    methods = data["songs"][SONG]
    for m in ("sim", "pi_sim_open_loop", "pi_sim_closed_loop", "hybrid", "refined", "handelbot"):
        assert m in methods, m
        assert {"f1", "precision", "recall", "f1_left", "f1_right"} <= set(methods[m])
    assert methods["sim"]["f1"] == pytest.approx(rollout["f1"])
    ratio = methods["handelbot"]["f1"] / methods["pi_sim_open_loop"]["f1"]
    assert data["ratio_handelbot_over_sim"] == pytest.approx(ratio)
    assert (run.path / "eval" / f"raster_{SONG}.png").stat().st_size > 10_000
    assert "HandelBot" in report["table"] and (run.path / "eval" / "table.md").is_file()
    assert np.isfinite(data["ratio_handelbot_over_best_sim"])


def test_quickstart_segment_refines_the_shipped_trajectory(tmp_path):
    from dexray.cluster.piano_quickstart import SHIPPED_TAU, piano_segment

    with np.load(SHIPPED_TAU) as z:
        assert z["fingers"].shape == (160, 30) and float(z["f1"]) > 0.6  # what PPO kept, in simulation
    run = piano_segment(str(tmp_path), iterations=3)
    summary = json.loads((run / "stage1" / "refinement.json").read_text())
    f1 = [h["f1"] for h in summary["history"]]
    assert f1[0] < 0.45  # the gap: open loop on the rig loses most of the simulation's F1
    assert summary["best"]["f1"] > f1[0] + 0.15  # refinement wins much of it back
    assert (run / "plots" / "raster_twinkle.png").stat().st_size > 10_000
    assert "refinement" in (run / "report.md").read_text()
