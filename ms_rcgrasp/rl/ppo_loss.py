"""PPO's clipped surrogate, value and entropy terms for one minibatch of sequences.

Pure tensor math (no env, no optimiser) so each term is testable by hand; the update loop that
replays stored chunks through `RecurrentPolicy` and steps the optimiser lands with issue 5.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class PPOLossConfig:
    clip: float = 0.2
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    normalize_advantages: bool = True


@dataclass
class PPOLoss:
    total: torch.Tensor
    policy: torch.Tensor
    value: torch.Tensor
    entropy: torch.Tensor
    clip_fraction: torch.Tensor
    approx_kl: torch.Tensor


def ppo_loss(new_logprob: torch.Tensor, old_logprob: torch.Tensor, advantages: torch.Tensor, values: torch.Tensor,
             returns: torch.Tensor, entropy: torch.Tensor, config: PPOLossConfig = PPOLossConfig()) -> PPOLoss:
    """All inputs have the same shape (any); returns scalar losses to minimise and diagnostics."""
    if config.normalize_advantages and advantages.numel() > 1:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    log_ratio = new_logprob - old_logprob
    ratio = log_ratio.exp()
    surrogate = torch.min(ratio * advantages, torch.clamp(ratio, 1 - config.clip, 1 + config.clip) * advantages)
    policy_loss = -surrogate.mean()
    value_loss = 0.5 * (returns - values).pow(2).mean()
    entropy_mean = entropy.mean()
    total = policy_loss + config.value_coef * value_loss - config.entropy_coef * entropy_mean
    with torch.no_grad():
        clip_fraction = ((ratio - 1).abs() > config.clip).float().mean()
        approx_kl = ((ratio - 1) - log_ratio).mean()  # the low-variance estimator of KL(old || new)
    return PPOLoss(total, policy_loss, value_loss, entropy_mean, clip_fraction, approx_kl)
