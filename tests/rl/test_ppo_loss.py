"""PPO's clipped objective: no gradient beyond the clip in the direction the advantage favours."""

from __future__ import annotations

import math

import pytest
import torch

from ms_rcgrasp.rl.ppo_loss import PPOLossConfig, ppo_loss

RAW = PPOLossConfig(normalize_advantages=False, entropy_coef=0.0)


def _policy_grad(ratio: float, advantage: float) -> float:
    new = torch.tensor([math.log(ratio)], requires_grad=True)
    loss = ppo_loss(new, torch.zeros(1), torch.tensor([advantage]), torch.zeros(1), torch.zeros(1),
                    torch.zeros(1), RAW)
    loss.policy.backward()
    return new.grad.item()


@pytest.mark.parametrize("ratio,advantage,moves", [
    (1.0, 1.0, True), (1.1, 1.0, True), (1.3, 1.0, False),   # good action: stop pushing past 1 + clip
    (0.7, -1.0, False), (0.9, -1.0, True), (1.3, -1.0, True),  # bad action: stop pushing below 1 - clip
])
def test_clipping_stops_the_gradient_only_where_it_should(ratio, advantage, moves):
    grad = _policy_grad(ratio, advantage)
    assert (abs(grad) > 1e-9) == moves


def test_at_ratio_one_the_loss_is_minus_the_mean_advantage_and_kl_is_zero():
    adv = torch.tensor([1.0, -2.0, 4.0])
    loss = ppo_loss(torch.zeros(3), torch.zeros(3), adv, torch.zeros(3), torch.ones(3), torch.full((3,), 0.5), RAW)
    assert loss.policy.item() == pytest.approx(-1.0)
    assert loss.value.item() == pytest.approx(0.5)
    assert loss.approx_kl.item() == pytest.approx(0.0) and loss.clip_fraction.item() == 0.0


def test_entropy_bonus_lowers_the_total():
    args = (torch.zeros(2), torch.zeros(2), torch.ones(2), torch.zeros(2), torch.zeros(2), torch.full((2,), 1.5))
    plain = ppo_loss(*args, PPOLossConfig(entropy_coef=0.0)).total
    bonus = ppo_loss(*args, PPOLossConfig(entropy_coef=0.1)).total
    assert bonus.item() == pytest.approx(plain.item() - 0.15)
