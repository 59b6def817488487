"""Behaviour cloning for the G1 teacher: the demonstrator's labels are policy-space actions that replay
its WBC commands, BC data files check their layout, the BC fit lowers its loss, the PPO init and the
decaying BC term behave as documented."""

import numpy as np
import pytest
import torch

from dexray.actors.envs import g1_obs as L
from dexray.actors.envs.g1_bcdata import BCData, record_bc_data
from dexray.actors.envs.g1_demo import ScriptedDemonstrator
from dexray.actors.envs.g1_placepick import G1PlacePickEnv
from dexray.cluster.errors import UserError
from dexray.cluster.g1_bc import INIT_FORMAT, BCAuxLoss, BCConfig, fit_bc, load_bc_init
from dexray.learners.networks import GaussianActorCritic

IDX = L.ACTION_COMMAND_INDEX


def test_demonstrator_labels_reproduce_its_commands_and_replay_exactly():
    env = G1PlacePickEnv()
    env.reset(seed=4)
    demo = ScriptedDemonstrator()
    demo.reset(env)
    lo, hi = env._lo[IDX], env._hi[IDX]
    actions, commands, free_share = [], [], []
    for _ in range(40):
        before = env.command[IDX].copy()
        target = demo.command_target(env)
        a = demo.to_action(env, target)
        want = np.clip(target[IDX], lo, hi)
        env.step(a)
        after = env.command[IDX]
        free = np.abs(want - before) <= L.ACTION_SCALE * (1 - 1e-6)
        # an unsaturated entry lands on the demonstrator's target; a saturated one moves a full step to it
        np.testing.assert_allclose(after[free], want[free], atol=1e-9)
        full_step = before + L.ACTION_SCALE * np.sign(want - before)
        np.testing.assert_allclose(after[~free], np.clip(full_step, lo, hi)[~free], atol=1e-9)
        actions.append(a)
        commands.append(after.copy())
        free_share.append(free.mean())
    assert np.mean(free_share) > 0.5  # most entries reach their target within the step
    replay = G1PlacePickEnv()
    replay.reset(seed=4)
    for a, c in zip(actions, commands):
        replay.step(a)
        np.testing.assert_allclose(replay.command[IDX], c, atol=1e-9)  # the labels alone replay it


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    data, stats = record_bc_data(2, seed=1, env_kwargs={"max_seconds": 3.0}, noise=0.2)
    return data, stats, data.save(tmp_path_factory.mktemp("bc") / "bc.npz")


def test_bc_data_has_the_teacher_layout_and_refuses_another(small, tmp_path):
    data, stats, path = small
    assert stats["episodes"] == 2 and len(data) == stats["steps"] == 60  # 2 × 3 s at 10 Hz
    loaded = BCData.load(path)
    assert loaded.arrays["obs"].shape == (60, L.TEACHER_DIM) and loaded.arrays["action"].shape == (60, 31)
    assert loaded.meta["obs_layout"] == L.OBS_LAYOUT and loaded.meta["noise"] == 0.2
    assert np.abs(loaded.arrays["action"]).max() <= 1.0
    np.testing.assert_array_equal(loaded.arrays["obs"], data.arrays["obs"])
    other = BCData(data.arrays, {**data.meta, "obs_layout": "dexray-g1-placepick-obs-v0"})
    with pytest.raises(UserError, match="observation layout 'dexray-g1-placepick-obs-v0'"):
        BCData.load(other.save(tmp_path / "old.npz"))
    with pytest.raises(UserError, match="not found"):
        BCData.load(tmp_path / "nope.npz")
    both = BCData.concat([data, data])
    assert len(both) == 120 and len(np.unique(both.arrays["episode"])) == 4


def test_monte_carlo_returns_restart_at_every_episode(small):
    data = small[0]
    ret, r, ep = data.returns(0.9), data.arrays["reward"], data.arrays["episode"]
    last = np.flatnonzero(np.r_[ep[1:] != ep[:-1], True])
    np.testing.assert_allclose(ret[last], r[last], rtol=1e-6)
    inner = np.setdiff1d(np.arange(len(r)), last)
    np.testing.assert_allclose(ret[inner], r[inner] + 0.9 * ret[inner + 1], rtol=1e-5, atol=1e-6)


def test_bc_fit_lowers_action_and_value_loss(small):
    data = small[0]
    torch.manual_seed(0)
    net = GaussianActorCritic(L.TEACHER_DIM, L.ACTION_DIM, [64, 64], 0.5)
    cfg = BCConfig(epochs=60, batch_size=16, lr=3e-3, lr_final=3e-4)
    idx = np.arange(len(data))
    obs, act, ret = data.arrays["obs"], data.arrays["action"], data.returns(0.998)
    with torch.no_grad():
        o = torch.from_numpy(obs)
        a0 = float((net.actor(o) - torch.from_numpy(act)).pow(2).mean())
        v0 = float((net.value(o) - torch.from_numpy(ret)).pow(2).mean())
    last = fit_bc(net, obs, act, ret, cfg, idx, idx[:0])[-1]
    # 60 samples, a 64-64 MLP: fitted to under a fifth of the untrained network's error
    assert last["bc/train_action_mse"] < 0.2 * a0 and last["bc/train_value_mse"] < 0.2 * v0


def test_bc_init_checks_layout_and_network_and_the_bc_term_decays(small, tmp_path):
    net = GaussianActorCritic(L.TEACHER_DIM, L.ACTION_DIM, [32], 0.5)
    init = {
        "format": INIT_FORMAT,
        "obs_layout": L.OBS_LAYOUT,
        "obs_dim": L.TEACHER_DIM,
        "hidden": [32],
        "actor": net.actor.state_dict(),
        "critic": net.critic.state_dict(),
        "dataset": [str(small[2])],
    }
    torch.save(init, tmp_path / "bc.pt")
    assert load_bc_init(tmp_path, [32])["dataset"] == [str(small[2])]
    with pytest.raises(UserError, match="hidden layers"):
        load_bc_init(tmp_path / "bc.pt", [512, 256, 128])
    torch.save({**init, "obs_layout": "dexray-g1-placepick-obs-v0"}, tmp_path / "old.pt")
    with pytest.raises(UserError, match="observation layout"):
        load_bc_init(tmp_path / "old.pt", [32])
    aux = BCAuxLoss(str(small[2]), coef=2.0, decay=4, batch=8)
    assert [aux.weight(k) for k in range(5)] == [2.0, 1.5, 1.0, 0.5, 0.0] and aux.at(4) is None
    value = aux.at(0)(net)
    assert value.ndim == 0 and value.item() > 0 and value.requires_grad  # it trains the actor


@pytest.mark.slow
def test_bc_run_initialises_the_ppo_teacher(small, tmp_path):
    """`bc` writes bc.pt and a teacher file; `train --init-bc` with no env-step budget yields that actor."""
    from dexray.cluster.g1 import G1EnvConfig, TeacherPolicy, TeacherTrainConfig, train_teacher
    from dexray.cluster.g1_bc import train_bc

    bc_run, init, _ = train_bc(BCConfig(data=[str(small[2])], hidden=[32], epochs=2), run_root=str(tmp_path))
    assert (bc_run.plots_dir / "bc_curves.png").is_file() and bc_run.report_path.is_file()
    cfg = TeacherTrainConfig(
        env=G1EnvConfig(max_cycles=1, max_seconds=2.0),
        num_workers=1,
        envs_per_worker=1,
        total_env_steps=0,
        eval_episodes=0,
        init_bc=str(init),
    )
    cfg.ppo.hidden = [32]
    _, path, _ = train_teacher(cfg, run_root=str(tmp_path))
    obs = small[0].arrays["obs"][:8]
    np.testing.assert_allclose(
        TeacherPolicy.load(path).act(obs), TeacherPolicy.load(bc_run.path / "teacher.npz").act(obs), atol=1e-6
    )
