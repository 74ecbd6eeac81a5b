"""The rcgrasp_arm agent in a minimal ManiSkill scene."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_rcgrasp.agents.rcgrasp_arm import ARM_VELOCITY_LIMITS, FINGER_RANGE, RCGraspArm
from ms_rcgrasp.kinematics import UrdfChain
from ms_rcgrasp.paths import ARM_URDF

CONTROL_MODES = ["pd_joint_vel", "pd_joint_delta_pos", "pd_joint_pos", "pd_ee_delta_pose"]


def test_seven_controllable_dof_with_a_coupled_second_finger(arm_env):
    robot = arm_env.unwrapped.agent.robot
    names = [j.name for j in robot.get_active_joints()]
    assert names == [f"joint{i}" for i in range(1, 7)] + ["left_finger_joint", "right_finger_joint"]
    assert arm_env.action_space.shape == (7,)


def test_joint_limits_match_the_urdf(arm_env):
    limits = arm_env.unwrapped.agent.robot.get_qlimits()[0].cpu().numpy()
    chain = UrdfChain(ARM_URDF, "tcp")
    urdf_limits = np.array([[j.lower, j.upper] for j in chain.active_joints])
    np.testing.assert_allclose(limits[:6], urdf_limits, atol=1e-5)
    np.testing.assert_allclose(limits[6:], [FINGER_RANGE, FINGER_RANGE], atol=1e-6)
    np.testing.assert_allclose([j.velocity for j in chain.active_joints], ARM_VELOCITY_LIMITS)


@pytest.mark.parametrize("control_mode", CONTROL_MODES)
def test_each_controller_has_a_seven_dim_action(make_env, control_mode):
    env = make_env("Empty-v1", robot_uids="rcgrasp_arm", control_mode=control_mode)
    env.reset(seed=0)
    assert env.action_space.shape == (7,)
    env.step(env.action_space.sample())


def test_rest_keyframe_applies(arm_env):
    agent = arm_env.unwrapped.agent
    rest = agent.keyframes["rest"].qpos
    agent.reset(torch.as_tensor(rest, dtype=torch.float32))
    np.testing.assert_allclose(agent.robot.get_qpos()[0].cpu().numpy(), rest, atol=1e-5)
    for _ in range(10):
        arm_env.step(torch.zeros(7))
    # gravity is balanced and the velocity drive holds zero: the arm stays at rest
    np.testing.assert_allclose(agent.robot.get_qpos()[0, :6].cpu().numpy(), rest[:6], atol=2e-3)


def test_velocity_action_maps_to_a_fraction_of_the_joint_limit(arm_env):
    action = torch.zeros(7)
    action[0] = 1.0
    for _ in range(10):
        arm_env.step(action)
    qvel = arm_env.unwrapped.agent.robot.get_qvel()[0].cpu().numpy()
    expected = ARM_VELOCITY_LIMITS[0] * RCGraspArm.velocity_action_fraction
    assert qvel[0] == pytest.approx(expected, rel=0.05)
    assert np.all(np.abs(qvel[1:6]) < 0.05)


def test_gripper_opens_and_closes_over_its_range_with_fingers_coupled(arm_env):
    agent = arm_env.unwrapped.agent
    close = torch.zeros(7)
    close[6] = -1.0
    for _ in range(20):
        arm_env.step(close)
    q = agent.robot.get_qpos()[0, 6:].cpu().numpy()
    assert q == pytest.approx([0.0, 0.0], abs=1e-3)
    opening = []
    for _ in range(20):
        arm_env.step(-close)
        q = agent.robot.get_qpos()[0, 6:].cpu().numpy()
        assert abs(q[0] - q[1]) < 1e-3, "second finger must follow the first"
        opening.append(q[0])
    assert opening[-1] == pytest.approx(0.04, abs=1e-3)
    assert np.all(np.diff(opening) >= -1e-5), "opening must be monotonic under a constant open command"
