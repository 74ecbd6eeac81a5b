"""The policy variant: one recorded choice that says whether a controller acts beside the network."""

from __future__ import annotations

import pytest

from ms_rcgrasp.rl.config import TrainConfig
from ms_rcgrasp.rl.policy import RecurrentPolicy
from ms_rcgrasp.rl.variants import LEARNED_VARIANTS, policy_variant, variant_label


def test_a_pose63_policy_sees_the_63_numbers_alone():
    config = TrainConfig(policy_variant="pose63")
    for task in (1, 2, 3):
        policy = RecurrentPolicy(config.policy_for(task))
        assert policy.inputs.dim == 63 and policy.lstm.input_size == 63
        assert not policy.config.hint_residual and policy.config.ik_hint is None


def test_learned_variants_have_no_controller_and_helpers_say_so():
    assert set(LEARNED_VARIANTS) == {"pose63", "pose63+rel"}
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

    with pytest.raises(ValueError, match="pose63"):
        TrainConfig(env=EnvConfig(kwargs={"cup": "train"}), policy_variant="pose63+rel")
    assert TrainConfig(env=EnvConfig(kwargs={"cup": "train"}), policy_variant="pose63").env.kwargs["cup"] == "train"
