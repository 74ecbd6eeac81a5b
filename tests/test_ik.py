"""Continuous Jacobian IK: pure math, and the analytic Jacobian against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from ms_rcgrasp.agents.rcgrasp_arm import ARM_VELOCITY_LIMITS
from ms_rcgrasp.ik import (
    ArmKinematics,
    IKConfig,
    clamp_error,
    damped_pseudo_inverse,
    ik_velocity,
    limit_velocity,
    pose_error,
)


def test_clamp_keeps_direction_and_limits_each_part():
    config = IKConfig(max_linear_error=0.05, max_angular_error=0.2)
    error = np.array([0.3, 0.4, 0.0, 0.0, 0.0, 1.0])
    out = clamp_error(error, config)
    np.testing.assert_allclose(out[:3], [0.03, 0.04, 0.0])
    np.testing.assert_allclose(out[3:], [0.0, 0.0, 0.2])
    small = np.array([0.01, 0, 0, 0, 0.01, 0])
    np.testing.assert_allclose(clamp_error(small, config), small)


def test_limit_velocity_scales_all_joints_by_one_factor():
    limits = np.array([1.0, 2.0])
    out = limit_velocity(np.array([3.0, 2.0]), limits)
    np.testing.assert_allclose(out, [1.0, 2.0 / 3.0])
    assert np.all(np.abs(out) <= limits + 1e-12)


def test_damped_pseudo_inverse_stays_finite_at_a_singularity():
    singular = np.array([[1.0, 0.0], [0.0, 0.0]])
    inv = damped_pseudo_inverse(singular, IKConfig())
    assert np.all(np.isfinite(inv))
    regular = np.array([[2.0, 0.0], [0.0, 1.0]])
    np.testing.assert_allclose(damped_pseudo_inverse(regular, IKConfig()), np.linalg.inv(regular))


def test_pose_error_is_zero_at_the_target_and_a_rotation_vector_otherwise():
    target = np.eye(4)
    assert np.allclose(pose_error(target, target), 0)
    current = np.eye(4)
    c, s = np.cos(0.2), np.sin(0.2)
    current[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    np.testing.assert_allclose(pose_error(current, target)[3:], [0, 0, -0.2], atol=1e-9)
    batch = np.stack([current, target, current])
    errors = pose_error(batch, np.stack([target, current, target]))
    assert errors.shape == (3, 6)
    np.testing.assert_array_equal(errors[0], pose_error(current, target))
    np.testing.assert_array_equal(errors[1], pose_error(target, current))


def test_analytic_jacobian_matches_finite_differences(arm_env):
    kin = ArmKinematics(arm_env.unwrapped.agent.robot)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = np.concatenate([rng.uniform(-1.5, 1.5, 6), [0.02, 0.02]])
        jac = kin.jacobian(q)
        for i in range(6):
            dq = np.zeros(8)
            dq[i] = 1e-3
            numeric = pose_error(kin.tcp_pose(q - dq), kin.tcp_pose(q + dq)) / 2e-3
            np.testing.assert_allclose(jac[:, i], numeric, atol=2e-3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ik_reaches_reachable_targets_without_exceeding_velocity_limits(arm_env, seed):
    kin = ArmKinematics(arm_env.unwrapped.agent.robot)
    rng = np.random.default_rng(seed)
    rest = arm_env.unwrapped.agent.keyframes["rest"].qpos.astype(np.float64)
    goal_q = rest.copy()
    goal_q[:6] += rng.uniform(-0.5, 0.5, 6)
    target = kin.tcp_pose(goal_q)
    q, dt = rest.copy(), 0.05
    for _ in range(200):
        qdot = ik_velocity(kin.jacobian(q), pose_error(kin.tcp_pose(q), target), ARM_VELOCITY_LIMITS, IKConfig())
        assert np.all(np.abs(qdot) <= ARM_VELOCITY_LIMITS + 1e-9)
        q[:6] += qdot * dt
    error = pose_error(kin.tcp_pose(q), target)
    assert np.linalg.norm(error[:3]) < 2e-3 and np.rad2deg(np.linalg.norm(error[3:])) < 1.0


def test_ik_stays_finite_and_moves_toward_an_unreachable_target(arm_env):
    kin = ArmKinematics(arm_env.unwrapped.agent.robot)
    q = arm_env.unwrapped.agent.keyframes["rest"].qpos.astype(np.float64)
    target = kin.tcp_pose(q)
    target[:3, 3] = [2.0, 0.0, 0.3]  # far out of reach: the arm stretches toward it
    start = np.linalg.norm(kin.tcp_pose(q)[:3, 3] - target[:3, 3])
    for _ in range(100):
        qdot = ik_velocity(kin.jacobian(q), pose_error(kin.tcp_pose(q), target), ARM_VELOCITY_LIMITS, IKConfig())
        assert np.all(np.isfinite(qdot))
        q[:6] = np.clip(q[:6] + qdot * 0.05, kin.lower[:6], kin.upper[:6])
    assert np.linalg.norm(kin.tcp_pose(q)[:3, 3] - target[:3, 3]) < start - 0.1
