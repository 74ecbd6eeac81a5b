"""Behaviour-cloning warm start of a task policy from its demo segments.

GAIL from a handful of human-like demos often stalls in the reach phase: the discriminator wins
long before a random policy finds the demos' region. A few hundred BC steps put the policy there
first. The loss is MSE on the action mean (actions clipped to the box); the std is then set once
from the residual spread (`BCConfig.fit_log_std`), so PPO explores about as widely as the demos
vary rather than at an arbitrary initial std, and never collapses to the fit's own precision.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.nn import functional as F

from ..demos.dataset import TaskSegments
from .config import BCConfig
from .policy import RecurrentPolicy


def demo_windows(segments: TaskSegments, length: int) -> list[tuple[int, int]]:
    """(start, end) index windows of at most `length` steps that never cross a segment boundary."""
    starts = [*np.flatnonzero(segments.episode_starts).tolist(), len(segments.obs)]
    windows = []
    for a, b in zip(starts[:-1], starts[1:]):
        windows.extend((s, min(s + length, b)) for s in range(a, b, length))
    return windows


def _batch(segments: TaskSegments, windows: list[tuple[int, int]], length: int, device: str):
    """Pad windows to `length` steps: [T, B] tensors and a mask of real steps."""
    obs = np.zeros((length, len(windows), segments.obs.shape[1]), np.float32)
    actions = np.zeros((length, len(windows), segments.actions.shape[1]), np.float32)
    mask = np.zeros((length, len(windows)), np.float32)
    for j, (a, b) in enumerate(windows):
        obs[: b - a, j], actions[: b - a, j], mask[: b - a, j] = segments.obs[a:b], segments.actions[a:b], 1.0
    as_tensor = lambda x: torch.as_tensor(x, device=device)  # noqa: E731
    return as_tensor(obs), as_tensor(actions).clamp(-1.0, 1.0), as_tensor(mask)


def action_residuals(policy: RecurrentPolicy, segments: TaskSegments, device: str = "cpu") -> torch.Tensor:
    """[A] mean squared residual per action dimension of the policy's deterministic actions on the
    demo segments (each replayed from its start with a fresh hidden state)."""
    windows = demo_windows(segments, len(segments.obs))
    length = max(b - a for a, b in windows)
    obs, actions, mask = _batch(segments, windows, length, device)
    starts = torch.zeros(mask.shape, dtype=torch.bool, device=device)
    starts[0] = True
    with torch.no_grad():
        mean, _, _ = policy(obs, starts, policy.initial_state(len(windows)))
    return ((mean.clamp(-1, 1) - actions) ** 2 * mask[..., None]).sum((0, 1)) / mask.sum()


def action_error(policy: RecurrentPolicy, segments: TaskSegments, device: str = "cpu") -> float:
    """Mean squared error of the policy's deterministic actions on the demo segments: how close
    the policy is to the demos."""
    return float(action_residuals(policy, segments, device).mean())


def demo_loss(policy: RecurrentPolicy, segments: TaskSegments, windows: list[tuple[int, int]],
              rng: np.random.Generator, config: BCConfig, device: str = "cpu") -> torch.Tensor:
    """MSE of the policy's action mean on a random batch of demo windows (from a fresh state)."""
    picked = [windows[i] for i in rng.integers(len(windows), size=config.batch_sequences)]
    obs, actions, mask = _batch(segments, picked, config.sequence_steps, device)
    starts = torch.zeros(mask.shape, dtype=torch.bool, device=device)
    starts[0] = True
    mean, _, _ = policy(obs, starts, policy.initial_state(len(picked)))
    return (F.mse_loss(mean, actions, reduction="none").mean(-1) * mask).sum() / mask.sum()


def behaviour_cloning(policy: RecurrentPolicy, segments: TaskSegments, config: BCConfig, device: str = "cpu",
                      seed: int = 0) -> dict[str, float]:
    """Fit the policy's action mean to the demos; also fits the observation normaliser to them."""
    policy.update_obs_norm(torch.as_tensor(segments.obs, device=device))
    windows = demo_windows(segments, config.sequence_steps)
    rng = np.random.default_rng(seed)
    optimizer = torch.optim.Adam([p for n, p in policy.named_parameters() if n != "log_std"], lr=config.lr)
    before = action_error(policy, segments, device)
    for _ in range(config.steps):
        loss = demo_loss(policy, segments, windows, rng, config, device)
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        optimizer.step()
    residuals = action_residuals(policy, segments, device)
    if config.fit_log_std:
        with torch.no_grad():
            policy.log_std.copy_(residuals.sqrt().clamp(*config.std_range).log())
    return {"bc/action_error_before": before, "bc/action_error_after": float(residuals.mean()),
            "bc/std": float(policy.log_std.detach().exp().mean())}
