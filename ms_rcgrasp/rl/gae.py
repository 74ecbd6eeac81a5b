"""Generalised advantage estimation (the paper's eq. 3-4) over stored chunks.

Conventions, chosen on purpose because our episodes end by time limit as often as by success or
failure:
- `episode_starts[t]` says observation t begins an episode (so the transition *before* it ended one);
- a *termination* (success/failure) has no future: its bootstrap value is 0, or, with GAIL's
  absorbing states (`terminal_values`), the value of the absorbing state it enters;
- a *truncation* (time limit) still has one: the caller passes the value of the final observation
  in `truncation_values[t]` for the step t that was truncated, and it is used as V(s_{t+1}).
"""

from __future__ import annotations

import torch


def compute_gae(rewards: torch.Tensor, values: torch.Tensor, terminated: torch.Tensor, truncated: torch.Tensor,
                truncation_values: torch.Tensor, last_value: torch.Tensor, gamma: float,
                lam: float, terminal_values: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """All inputs [T, B] except `last_value` [B] (value of the observation after the chunk).

    Returns (advantages [T, B], returns [T, B])."""
    T = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    next_advantage = torch.zeros_like(last_value)
    next_value = last_value
    for t in reversed(range(T)):
        done = (terminated[t] | truncated[t]).float()
        # value of what follows step t: the next step's, the truncated episode's final one, or the terminal one
        terminal = terminal_values[t] if terminal_values is not None else torch.zeros_like(next_value)
        bootstrap = torch.where(terminated[t], terminal, torch.where(truncated[t], truncation_values[t], next_value))
        delta = rewards[t] + gamma * bootstrap - values[t]
        next_advantage = delta + gamma * lam * (1.0 - done) * next_advantage
        advantages[t] = next_advantage
        next_value = values[t]
    return advantages, advantages + values
