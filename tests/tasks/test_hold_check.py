"""Task 3 judged by the hold test (`hold_test=`): a grasp that carries the cup succeeds, one that
would drop it fails as `dropped`, and the lift never shows in the episode."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_rcgrasp.scripted import IKExpert
from ms_rcgrasp.tasks.hold_check import HoldTest

from .conftest import drive


def _close(env, seed: int, depth: float = 0.0, release: bool = False):
    """The IK expert's Task 3 with its goal moved `depth` m along the approach; (history, expert)."""
    env.reset(seed=seed)
    expert = IKExpert(env)
    goal = expert.goal(3)
    goal[:3, 3] += goal[:3, 2] * depth

    def target(_expert):
        return goal
    return drive(env, target, gripper=-1.0, steps=60), expert


@pytest.mark.parametrize("seed", [0, 1])
def test_a_grasp_that_carries_the_cup_succeeds(task_env, seed):
    env = task_env("RCGrasp-CloseHand-v1", hold_test={})
    history, _ = _close(env, seed)
    info = history[-1][1]
    assert bool(info["success"][0]) and not bool(info["dropped"][0])
    assert float(info["reward_terms"]["task3/success"][0]) == 100.0


def test_a_grasp_short_of_the_point_is_dropped_with_the_hold_test_and_a_success_without(task_env):
    """Closed 2 cm short along the approach the fingertips pinch the handle: the paper's condition
    calls it a grasp, the lift leaves the cup behind (the evaluation's hold test agrees)."""
    plain = task_env("RCGrasp-CloseHand-v1")
    assert bool(_close(plain, 0, depth=-0.02)[0][-1][1]["success"][0])
    env = task_env("RCGrasp-CloseHand-v1", hold_test={})
    history, _ = _close(env, 0, depth=-0.02)
    info = history[-1][1]
    assert not bool(info["success"][0]) and bool(info["dropped"][0]) and bool(info["fail"][0])
    assert float(info["reward_terms"]["task3/dropped"][0]) == -10.0


def test_a_grasp_with_one_finger_off_never_succeeds(make_env):
    env = make_env("RCGrasp-CloseHand-v1", obs_mode="state", control_mode="pd_joint_vel", hold_test={})
    env.reset(seed=0)
    env.unwrapped.agent.robot.active_joints_map["right_finger_joint"].set_drive_properties(0.0, 0.0)
    history, _ = _close(env, 0)
    assert not any(bool(info["success"][0]) for _, info in history)


def test_the_lift_is_put_back_the_step_shows_the_grasp(task_env):
    env = task_env("RCGrasp-CloseHand-v1", hold_test={})
    history, _ = _close(env, 1)
    info = history[-1][1]
    assert bool(info["success"][0])
    base = env.unwrapped
    assert abs(float(base.cup.pose.p[0, 2])) < 1e-3, "the cup is back on the table, not lifted"
    now = base.evaluate()["geometry"]["grasp_distance"][0]  # no second probe: the episode's task is over
    assert float(now) == pytest.approx(float(info["geometry"]["grasp_distance"][0]), abs=1e-4)


def test_the_hold_test_needs_one_cpu_env(make_env):
    with pytest.raises(ValueError, match="num_envs=1"):
        make_env("RCGrasp-CloseHand-v1", obs_mode="state", num_envs=2, hold_test={})


def test_hold_test_parameters_are_checked():
    with pytest.raises(ValueError, match="min_rise"):
        HoldTest(lift=0.01, min_rise=0.04)
    assert np.isclose(HoldTest().min_rise, 0.04)
