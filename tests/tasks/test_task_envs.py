"""Registration, observation modes, seeding and gymnasium conformance of the four envs."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch
from gymnasium.utils import env_checker
from mani_skill.utils.registration import REGISTERED_ENVS
from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

from ms_rcgrasp.tasks.pose_state import POSE_STATE_DIM

from .conftest import ALL_ENV_IDS

NP_RANDOM_MESSAGE = "Expects the random number generator to have been generated"


@pytest.mark.parametrize("env_id", ALL_ENV_IDS)
def test_registered_with_the_envs_own_step_limit(env_id):
    """The time-limit wrapper and the env's `timeout` flag must agree on the episode length."""
    assert env_id in REGISTERED_ENVS
    registered = REGISTERED_ENVS[env_id]
    assert registered.max_episode_steps == registered.cls.default_step_limit > 0
    assert gym.spec(env_id).max_episode_steps == registered.max_episode_steps


@pytest.mark.parametrize("env_id", ALL_ENV_IDS)
def test_state_mode_is_the_papers_63_dim_vector(task_env, env_id):
    env = task_env(env_id)
    obs, info = env.reset(seed=0)
    assert POSE_STATE_DIM == 63
    assert obs.shape == (1, 63) and env.observation_space.shape == (1, 63)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.shape == (1, 63) and reward.shape == (1,)
    assert torch.isfinite(obs).all()
    for key in ("success", "fail", "collided_target", "collided_env", "too_far", "timeout", "reward_terms",
                "task", "next_task", "task_return", "task_completion_step"):
        assert key in info, key


@pytest.mark.parametrize("env_id", ALL_ENV_IDS)
def test_pointcloud_mode(task_env, env_id):
    env = task_env(env_id, obs_mode="pointcloud")
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(env.action_space.sample())
    xyzw = obs["pointcloud"]["xyzw"]
    assert xyzw.shape == (1, 128 * 96, 4)
    assert obs["pointcloud"]["rgb"].shape == (1, 128 * 96, 3)
    assert "pose_state" in obs["extra"] and obs["extra"]["pose_state"].shape == (1, 63)


def test_rgbd_and_state_dict_modes_carry_the_task_indicator(task_env):
    env = task_env("RCGrasp-Grasp-v1", obs_mode="rgbd")
    obs, _ = env.reset(seed=0)
    camera = obs["sensor_data"]["depth_camera"]
    assert camera["rgb"].shape == (1, 96, 128, 3) and camera["depth"].shape == (1, 96, 128, 1)
    env = task_env("RCGrasp-Grasp-v1", obs_mode="state_dict")
    obs, _ = env.reset(seed=0)
    assert obs["extra"]["task_index"].item() == 0
    assert obs["extra"]["pose_state"].shape == (1, 63)


@pytest.mark.parametrize("env_id", ALL_ENV_IDS)
def test_seeded_reset_and_steps_are_deterministic(task_env, env_id):
    env = task_env(env_id)
    actions = [torch.rand(7) * 2 - 1 for _ in range(5)]

    def rollout(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs.clone()]
        for a in actions:
            obs, *_ = env.step(a)
            out.append(obs.clone())
        return torch.stack(out)

    first, second = rollout(7), rollout(7)
    torch.testing.assert_close(first, second, atol=1e-5, rtol=0)
    assert not torch.allclose(rollout(8)[0], first[0]), "different seeds must give different scenes"


PASSING_CHECKS = ["check_seed_deprecation", "check_reset_return_info_deprecation", "check_reset_return_type",
                  "check_reset_options", "check_returned_data_not_reused"]


@pytest.mark.parametrize("env_id", ALL_ENV_IDS)
def test_gymnasium_env_checker_on_cpu_gym_wrapper(make_env, env_id):
    env = CPUGymWrapper(make_env(env_id, obs_mode="state", control_mode="pd_joint_vel"))
    env_checker.check_action_space(env.action_space)
    env_checker.check_observation_space(env.observation_space)
    env_checker.check_space_limit(env.action_space, "action")
    for name in PASSING_CHECKS:
        getattr(env_checker, name)(env)
    env_checker.env_reset_passive_checker(env)
    env_checker.env_step_passive_checker(env, env.action_space.sample())
    # ManiSkill keeps its own RNGs instead of gymnasium's np_random: every ManiSkill env, PickCube-v1
    # included, fails exactly this check, and nothing else.
    with pytest.raises(AssertionError, match=NP_RANDOM_MESSAGE):
        env_checker.check_reset_seed_determinism(env)
    reference = CPUGymWrapper(make_env("PickCube-v1", obs_mode="state"))
    with pytest.raises(AssertionError, match=NP_RANDOM_MESSAGE):
        env_checker.check_reset_seed_determinism(reference)
