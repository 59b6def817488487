"""The scripted demonstrator's measured failure modes stay fixed (diagnosis: 40 clean episodes × 3 cycles,
seed 10000, in the report of the change): a low grasp whose palm pose is out of reach no longer stalls, a
tall object that pivoted in the grip is stood up before release instead of toppling, and over seeded
episodes the clean demonstrator completes nearly all its cycles."""

import numpy as np
import pytest

from dexray.actors.envs.g1_demo import ScriptedDemonstrator, _lowest_point, _tipping_angle
from dexray.actors.envs.g1_placepick import G1PlacePickEnv
from dexray.actors.envs.g1_task import TURN


def _run(seed: int, max_cycles: int, until=None, seconds: float = 120.0):
    env = G1PlacePickEnv(max_cycles=max_cycles, max_seconds=seconds)
    env.reset(seed=seed)
    demo = ScriptedDemonstrator()
    demo.reset(env)
    while True:
        _, _, term, trunc, info = env.step(demo(env))
        if until is not None and until(env):
            return env, None
        if term or trunc:
            return env, info["metrics"]


def test_a_low_box_is_grasped_although_the_level_palm_pose_is_out_of_reach():
    """Seed 10035: box on a 0.684 m table. The orientation-weighted IK left 3.3 cm of position error, the
    palm never came within `max_lag` of its goal and the bootstrap pick timed out after 14 s."""
    env, metrics = _run(10035, 1, until=lambda e: e.task.stage == TURN, seconds=14.0)
    assert metrics is None and env.task.stage == TURN, metrics
    assert env.elapsed < 10.0  # walk + approach + close + lift take ~7 s


def test_a_tilted_tall_prism_is_placed_standing():
    """Seed 10014: the tall prism pivots ~12° in the grip while turning and toppled when released."""
    env, metrics = _run(10014, 1, seconds=40.0)
    assert metrics["cycles"] == 1, metrics
    prism = env.slots.index("tall_prism")
    assert prism in env.task.occupant[1]  # placed on table b
    assert env.data.xmat[env.slot_bodies[prism]].reshape(3, 3)[2, 2] > np.cos(0.1)  # standing


def test_a_pinched_box_is_set_down_within_its_tipping_angle():
    """Seed 10009: the box swung ~28° in its fingertip pinch; stood up by a 28° wrist pitch, it turned back
    square to the palm on the tray, past its 31° tipping angle, and lay on its side (place timed out)."""
    env, metrics = _run(10009, 1, seconds=30.0)
    assert metrics["cycles"] == 1, metrics
    box = env.slots.index("box")
    assert box in env.task.occupant[1]  # placed on table b
    assert env.data.xmat[env.slot_bodies[box]].reshape(3, 3)[2, 2] > np.cos(0.1)  # standing


def test_only_pinched_objects_get_the_tipping_angle_bounds():
    demo = ScriptedDemonstrator()
    tip = _tipping_angle("box")
    assert abs(tip - np.arctan2(0.03, 0.05)) < 1e-9
    assert demo._tilt_limits("box") == (0.5 * tip, 0.75 * tip)
    for name in ("tall_prism", "cylinder", "bottle", "spray_can", "hex_prism"):
        assert demo._tilt_limits(name) == (demo.max_tilt_fix, demo.tilt_gate), name


def test_the_lowest_point_of_a_standing_object_is_the_table_top():
    env = G1PlacePickEnv()
    env.reset(seed=0, options={"objects": ("box", "tall_prism", "hex_prism")})
    for k in range(3):
        surface = env.object_pos(k)[2] - env.slot_base[k]
        assert abs(_lowest_point(env, k) - surface) < 1e-3


@pytest.mark.slow
def test_the_clean_demonstrator_completes_its_cycles():
    """20 fresh-start episodes × 3 cycles (seeds 10000–10019, ~4 min on one loaded core). Measured: 47/54
    cycles (0.870) before the change, 53/58 (0.914) after; the bound sits between them, one failed cycle
    below the measured value."""
    done = attempted = 0
    for seed in range(10000, 10020):
        _, m = _run(seed, 3)
        done, attempted = done + m["cycles"], attempted + m["cycles_attempted"]
    assert attempted >= 50 and done / attempted >= 0.89, (done, attempted)
