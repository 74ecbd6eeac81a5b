"""The policy's IK hint is the scripted IK's action, computed from the pose state alone."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_rcgrasp.objects.cup import load_cup_spec
from ms_rcgrasp.rl.config import TrainConfig
from ms_rcgrasp.rl.helpers.ik_hint import HINT_IK, IK_HINT_DIM, IKHint, jacobian
from ms_rcgrasp.rl.policy import PolicyConfig, RecurrentPolicy
from ms_rcgrasp.rl.grasp_features import GRASP_FEATURE_DIM
from ms_rcgrasp.scripted import ExpertConfig, IKExpert


@pytest.mark.parametrize("env_id, task, goal", [("RCGrasp-FaceGraspDirection-v1", 1, "pregrasp"),
                                                ("RCGrasp-ApproachGraspPoint-v1", 2, "grasp")])
def test_the_hint_is_the_experts_action_and_its_jacobian_pinocchios(make_env, env_id, task, goal):
    env = make_env(env_id, obs_mode="state", control_mode="pd_joint_vel")
    hint = IKHint(load_cup_spec(), goal)
    expert = IKExpert(env, ExpertConfig(ik=HINT_IK))
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for step in range(12):
        action = expert.act(task)
        assert torch.allclose(hint(obs.float())[0], action[:6], atol=1e-4), step
        simulated = expert.kinematics.jacobian(expert.qpos())
        assert np.allclose(jacobian(obs.float(), hint.axes)[0].numpy(), simulated, atol=1e-5)
        # off the expert's path too: the hint must not depend on how the arm got where it is
        noise = torch.as_tensor(rng.uniform(-0.4, 0.4, 7), dtype=torch.float32) if step % 3 == 2 else 0.0
        obs, *_ = env.step(action + noise)


def test_the_hint_chooses_the_nearer_of_the_two_equivalent_grasps(make_env):
    """A half turn of the hand about its pointing axis grasps the same way: no half-turn hint."""
    env = make_env("RCGrasp-ApproachGraspPoint-v1", obs_mode="state", control_mode="pd_joint_vel")
    hint = IKHint(load_cup_spec(), "grasp")
    obs, _ = env.reset(seed=1)
    rotation = hint.pose_error(obs.float())[0, 3:]
    assert float(rotation.norm()) < np.deg2rad(30)  # the scripted Task 2 start faces the grasp within noise


def test_the_hint_is_bounded_and_finite_at_degenerate_states():
    hint = IKHint(load_cup_spec(), "pregrasp")
    obs = torch.zeros(4, 63)
    obs[:, 3::7] = 1.0  # identity quaternions, every frame at the origin: a singular arm
    out = hint(obs)
    assert out.shape == (4, IK_HINT_DIM) and torch.isfinite(out).all() and out.abs().max() <= 1.0


def test_the_hint_needs_the_pose_state_and_a_known_goal():
    with pytest.raises(ValueError, match="63-dim pose state"):
        IKHint(load_cup_spec(), "grasp")(torch.zeros(2, 10))
    with pytest.raises(ValueError, match="goal must be one of"):
        IKHint(load_cup_spec(), "handle")
    with pytest.raises(ValueError, match="obs_dim 63"):
        RecurrentPolicy(PolicyConfig(obs_dim=10, ik_hint="grasp"))


def test_only_helper_variants_get_the_hint_toward_their_goal():
    config = TrainConfig(policy_variant="hint")
    assert config.policy_for(1).ik_hint == "pregrasp" and config.policy_for(2).ik_hint is None
    assert RecurrentPolicy(config.policy_for(1)).lstm.input_size == 63 + GRASP_FEATURE_DIM + IK_HINT_DIM
    assert TrainConfig(policy_variant="residual").policy_for(2).ik_hint == "grasp"
    for learned in ("pose63", "pose63+rel"):
        assert all(TrainConfig(policy_variant=learned).policy_for(t).ik_hint is None for t in (1, 2, 3))


def test_a_residual_policy_adds_its_network_output_to_the_hint_on_the_arm_joints():
    policy = RecurrentPolicy(PolicyConfig(ik_hint="pregrasp", hint_residual=True))
    obs = torch.as_tensor(np.random.default_rng(0).normal(0, 0.3, (5, 2, 63)), dtype=torch.float32)
    obs[..., 3::7] += 1.0  # roughly unit quaternions: a generic, non-singular arm
    starts = torch.zeros(5, 2, dtype=torch.bool)
    starts[0] = True
    features, _ = policy.features(obs, starts, policy.initial_state(2))
    network = policy.mean_head(features)
    mean, _, _ = policy(obs, starts, policy.initial_state(2))
    hint = policy.inputs(obs)[..., -IK_HINT_DIM:]
    assert torch.allclose(mean[..., :6], network[..., :6] + hint, atol=1e-6)
    assert torch.allclose(mean[..., 6], network[..., 6])  # the gripper has no hint
    assert hint.abs().max() > 0.05  # a real hint, not zeros that would pass the sums trivially
    plain = RecurrentPolicy(PolicyConfig(ik_hint="pregrasp"))
    plain.load_state_dict(policy.state_dict())  # same weights: the residual changes no parameters
    assert torch.allclose(plain(obs, starts, plain.initial_state(2))[0], network, atol=1e-6)


def test_the_residual_needs_a_hint():
    with pytest.raises(ValueError, match="hint_residual needs an IK hint"):
        PolicyConfig(hint_residual=True)
    config = TrainConfig(policy_variant="residual")
    assert config.policy_for(2).hint_residual and config.policy_for(1).hint_residual
    assert not config.policy_for(3).hint_residual
    single = TrainConfig(policy_variant="residual", single_policy=True)
    assert single.policy_for(1).ik_hint == "pregrasp" and not single.policy_for(1).hint_residual
