"""The TCP pose SAPIEN reports agrees with forward kinematics done by hand from the URDF."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_rcgrasp.kinematics import UrdfChain, axis_angle_matrix, rpy_matrix
from ms_rcgrasp.paths import ARM_URDF


def test_rpy_matches_axis_angle_composition():
    r, p, y = 0.3, -0.7, 1.1
    expected = axis_angle_matrix(np.array([0, 0, 1.0]), y) @ axis_angle_matrix(np.array([0, 1.0, 0]), p) \
        @ axis_angle_matrix(np.array([1.0, 0, 0]), r)
    np.testing.assert_allclose(rpy_matrix(r, p, y), expected, atol=1e-12)


def test_zero_configuration_is_the_straight_up_arm():
    chain = UrdfChain(ARM_URDF, "tcp")
    pose = chain.forward(np.zeros(6))
    np.testing.assert_allclose(pose[:3, 3], [0, -0.085, 0.95], atol=1e-9)  # the forearm sits beside the upper arm
    np.testing.assert_allclose(pose[:3, :3], np.eye(3), atol=1e-9)


def test_reach_is_that_of_the_papers_arm_class():
    chain = UrdfChain(ARM_URDF, "tcp")
    shoulder_height = 0.25
    reach = chain.forward(np.zeros(6))[2, 3] - shoulder_height  # straight up: the full reach
    assert 0.6 <= reach <= 0.75


def test_wrong_number_of_joints_is_a_clear_error():
    with pytest.raises(ValueError, match="expected 6 joint positions"):
        UrdfChain(ARM_URDF, "tcp").forward(np.zeros(8))


def test_sapien_tcp_pose_agrees_with_the_urdf_chain(arm_env):
    agent = arm_env.unwrapped.agent
    chain = UrdfChain(ARM_URDF, "tcp")
    limits = agent.robot.get_qlimits()[0].cpu().numpy()
    rng = np.random.default_rng(0)
    base = agent.robot.pose.to_transformation_matrix()[0].cpu().numpy()
    for _ in range(25):
        q = rng.uniform(limits[:, 0], limits[:, 1]).astype(np.float32)
        agent.robot.set_qpos(torch.as_tensor(q)[None])
        sim = agent.tcp_pose.to_transformation_matrix()[0].cpu().numpy()
        ours = base @ chain.forward(q[:6].astype(np.float64))
        np.testing.assert_allclose(sim[:3, 3], ours[:3, 3], atol=1e-4)
        np.testing.assert_allclose(sim[:3, :3], ours[:3, :3], atol=1e-4)
