"""dexray/G1PlacePick-v0: layouts, delta/absolute command accumulation, the stage machine, rewards,
failures and episode metrics."""

import math

import gymnasium as gym
import numpy as np
import pytest

import dexray.actors.envs  # noqa: F401  (registers the env)
from dexray.actors.envs import g1_obs as L
from dexray.actors.envs.g1_placepick import FAILURES, G1PlacePickEnv
from dexray.actors.envs.g1_reward import RewardConfig, StageMeasure, shaped
from dexray.actors.envs.g1_task import GRASP, PLACE, PREPLACE, TURN, WALK, TaskState
from dexray.actors.wbc.command import UPPER_SLICE, bounds
from dexray.assets.g1.layout import HAND_JOINT_NAMES, UPPER_BODY_JOINT_NAMES
from dexray.cluster.errors import UserError


@pytest.fixture(scope="module")
def env():
    e = G1PlacePickEnv()
    yield e
    e.close()


def test_layouts_are_the_documented_sizes_and_cover_the_vector():
    assert (L.PROPRIO_DIM, L.PRIVILEGED_DIM, L.TEACHER_DIM, L.ACTION_DIM) == (154, 89, 243, 31)
    sl = L.teacher_slices()
    covered = np.zeros(L.TEACHER_DIM, dtype=int)
    for s in sl.values():
        covered[s] += 1
    assert (covered == 1).all()
    assert sl["stage"] == slice(154 + 3 + 8, 154 + 3 + 8 + 5)
    # every action entry drives the command entry of the joint it is named after
    for name, idx in zip(L.ACTION_NAMES[3:], L.ACTION_COMMAND_INDEX[3:]):
        joint = name.removeprefix("d_")
        if idx < UPPER_SLICE.stop:
            assert UPPER_BODY_JOINT_NAMES[idx - UPPER_SLICE.start] == joint
        else:
            assert HAND_JOINT_NAMES[idx - UPPER_SLICE.stop] == joint
    assert list(L.ACTION_COMMAND_INDEX[:3]) == [0, 1, 2] and 3 not in L.ACTION_COMMAND_INDEX  # height held


def test_registered_and_spaces(env):
    made = gym.make("dexray/G1PlacePick-v0")
    assert made.observation_space.shape == (243,) and made.action_space.shape == (31,)
    made.close()
    obs, info = env.reset(seed=0)
    assert obs.shape == (243,) and obs.dtype == np.float32 and info == {}
    assert np.all(np.abs(obs) <= L.OBS_CLIP)


def test_dict_mode_keeps_privileged_state_apart_and_matches_the_flat_vector(env):
    flat, _ = env.reset(seed=3)
    split = G1PlacePickEnv(obs_mode="dict")
    d, _ = split.reset(seed=3)
    assert set(d) == {"proprio", "privileged"}
    assert d["proprio"].shape == (154,) and d["privileged"].shape == (89,)
    np.testing.assert_allclose(np.concatenate([d["proprio"], d["privileged"]]), flat, atol=1e-6)
    split.close()


def test_fresh_start_puts_three_objects_on_the_spots_and_starts_walking(env):
    env.reset(seed=5)
    lo, hi = env.cfg.table_height_range
    assert all(lo <= h <= hi for h in env.layout.heights)
    t = env.task
    assert t.stage == WALK and t.bootstrap and t.held == -1
    assert sorted(t.occupant[t.occupant >= 0].tolist()) == [0, 1, 2] and (t.occupant[0] >= 0).all()
    for table in range(2):
        for spot in range(2):
            k = t.occupant[table, spot]
            if k >= 0:  # resting upright on its spot after settling
                want = env.layout.spot_world(table, spot, env.slot_base[k])
                assert np.linalg.norm(env.object_pos(k) - want) < 0.01
    obs = env.observe()
    assert obs[L.teacher_slices()["stage"]].tolist() == [1, 0, 0, 0, 0]


def test_delta_actions_accumulate_into_the_command_and_are_clipped(env):
    env.reset(seed=0)
    before = env.command.copy()
    a = np.zeros(31, np.float32)
    a[0] = 1.0  # Δvx
    a[3 + 10] = -1.0  # Δq of the right elbow (arm index 10 = right arm joint 3)
    for _ in range(3):
        env.step(a)
    assert env.command[0] == pytest.approx(before[0] + 3 * L.ACTION_SCALE[0])
    elbow = L.ACTION_COMMAND_INDEX[13]
    assert UPPER_BODY_JOINT_NAMES[elbow - UPPER_SLICE.start] == "right_elbow_joint"
    assert env.command[elbow] == pytest.approx(before[elbow] - 3 * L.ACTION_SCALE[13])
    untouched = np.setdiff1d(np.arange(35), L.ACTION_COMMAND_INDEX[[0, 13]])
    np.testing.assert_allclose(env.command[untouched], before[untouched])
    for _ in range(20):
        env.step(a)
    lo, hi = bounds()
    assert env.command[0] == pytest.approx(hi[0])  # vx saturates at its bound
    assert np.all(env.command >= lo - 1e-12) and np.all(env.command <= hi + 1e-12)


def test_absolute_actions_set_the_command():
    env = G1PlacePickEnv(action_mode="absolute")
    env.reset(seed=0)
    a = np.linspace(-1, 1, 31).astype(np.float32)
    env.step(a)
    lo, hi = bounds()
    idx = L.ACTION_COMMAND_INDEX
    np.testing.assert_allclose(env.command[idx], lo[idx] + (a + 1) / 2 * (hi[idx] - lo[idx]), rtol=1e-6)
    env.close()


def test_the_stage_machine_loops_for_ever_with_three_objects():
    t = TaskState(occupant=np.array([[1, 0], [2, -1]]))
    t.after_walk()
    assert t.stage == GRASP  # a bootstrap visit only picks
    t.after_grasp()
    assert (t.stage, t.held, t.occupant[0].tolist()) == (TURN, 0, [1, -1])
    assert t.after_turn() is False  # the bootstrap is not a counted cycle
    for _ in range(6):
        table = t.table
        assert t.stage == WALK and t.held >= 0
        free = np.flatnonzero(t.occupant[table] < 0)
        assert free.tolist() == [t.place_spot] and t.occupant[table, t.grasp_spot] >= 0
        held = t.held
        t.after_walk()
        assert t.stage == PREPLACE
        t._enter(PLACE)
        t.after_place()
        assert t.occupant[table, t.place_spot] == held and t.held == -1 and t.stage == GRASP
        nxt = t.grasp_object()
        t.after_grasp()
        assert t.held == nxt != held
        assert t.after_turn() is True and t.table == 1 - table
    np.testing.assert_array_equal(TaskState.from_vector(t.to_vector()).to_vector(), t.to_vector())


def _measure(**kw):
    base = dict(
        pelvis_xy=np.zeros(2),
        yaw=0.0,
        stand_xy=np.zeros(2),
        stand_yaw=0.0,
        target_xy=np.array([0.36, 0.0]),
        held_pos=None,
        preplace=None,
        place_target=None,
        hand_force_held=0.0,
        grasp_obj=None,
        palm=np.zeros(3),
        grasp_force=0.0,
        lift=0.0,
        turn_yaw=math.pi,
        holding=True,
    )
    base.update(kw)
    return StageMeasure(**base)


def test_stage_rewards_rise_towards_each_stage_goal():
    cfg = RewardConfig()
    at = shaped(WALK, _measure(), cfg)
    away = shaped(WALK, _measure(pelvis_xy=np.array([-0.5, 0.3])), cfg)
    assert at == pytest.approx(1.0) and away < 0.5 * at
    target = np.array([1.0, 0.0, 0.8])
    near = shaped(PLACE, _measure(held_pos=target + [0, 0, 0.01], place_target=target), cfg)
    far = shaped(PLACE, _measure(held_pos=target + [0, 0, 0.2], place_target=target), cfg)
    gripping = shaped(PLACE, _measure(held_pos=target, place_target=target, hand_force_held=40.0), cfg)
    gripping_far = shaped(
        PLACE, _measure(held_pos=target + [0, 0, 0.2], place_target=target, hand_force_held=40), cfg
    )
    released = shaped(PLACE, _measure(held_pos=target, place_target=target), cfg)
    assert released > near > far and gripping < released - 0.45  # finger force costs only on the target
    assert gripping_far == pytest.approx(far)
    obj = np.array([0.3, -0.2, 0.8])
    reach = shaped(GRASP, _measure(grasp_obj=obj, palm=obj, grasp_force=20, lift=1.0), cfg)
    idle = shaped(GRASP, _measure(grasp_obj=obj, palm=obj + 0.3), cfg)
    assert reach > 0.95 and idle < 0.4
    assert shaped(TURN, _measure(yaw=math.pi), cfg) == pytest.approx(1.0)
    assert shaped(TURN, _measure(yaw=0.0), cfg) < 0.05 and shaped(TURN, _measure(holding=False), cfg) == 0.0


def test_a_dropped_object_ends_the_episode_with_its_metrics(env):
    env.reset(seed=1)
    k = env.task.occupant[0, 0]
    env._put_object(env.slots[k], (1.3, 0.0, 0.05), 0.0)  # knocked to the floor
    _, reward, term, trunc, info = env.step(np.zeros(31, np.float32))
    assert term and not trunc
    m = info["metrics"]
    assert (
        FAILURES[int(m["failure"]) - 1] == "dropped" and m["failed"] == 1.0 and m["bootstrap_failed"] == 1.0
    )
    assert m["cycles"] == 0 and math.isnan(m["cycle_success"])  # no counted cycle was attempted
    assert reward < -RewardConfig().failure_penalty + 1.5


def test_a_stage_that_runs_too_long_times_out():
    env = G1PlacePickEnv(thresholds={"stage_seconds": (0.5, 6.0, 8.0, 14.0, 9.0)})
    env.reset(seed=2)
    steps = 0
    for _ in range(6):
        _, _, term, trunc, info = env.step(np.zeros(31, np.float32))
        steps += 1
        if term:
            break
    assert term and steps == 6 and FAILURES[int(info["metrics"]["failure"]) - 1] == "timeout"
    env.close()


def test_bad_options_are_user_errors():
    with pytest.raises(UserError, match="unknown dexray/G1PlacePick-v0 option"):
        G1PlacePickEnv(nope=1)
    with pytest.raises(UserError, match="action_mode"):
        G1PlacePickEnv(action_mode="torque")
    with pytest.raises(UserError, match="circulates 3 objects"):
        G1PlacePickEnv(objects=("cylinder", "can"))


def test_the_loop_can_circulate_three_cylinders():
    """objects=("cylinder", "cylinder#2", "cylinder#3"): the generalisation study's cylinder-only loop.
    The three slots are distinct cylinder bodies, the default scene's objects are all still there, and the
    scripted demonstrator completes a cycle with them."""
    from dexray.actors.envs.g1_demo import ScriptedDemonstrator
    from dexray.assets.g1.objects import OBJECT_NAMES

    names = ("cylinder", "cylinder#2", "cylinder#3")
    e = G1PlacePickEnv(objects=names, max_cycles=1, max_seconds=40.0)
    e.reset(seed=10001)
    assert sorted(e.slots) == sorted(names) and len(set(e.slot_bodies)) == 3
    assert set(e.scene.object_bodies) == set(OBJECT_NAMES) | set(names)
    demo = ScriptedDemonstrator()
    demo.reset(e)
    while True:
        _, _, term, trunc, info = e.step(demo(e))
        if term or trunc:
            break
    assert info["metrics"]["cycles"] == 1, info["metrics"]
    e.close()
