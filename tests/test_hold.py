"""The hold test lifts the cup after a grasp: a good grasp carries it, one with a finger off does not."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ms_rcgrasp  # noqa: F401
from ms_rcgrasp.hold import HoldTest, close_expert_grasp, grasp_placement, grasp_window, lift_and_check


def _make():
    return gym.make("RCGrasp-CloseHand-v1", obs_mode="state", control_mode="pd_joint_vel", render_backend="cpu")


@pytest.fixture(scope="module")
def env():
    env = _make()
    yield env
    env.close()


@pytest.mark.parametrize("seed", [0, 1])
def test_a_scripted_good_grasp_holds(env, seed):
    info = close_expert_grasp(env, seed)
    assert bool(info["success"][0])
    result = lift_and_check(env)
    assert result["held"] and result["rise"] >= 0.04 and result["slip"] < 0.01


def test_a_grasp_with_one_finger_off_does_not_hold():
    env = _make()  # its own: the limp finger outlives resets
    try:
        info = close_expert_grasp(env, seed=0)
        assert bool(info["success"][0])
        finger = env.unwrapped.agent.robot.active_joints_map["right_finger_joint"]
        finger.set_drive_properties(0.0, 0.0)  # the right finger goes limp: only the left one presses
        result = lift_and_check(env)
        assert not result["held"] and result["rise"] < 0.04
    finally:
        env.close()


def test_fingertips_on_the_handle_pass_the_success_test_but_drop_the_cup(env):
    """Why the hold rate is reported beside success: closed 2 cm short of the grasp point along
    the approach, the env counts a grasp (within its 2.4 cm), and the lift leaves the cup behind."""
    info = close_expert_grasp(env, seed=0, offset=(0.0, 0.0, -0.02))
    assert bool(info["success"][0])
    result = lift_and_check(env)
    assert not result["held"]
    assert -22 < result["depth_mm"] < -17, "the placement reads the 2 cm short of the point"
    assert abs(result["closing_mm"]) < 2 and abs(result["normal_mm"]) < 2


def test_the_placements_roll_is_the_envs_roll_error(env):
    """The hold test reads the hand's closing axis as the tasks' conditions do, on hands rolled by
    random joint motions."""
    base = env.unwrapped
    env.reset(seed=2)
    rolls = []
    for _ in range(6):
        env.step(env.action_space.sample())
        rolls.append(float(np.degrees(base.evaluate()["geometry"]["roll_error"][0])))
        assert grasp_placement(base)["roll_deg"] == pytest.approx(rolls[-1], abs=1e-3)
    assert max(rolls) - min(rolls) > 0.5, "the random motions did not roll the hand: nothing was compared"


def test_releasing_the_hand_during_the_lift_drops_the_cup(env):
    close_expert_grasp(env, seed=1)
    assert not lift_and_check(env, HoldTest(gripper=1.0))["held"]


@pytest.mark.parametrize("held,window", [
    ({0.0: [True], -3.0: [True], 3.0: [True], -6.0: [True], 6.0: [False, True], 9.0: [True], -9.0: [True]}, 3.0),
    ({0.0: [True, True], -3.0: [True], 3.0: [True], -6.0: [True], 6.0: [True]}, 6.0),
    ({0.0: [True], 3.0: [True]}, 0.0),  # one side unmeasured: no window is claimed past the point
    ({0.0: [False], -3.0: [True], 3.0: [True]}, 0.0),
])
def test_grasp_window_is_the_widest_band_around_the_point_in_which_every_grasp_held(held, window):
    assert grasp_window(held) == window


def test_a_grasp_beyond_the_default_mugs_window_drops_it(env):
    """The window the measurement reads is real: 9 mm short of the point along the approach the
    fingertips alone hold the handle and the lift leaves the cup (docs/learning.md)."""
    close_expert_grasp(env, seed=1, offset=(0.0, 0.0, -0.009))
    assert not lift_and_check(env)["held"]
    close_expert_grasp(env, seed=1, offset=(0.0, 0.0, -0.003))
    assert lift_and_check(env)["held"]


def test_the_grasp_window_measurement_writes_each_offsets_verdicts_and_refuses_bad_offsets(tmp_path):
    """`scripts/measure_grasp_windows.py` on the default mug, one seed, 9 mm either way: the exact
    grasp holds, 9 mm short of the point along the approach does not (as in the test above)."""
    script = Path(__file__).resolve().parents[1] / "scripts" / "measure_grasp_windows.py"
    out = tmp_path / "windows.json"
    done = subprocess.run([sys.executable, str(script), "--cups", "default", "--seeds", "1", "--offsets", "9",
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    depth = json.loads(out.read_text())["mugs"]["default"]["depth"]
    assert depth["held"]["+0"] == 1 and depth["held"]["-9"] == 0 and depth["window_mm"] == 0.0
    bad = subprocess.run([sys.executable, str(script), "--offsets", "3,six", "--out", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--offsets must be comma-separated numbers" in bad.stderr
