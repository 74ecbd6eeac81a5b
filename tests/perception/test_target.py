"""The envs' `target_source="perceived"` option: the state's target entry comes from the depth
camera, and nothing else changes."""

from __future__ import annotations

import numpy as np
import pytest
import sapien
import torch
from mani_skill.utils.structs.pose import Pose
from scipy.spatial.transform import Rotation

from ms_rcgrasp.tasks import CHAINED_ENV_ID
from ms_rcgrasp.tasks.pose_state import frame_slice

TARGET = frame_slice("target")
PERCEPTION_INFO = {"target_estimated", "target_confidence"}


def _target_in_base(env, pose) -> np.ndarray:
    """(p, q wxyz) of a world pose in the robot base frame, canonical w >= 0, as the state has it."""
    local = (env.unwrapped.agent.robot.pose.inv() * pose).raw_pose[0].numpy()
    return np.concatenate([local[:3], local[3:] * np.sign(local[3] or 1.0)])


def test_the_perceived_target_changes_the_target_entry_and_nothing_else(make_env):
    sim = make_env(CHAINED_ENV_ID, obs_mode="state")
    seen = make_env(CHAINED_ENV_ID, obs_mode="state", target_source="perceived")
    (obs_sim, info_sim), (obs_seen, info_seen) = sim.reset(seed=1), seen.reset(seed=1)
    assert bool(info_seen["target_estimated"][0]), info_seen["target_confidence"]
    assert set(info_seen) - set(info_sim) == PERCEPTION_INFO
    rng = np.random.default_rng(0)
    for step in range(8):
        assert torch.equal(obs_sim[:, :TARGET.start], obs_seen[:, :TARGET.start]), step
        truth, estimate = obs_sim[0, TARGET].numpy(), obs_seen[0, TARGET].numpy()
        assert np.linalg.norm(truth[:3] - estimate[:3]) < 0.01
        assert 2 * np.degrees(np.arccos(min(1.0, abs(truth[3:] @ estimate[3:])))) < 5.0
        for key in info_sim:
            assert str(info_sim[key]) == str(info_seen[key]), key  # rewards' terms, flags, geometry: the same
        action = torch.as_tensor(rng.uniform(-1, 1, (1, 7)), dtype=torch.float32)
        obs_sim, reward_sim, term_sim, trunc_sim, info_sim = sim.step(action)
        obs_seen, reward_seen, term_seen, trunc_seen, info_seen = seen.step(action)
        assert torch.equal(reward_sim, reward_seen) and torch.equal(term_sim, term_seen)
        assert torch.equal(trunc_sim, trunc_seen)


def test_without_a_confident_estimate_the_target_holds_the_workspace_prior_and_says_so(make_env):
    env = make_env("RCGrasp-FaceGraspDirection-v1", obs_mode="state", target_source="perceived",
                   perception={"estimator": {"min_confidence": 1.01}})
    obs, info = env.reset(seed=0)
    raw = env.unwrapped
    assert not bool(info["target_estimated"][0]) and float(info["target_confidence"][0]) > 0.5
    ws = raw.workspace
    prior = sapien.Pose(p=[*ws.cup_center, 0.0], q=Rotation.from_euler("z", np.mean(ws.handle_yaw)).as_quat()[[3, 0, 1, 2]])
    expected = _target_in_base(env, Pose.create(prior))
    np.testing.assert_allclose(obs[0, TARGET].numpy(), expected, atol=1e-5)


def test_re_estimation_every_step_follows_a_moved_cup(make_env):
    env = make_env("RCGrasp-FaceGraspDirection-v1", obs_mode="state", target_source="perceived",
                   perception={"every": 1})
    env.reset(seed=2)
    raw = env.unwrapped
    raw.cup.set_pose(sapien.Pose(p=[-0.08, 0.05, 0.0005], q=Rotation.from_euler("z", 160, degrees=True).as_quat()[[3, 0, 1, 2]]))
    obs, *_, info = env.step(torch.zeros((1, 7)))
    assert bool(info["target_estimated"][0])
    truth = _target_in_base(env, raw.cup.pose)
    assert np.linalg.norm(obs[0, TARGET].numpy()[:3] - truth[:3]) < 0.01


def test_bad_perception_options_are_refused_by_name(make_env):
    with pytest.raises(ValueError, match="target_source"):
        make_env("RCGrasp-FaceGraspDirection-v1", target_source="camera")
    with pytest.raises(ValueError, match="bogus"):
        make_env("RCGrasp-FaceGraspDirection-v1", target_source="perceived", perception={"bogus": 1})
