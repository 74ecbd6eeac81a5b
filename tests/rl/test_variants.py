"""The policy variant: one recorded choice that says whether a controller acts beside the network."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_rcgrasp.rl.config import TrainConfig
from ms_rcgrasp.rl.policy import RecurrentPolicy
from ms_rcgrasp.rl.policy_inputs import pose_state_6d
from ms_rcgrasp.rl.variants import LEARNED_VARIANTS, policy_variant, variant_label
from ms_rcgrasp.rotations import rotate, rotation_6d


def test_a_pose63_policy_sees_the_63_numbers_alone():
    config = TrainConfig(policy_variant="pose63")
    for task in (1, 2, 3):
        policy = RecurrentPolicy(config.policy_for(task))
        assert policy.inputs.dim == 63 and policy.lstm.input_size == 63
        assert not policy.config.hint_residual and policy.config.ik_hint is None


def test_learned_variants_have_no_controller_and_helpers_say_so():
    assert set(LEARNED_VARIANTS) == {"pose63", "pose63+rel", "pose63+rel+rot6d"}
    assert not policy_variant("residual").learned and not policy_variant("hint").learned
    assert "helper" in variant_label("residual") and "learned" in variant_label("pose63+rel")


def test_the_default_is_a_learned_variant_and_travels_in_the_config():
    config = TrainConfig()
    assert policy_variant(config.policy_variant).learned
    assert TrainConfig.from_json(TrainConfig(policy_variant="residual").to_json()).policy_variant == "residual"


def test_an_unknown_variant_is_an_error_naming_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown policy variant 'ik'.*pose63\+rel"):
        TrainConfig(policy_variant="ik")


def test_a_variant_with_the_default_cups_grasp_frame_refuses_other_cups():
    """pose63+rel's features and the IK hint compose the default cup's grasp: on other mugs they
    would point at the wrong handle, so such a config is an error naming the way out."""
    from ms_rcgrasp.rl.config import EnvConfig, TrainConfig

    with pytest.raises(ValueError, match="target_frame 'grasp'"):
        TrainConfig(env=EnvConfig(kwargs={"cup": "train"}), policy_variant="pose63+rel")
    assert TrainConfig(env=EnvConfig(kwargs={"cup": "train"}), policy_variant="pose63").env.kwargs["cup"] == "train"


def test_with_the_grasp_frame_in_the_state_every_variant_trains_on_the_family_and_its_networks_know_it():
    from ms_rcgrasp.rl.config import EnvConfig, TrainConfig
    from ms_rcgrasp.rl.policy import PolicyConfig

    config = TrainConfig(env=EnvConfig(kwargs={"cup": "train", "target_frame": "grasp"}), policy_variant="pose63+rel")
    assert [config.policy_for(t).target_frame for t in (1, 2, 3)] == ["grasp"] * 3
    assert TrainConfig().policy_for(1).target_frame == "cup"
    with pytest.raises(ValueError, match="target_frame must be one of"):
        PolicyConfig(target_frame="handle")


def _yaw_state(yaw_deg: float) -> torch.Tensor:
    """A pose state whose nine frames are all turned `yaw_deg` about z, canonical (w >= 0) as the env writes it."""
    half = np.deg2rad(yaw_deg) / 2
    q = torch.tensor([np.cos(half), 0.0, 0.0, np.sin(half)], dtype=torch.float32)
    q = -q if q[0] < 0 else q
    frame = torch.cat([torch.tensor([0.1, -0.2, 0.3]), q])
    return frame.repeat(9)


def test_the_rot6d_variant_sees_rotations_that_do_not_jump_where_the_quaternion_sign_does():
    config = TrainConfig(policy_variant="pose63+rel+rot6d")
    policy = RecurrentPolicy(config.policy_for(1))
    assert policy.inputs.dim == 81 + 15 and policy.lstm.input_size == 96
    before, after = _yaw_state(179.0), _yaw_state(181.0)
    assert (before - after).abs().max() > 1.9  # the state itself: z component +1 -> -1
    with torch.no_grad():
        jump = (policy.inputs(before[None]) - policy.inputs(after[None])).abs().max()
    assert jump < 0.05  # a 2-degree turn: the network's inputs move by about 0.035
    plain = RecurrentPolicy(TrainConfig(policy_variant="pose63+rel").policy_for(1))
    assert plain.inputs.dim == 78 and plain.config.rotation_6d is False


def test_rotation_6d_is_the_matrix_columns_and_the_same_for_q_and_minus_q():
    q = torch.nn.functional.normalize(torch.randn(5, 4), dim=-1)
    six = rotation_6d(q)
    torch.testing.assert_close(six, rotation_6d(-q))
    x_axis = rotate(q, torch.tensor([1.0, 0.0, 0.0]).expand(5, 3))
    torch.testing.assert_close(six[:, :3], x_axis, atol=1e-5, rtol=0)
    state = pose_state_6d(_yaw_state(90.0)[None])
    assert state.shape == (1, 81)
    torch.testing.assert_close(state[0, :9], torch.tensor([0.1, -0.2, 0.3, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0]), atol=1e-6, rtol=0)


def test_rotation_6d_of_padding_rows_is_finite():
    """Batched demo segments are padded with zero rows; they must not turn the inputs (and BC's loss) into NaN."""
    assert torch.isfinite(rotation_6d(torch.zeros(3, 4))).all()
    assert torch.isfinite(pose_state_6d(torch.zeros(2, 63))).all()
