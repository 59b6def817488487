"""DAgger + BC of the G1 vision student: the learner, the rollout worker's labels and drivers, and a tiny
`train` on the embedded Ray cluster that checkpoints and resumes."""

import sys
from pathlib import Path

import numpy as np
import pytest

from dexray.actors.envs.g1_obs import ACTION_DIM, PROPRIO_DIM
from dexray.actors.student_rollout import STUDENT, TEACHER, StudentBatch, StudentRolloutWorker, mixture_roles
from dexray.cluster.errors import UserError
from dexray.cluster.g1 import TeacherPolicy
from dexray.learners.dagger import AggregateDataset, DAggerBC, DAggerConfig
from dexray.learners.student_nets import StudentNetConfig

TEACHER_FILE = Path("/work/runs_g1/g1/20261215-140011-bc-v2-dart16/teacher.npz")
# a small student so the tests spend their time in the envs, not in the CNN
TINY = {"image_size": 32, "history": "stack", "history_len": 2, "channels": [8, 16], "feature_dim": 16}


def tiny_net(**kw) -> StudentNetConfig:
    return StudentNetConfig(**{**TINY, "hidden": [64], **kw})


def random_teacher(seed: int = 0) -> TeacherPolicy:
    """A teacher of the env's layout with random weights (the real file is used where it exists)."""
    from dexray.actors.envs.g1_obs import OBS_LAYOUT, TEACHER_DIM

    rng = np.random.default_rng(seed)
    sizes = [TEACHER_DIM, 64, ACTION_DIM]
    layers = [
        (rng.standard_normal((a, b)).astype(np.float32) / np.sqrt(a), np.zeros(b, np.float32))
        for a, b in zip(sizes[:-1], sizes[1:])
    ]
    return TeacherPolicy(layers, {"format": "dexray-g1-teacher/1", "obs_layout": OBS_LAYOUT})


def teacher() -> TeacherPolicy:
    return TeacherPolicy.load(TEACHER_FILE) if TEACHER_FILE.is_file() else random_teacher()


def _bands(rgb: np.ndarray) -> np.ndarray:
    from dexray.actors.envs.g1_obs import PRIVILEGED_DIM

    rows = rgb.astype(np.float32).mean(-1) / 255.0 - 0.5  # [T, N, H, W]
    bands = rows.reshape(*rows.shape[:2], 8, -1).mean(-1)  # 8 horizontal bands
    return 4 * np.tile(bands, (1, 1, PRIVILEGED_DIM // 8 + 1))[..., :PRIVILEGED_DIM]


def synthetic_batch(t=16, n=4, size=32, seed=0) -> StudentBatch:
    """Labels a fixed function of proprio; env 0's episode ends at step 7 (a new one starts at 8)."""
    rng = np.random.default_rng(seed)
    proprio = rng.standard_normal((t, n, PROPRIO_DIM)).astype(np.float32)
    w = rng.standard_normal((PROPRIO_DIM, ACTION_DIM)).astype(np.float32) / np.sqrt(PROPRIO_DIM)
    labels = np.tanh(proprio @ w).astype(np.float32)
    done = np.zeros((t, n), bool)
    done[7, 0] = True
    first = np.zeros((t, n), bool)
    first[0], first[8, 0] = True, True
    rgb = rng.integers(0, 256, (t, n, size, size, 3), dtype=np.uint8)
    return StudentBatch(
        rgb=rgb,
        proprio=proprio,
        # a "simulator state" the frame shows: the mean brightness of each image row band
        privileged=_bands(rgb),
        labels=labels,
        actions=labels.copy(),
        rewards=np.zeros((t, n), np.float32),
        terminated=done,
        truncated=np.zeros((t, n), bool),
        first=first,
        student_driven=np.broadcast_to(np.arange(n) >= n // 2, (t, n)).copy(),
    )


# ---------------------------------------------------------------------------------------------
# Learner


@pytest.mark.parametrize("augment", [{}, {"augment_shift_px": 2, "augment_colour": 1.0}])
def test_learner_updates_reduce_the_mse_on_a_fixed_batch_and_its_state_round_trips(augment):
    import torch

    torch.set_num_threads(1)
    learner = DAggerBC(tiny_net(), DAggerConfig(batch_size=16, updates_per_batch=10, **augment), seed=0)
    assert learner.cfg.lr == 2e-4 and learner.cfg.seq_len == 4 and learner.cfg.burn_in == 1  # stack K = 2
    learner.add(synthetic_batch())
    held = learner.dataset.sample(64)
    before = learner.evaluate(held)
    for _ in range(6):
        metrics = learner.update()
    after = learner.evaluate(held)
    # 60 Adam steps at lr 2e-4 on 64 labelled steps: measured 0.49 -> ~0.2
    assert after < 0.6 * before, (before, after)
    assert metrics["updates"] == 60 and metrics["dataset_steps"] == 64
    assert 0.2 < metrics["student_driven_fraction"] < 0.8 and np.isfinite(metrics["loss_student_driven"])
    assert metrics["grad_norm"] >= 0 and np.isfinite(metrics["loss_teacher_driven"])
    other = DAggerBC(tiny_net(), DAggerConfig(), seed=1)
    other.load_state_dict(learner.state_dict())
    assert other.evaluate(held) == pytest.approx(after, rel=1e-6) and other.dataset.size == 64
    weights = learner.get_weights()
    assert all(isinstance(v, np.ndarray) for v in weights.values())


def test_no_gradient_step_is_taken_before_the_aggregate_holds_warmup_steps():
    import torch

    torch.set_num_threads(1)
    learner = DAggerBC(tiny_net(), DAggerConfig(batch_size=16, updates_per_batch=3, warmup_steps=100), seed=0)
    before = {k: v.copy() for k, v in learner.get_weights().items()}
    metrics = learner.update(synthetic_batch())  # 64 env steps < 100: aggregate only
    assert metrics["updates"] == 0 and metrics["dataset_steps"] == 64 and "loss" not in metrics
    assert all(np.array_equal(before[k], v) for k, v in learner.get_weights().items())
    metrics = learner.update(synthetic_batch())  # 128 ≥ 100: training starts
    assert metrics["updates"] == 3 and np.isfinite(metrics["loss"])
    with pytest.raises(UserError, match="warmup_steps"):
        DAggerBC(tiny_net(), DAggerConfig(warmup_steps=-1))


def test_the_auxiliary_head_learns_the_privileged_entries_and_a_student_file_seeds_another(tmp_path):
    import torch

    from dexray.learners.student_nets import aux_index, init_from_student, load_student, save_student

    torch.set_num_threads(1)
    assert len(aux_index("task")) == 77 and len(aux_index("all")) == 89 and len(aux_index("none")) == 0
    with pytest.raises(UserError, match="aux must be one of"):
        tiny_net(aux="objects").validate()
    learner = DAggerBC(tiny_net(aux="task"), DAggerConfig(batch_size=16, updates_per_batch=10), seed=0)
    learner.add(synthetic_batch())
    held = learner.dataset.sample(64)

    rgb, proprio = torch.as_tensor(held["rgb"]), torch.as_tensor(held["proprio"])

    def aux_mse() -> float:
        with torch.no_grad():
            _, aux = learner.policy.forward_with_aux(rgb, proprio)
            target = torch.as_tensor(held["privileged"])[..., learner.policy.aux_index]
            return float(((aux - target) ** 2).mean())

    before = aux_mse()
    for _ in range(6):
        metrics = learner.update()
    # the bands are a linear function of the frame: 60 Adam steps at lr 2e-4 measured 0.37 -> ~0.1
    assert aux_mse() < 0.6 * before and np.isfinite(metrics["aux_loss"])
    assert metrics["aux_pick_position_rmse_m"] > 0
    # the action head is the same function whether or not the auxiliary one runs
    with torch.no_grad():
        a1, _ = learner.policy(rgb, proprio)
        a2, _ = learner.policy.forward_with_aux(rgb, proprio)
    assert torch.equal(a1, a2)
    path = save_student(tmp_path / "aux.npz", learner.policy, {"command": "test"})
    assert load_student(path).aux_head is not None
    # a plain student started from it: same actions, no auxiliary head
    plain = DAggerBC(tiny_net(), DAggerConfig(), seed=3).policy
    init_from_student(plain, path)
    with torch.no_grad():
        a3, _ = plain(rgb, proprio)
    assert torch.allclose(a1, a3) and plain.aux_head is None
    with pytest.raises(UserError, match="not this student's"):
        init_from_student(DAggerBC(tiny_net(history_len=3), DAggerConfig(), seed=0).policy, path)


def test_windows_never_cross_an_episode_end_and_the_aggregate_is_fifo_bounded():
    data = AggregateDataset(capacity_steps=48, seq_len=4, seed=0)
    b = synthetic_batch(t=16, n=4)
    data.add(b.rgb, b.proprio, b.labels, b.terminated, b.first, b.student_driven, b.privileged)
    assert data.size == 48 and data.count == 3  # 3 of the 4 segments fit: the oldest went first
    # segment 0 is env 1 now (env 0 was dropped); refill so env 0's segment is in again
    data.add(b.rgb[:, :1], b.proprio[:, :1], b.labels[:, :1], b.terminated[:, :1], b.first[:, :1],
             b.student_driven[:, :1], b.privileged[:, :1])  # fmt: skip
    assert data.size == 48
    newest = (data.next - 1) % data.count
    # env 0 ends its episode at step 7: starts 5, 6, 7 would put that end inside the window
    assert data.valid[newest].tolist() == [True] * 5 + [False] * 3 + [True] * 5
    w = data.sample(256)
    assert w["rgb"].shape == (256, 4, 32, 32, 3) and w["labels"].shape == (256, 4, ACTION_DIM)
    assert not w["done"][:, :-1].any()  # an episode may only end at a window's last step
    # a window that starts an episode has no history to miss
    assert w["starts_episode"].any() and not w["starts_episode"].all()
    restored = AggregateDataset(capacity_steps=32, seq_len=4)
    restored.load_state_dict(data.state_dict())  # a smaller capacity keeps the newest segments
    assert restored.size == 32 and np.array_equal(restored.arrays["labels"][1], data.arrays["labels"][newest])


# ---------------------------------------------------------------------------------------------
# Rollout worker


def test_mixture_roles_split_alpha_over_workers_then_envs():
    assert mixture_roles(0.5, 2, 2) == [[TEACHER, TEACHER], [STUDENT, STUDENT]]
    assert mixture_roles(0.5, 1, 4) == [[TEACHER, TEACHER, STUDENT, STUDENT]]
    assert mixture_roles(1.0, 2, 1) == [[TEACHER], [TEACHER]]
    assert mixture_roles(0.25, 2, 2) == [[TEACHER, STUDENT], [STUDENT, STUDENT]]
    with pytest.raises(UserError, match="rounds to a single driver"):
        mixture_roles(0.5, 1, 1)
    with pytest.raises(UserError, match=r"alpha must be in \[0, 1\]"):
        mixture_roles(1.5, 2, 2)


def _vision():
    from dexray.cluster.g1_student import vision_config

    return vision_config("full", 32)


ENV = {"max_cycles": 1, "max_seconds": 30.0}


def test_worker_shapes_and_labels_are_the_teachers_action_on_the_same_observation():
    from dexray.actors.envs.g1_vision import G1VisionEnv, teacher_obs

    pol, steps = teacher(), 6
    worker = StudentRolloutWorker([TEACHER, STUDENT], pol, tiny_net(), _vision(), ENV, seed=3)
    b = worker.sample(steps)
    assert b.rgb.shape == (steps, 2, 32, 32, 3) and b.rgb.dtype == np.uint8
    assert b.proprio.shape == (steps, 2, PROPRIO_DIM) and b.labels.shape == (steps, 2, ACTION_DIM)
    assert b.actions.shape == b.labels.shape and b.first[0].all() and not b.first[1:].any()
    assert b.student_driven.tolist() == [[False, True]] * steps and b.policy_version == -1
    # replay env 0 in an independent env with the same seed: same observations, and every label is
    # TeacherPolicy.act on that observation; the teacher drove env 0, so its actions are the labels
    replay = G1VisionEnv(vision=_vision(), **ENV)
    obs, _ = replay.reset(seed=3)
    for t in range(steps):
        np.testing.assert_array_equal(b.rgb[t, 0], obs["rgb"])
        np.testing.assert_allclose(b.proprio[t, 0], obs["proprio"], atol=1e-6)
        np.testing.assert_allclose(b.privileged[t, 0], obs["privileged"], atol=1e-6)
        np.testing.assert_allclose(b.labels[t, 0], pol.act(teacher_obs(obs)), atol=1e-5)
        obs, *_ = replay.step(b.actions[t, 0])
    np.testing.assert_array_equal(b.actions[:, 0], b.labels[:, 0])
    # the student drove env 1: its actions are the student's, not the labels
    assert np.abs(b.actions[:, 1] - b.labels[:, 1]).max() > 0.05
    replay.close()
    worker.close()


def test_alpha_half_on_two_workers_gives_one_teacher_and_one_student_driven_stream():
    import torch

    from dexray.learners.student_nets import StudentPolicy

    pol, net = teacher(), tiny_net()
    student = StudentPolicy(net)
    weights = {k: v.detach().numpy() for k, v in student.state_dict().items()}
    roles = mixture_roles(0.5, 2, 1)
    workers = [
        StudentRolloutWorker(r, pol, net, _vision(), ENV, seed=0, worker_index=i) for i, r in enumerate(roles)
    ]
    for w in workers:
        w.set_weights(weights, 7)
    starts = [w._stacked() for w in workers]
    batches = [w.sample(3) for w in workers]
    assert [b.student_driven[:, 0].tolist() for b in batches] == [[False] * 3, [True] * 3]
    assert [b.policy_version for b in batches] == [7, 7]
    np.testing.assert_array_equal(batches[0].actions, batches[0].labels)
    # the student-driven worker's first action is the student's step on its first observation
    with torch.no_grad():
        a, _ = student.step(starts[1]["rgb"], starts[1]["proprio"], student.initial_state(1))
    np.testing.assert_allclose(batches[1].actions[0], np.clip(a.numpy(), -1, 1), atol=1e-5)
    for w in workers:
        w.close()


# ---------------------------------------------------------------------------------------------
# Evaluation, the train command


def test_evaluate_student_runs_deterministic_episodes_in_the_vision_env():
    from dexray.cluster.g1_student import evaluate_student, vision_config
    from dexray.learners.student_nets import StudentPolicy

    student = StudentPolicy(tiny_net())
    kw = {"episodes": 2, "max_cycles": 1, "vision": vision_config("rig", 32), "max_seconds": 0.5}
    first, again = evaluate_student(student, **kw), evaluate_student(student, **kw)
    assert first["episodes"] == 2 and first == again  # same seeds, deterministic student: same episodes
    assert first["cycles"] == 0 and first["consecutive_cycles_max"] == 0  # 5 steps complete no cycle


def dexray_cli(args: list[str], capsys, monkeypatch) -> tuple[int, list[str]]:
    """Run `dexray ARGS` through the CLI's own entry point in this process (no interpreter start):
    (exit status, stderr lines other than Ray's log lines)."""
    from dexray.cluster import cli

    monkeypatch.setattr(sys, "argv", ["dexray", *args])
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return exit_info.value.code, [line for line in err.strip().splitlines() if not line.startswith("[")]


def test_eval_refuses_a_file_that_is_not_a_student_in_one_line(tmp_path, capsys, monkeypatch):
    random_teacher().save(tmp_path / "teacher.npz")
    code, lines = dexray_cli(
        ["g1", "student", "eval", "--policy", str(tmp_path / "teacher.npz")], capsys, monkeypatch
    )
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: ") and "student" in lines[0], lines


@pytest.mark.slow  # ~40 s: two cluster-side worker starts (train, resume) dominate
def test_a_tiny_train_on_the_local_cluster_checkpoints_and_resumes(tmp_path):
    from dexray.cluster.g1_student import StudentTrainConfig, train_student
    from dexray.cluster.metrics import read_metrics_csv
    from dexray.cluster.rundir import load_latest_checkpoint
    from dexray.learners.student_nets import load_student

    path = TEACHER_FILE if TEACHER_FILE.is_file() else random_teacher().save(tmp_path / "teacher.npz")
    cfg = StudentTrainConfig(
        name="tiny",
        teacher=str(path),
        num_workers=1,
        envs_per_worker=2,  # α = 0.5: one teacher-driven and one student-driven env
        steps_per_collection=8,
        total_env_steps=48,
        checkpoint_every=2,
        student=tiny_net(aux="task"),  # the privileged targets travel from the workers to the loss
    )
    cfg.env.max_cycles, cfg.env.max_seconds = 1, 2.0
    run, student_path, _ = train_student(cfg, run_root=str(tmp_path))
    cols = read_metrics_csv(run.metrics_csv)
    assert cols["step"].tolist() == [16, 32, 48]
    assert (cols["train/student_driven_steps"] == 0.5).all()
    assert np.isfinite(cols["train/loss"]).all() and np.isfinite(cols["episode/student_cycle_success"][-1])
    assert np.isfinite(cols["train/aux_loss"]).all() and (cols["train/aux_pick_position_rmse_m"] > 0).all()
    assert (
        cols["train/policy_lag_updates"][1:] == cfg.dagger.updates_per_batch
    ).all()  # one collection behind
    assert (run.plots_dir / "learning_curves.png").is_file() and "α = 0.5" in run.report_path.read_text()
    step, state = load_latest_checkpoint(run, weights_only=False)
    assert step == 48 and state["learner"]["dataset"]["added"] == 48
    student = load_student(student_path, image_size=32)
    assert student.meta["env_steps"] == 48 and student.meta["alpha"] == 0.5
    cfg.total_env_steps = 80
    run2, student_path2, _ = train_student(cfg, run_root=str(tmp_path), resume=str(run.path))
    assert run2.path == run.path and read_metrics_csv(run.metrics_csv)["step"].tolist() == [
        16,
        32,
        48,
        64,
        80,
    ]
    _, state = load_latest_checkpoint(run, weights_only=False)
    assert state["learner"]["dataset"]["added"] == 80 and state["progress"]["collections"] == 5
    assert load_student(student_path2).meta["env_steps"] == 80


def test_a_teacher_file_of_another_layout_is_one_line_and_a_nonzero_exit(tmp_path, capsys, monkeypatch):
    pol = random_teacher()
    bad = TeacherPolicy(pol.layers, {**pol.meta, "obs_layout": "dexray-g1-placepick-obs-v0"})
    bad.save(tmp_path / "old.npz")
    args = ["g1", "student", "train", "--teacher", str(tmp_path / "old.npz"), "--run-root", str(tmp_path)]
    code, lines = dexray_cli(args, capsys, monkeypatch)
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), lines
    assert "observation layout 'dexray-g1-placepick-obs-v0'" in lines[0]
    assert not (tmp_path / "g1-student").exists()  # refused before a run directory or the cluster exists


def test_an_init_student_of_another_network_is_one_line_before_a_run_directory(tmp_path, capsys, monkeypatch):
    import torch

    from dexray.learners.student_nets import StudentPolicy, save_student

    teacher_path = random_teacher().save(tmp_path / "teacher.npz")
    other = save_student(tmp_path / "small.npz", StudentPolicy(tiny_net()), {"command": "test"})
    torch.set_num_threads(1)
    args = ["g1", "student", "train", "--teacher", str(teacher_path), "--init-student", str(other)]
    code, lines = dexray_cli([*args, "--run-root", str(tmp_path)], capsys, monkeypatch)
    assert code == 2 and len(lines) == 1 and "not this student's" in lines[0], lines
    assert not (tmp_path / "g1-student").exists()
