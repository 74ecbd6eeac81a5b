"""The policy's grasp-relative inputs agree with the env's own grasp geometry."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_rcgrasp.objects.cup import grasp_at_origin, grasp_in_cup_frame, load_cup_spec
from ms_rcgrasp.rl.config import TrainConfig
from ms_rcgrasp.rl.grasp_features import GRASP_FEATURE_DIM, GraspFeatures
from ms_rcgrasp.rl.policy import PolicyConfig, RecurrentPolicy
from ms_rcgrasp.tasks.pose_state import with_grasp_target


def test_features_match_the_envs_distances_and_angles(make_env):
    env = make_env("RCGrasp-FaceGraspDirection-v1", obs_mode="state", control_mode="pd_joint_vel")
    features = GraspFeatures(load_cup_spec())
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, _, _, _, info = env.step(torch.as_tensor(rng.uniform(-0.5, 0.5, (1, 7)), dtype=torch.float32))
        f = features(obs)[0]
        assert f.shape == (GRASP_FEATURE_DIM,)
        to_pregrasp, to_grasp, facing, closing, to_pregrasp_tcp = f.split(3)
        g = info["geometry"]
        assert float(torch.linalg.norm(to_grasp)) == pytest.approx(float(g["grasp_distance"][0]), abs=1e-4)
        # |a - z| = 2 sin(angle / 2) for unit vectors
        assert float(torch.linalg.norm(facing)) == pytest.approx(2 * np.sin(float(g["direction_error"][0]) / 2), abs=1e-4)
        assert float(torch.linalg.norm(closing)) == pytest.approx(2 * np.sin(float(g["roll_error"][0]) / 2), abs=1e-4)
        assert float(torch.linalg.norm(to_pregrasp_tcp)) == pytest.approx(float(torch.linalg.norm(to_pregrasp)), abs=1e-5)
        # the pre-grasp point lies on the grasp axis, pregrasp_distance in front of the grasp point
        assert float(torch.linalg.norm(to_grasp - to_pregrasp)) == pytest.approx(load_cup_spec().pregrasp_distance, abs=1e-5)


def test_features_need_the_pose_state():
    with pytest.raises(ValueError, match="obs_dim 63"):
        RecurrentPolicy(PolicyConfig(obs_dim=10, grasp_features=True))
    with pytest.raises(ValueError, match="63-dim pose state"):
        GraspFeatures(load_cup_spec())(torch.zeros(2, 10))


def test_the_variant_decides_which_tasks_get_the_features():
    rel = TrainConfig(policy_variant="pose63+rel")
    assert all(rel.policy_for(task).grasp_features for task in (1, 2, 3))
    assert RecurrentPolicy(rel.policy_for(2)).lstm.input_size == 63 + GRASP_FEATURE_DIM
    bare = TrainConfig(policy_variant="pose63")
    assert RecurrentPolicy(bare.policy_for(1)).lstm.input_size == 63


def test_the_features_are_the_same_numbers_whichever_frame_the_state_carries(make_env):
    """With the grasp frame in the target slot the features compose it with no further grasp (the
    frame is already the grasp): on the same states they must equal the cup-frame features."""
    env = make_env("RCGrasp-Grasp-v1", obs_mode="state", control_mode="pd_joint_vel")
    spec = load_cup_spec()
    obs, _ = env.reset(seed=6)
    states = [obs]
    for _ in range(4):
        states.append(env.step(torch.as_tensor(np.random.default_rng(1).uniform(-0.5, 0.5, (1, 7)), dtype=torch.float32))[0])
    cup_frame = torch.cat(states)
    grasp_frame = with_grasp_target(cup_frame, *grasp_in_cup_frame(spec.grasp_record()))
    assert not torch.allclose(grasp_frame, cup_frame)
    torch.testing.assert_close(GraspFeatures(grasp_at_origin(spec))(grasp_frame), GraspFeatures(spec)(cup_frame),
                               atol=1e-5, rtol=0)
    policy = RecurrentPolicy(PolicyConfig(grasp_features=True, target_frame="grasp"))
    assert policy.inputs.blocks[0].spec is grasp_at_origin(spec)
