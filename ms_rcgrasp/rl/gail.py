"""GAIL: a discriminator between one task's demo segments and the policy's (state, action) pairs.

Choices made on purpose (issue 5's GAIL pitfalls):
- **Episode length bias.** Tasks end on success, so a per-step reward of fixed sign biases the
  policy to end sooner (negative rewards) or never (positive ones). We use the positive reward
  -log(1 - D) and follow DAC (Kostrikov et al., 2019): a terminal step enters an absorbing state,
  one for success and one for failure; demos end only in the success one. The absorbing states
  are two discrete points, so the optimal discriminator on them is known in closed form from how
  often each side enters them, D* = p_demo / (p_demo + p_policy), and we use that instead of
  learning two points from a handful of samples per batch (learned, they stayed near their initial
  score for thousands of steps and GAIL alone learned to crash). The failure state scores 0 (demos
  never fail), so crashing forfeits the per-step reward; the success state scores high while the
  policy succeeds less often than the demos. The learner bootstraps a terminal step from the
  absorbing state's value, its reward for 1 / (1 - gamma) steps as in DAC (`TrainConfig.absorbing_horizon`;
  a cap of 20 steps made a 150-step timeout pay more GAIL reward than finishing).
- **Reward scale.** The reward is clipped (and optionally divided by its running standard deviation), so the stage weight that mixes it with the
  env reward means the same thing throughout; both are logged.
- **Overfitting.** A gradient penalty on interpolated inputs keeps the discriminator smooth; it has
  its own optimiser and learning rate, which a stage can lower (`set_lr`).
- Actions are clipped to the action box before scoring: the env clips them too, and the magnitude
  of out-of-box Gaussian samples would otherwise separate the policy from the demos trivially.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from ..demos.dataset import TaskSegments
from .config import GAILConfig
from .policy import RunningNorm

class Discriminator(nn.Module):
    def __init__(self, obs_dim: int, action_dim: int, hidden: int, obs_min_std: float):
        super().__init__()
        self.obs_norm = RunningNorm(obs_dim, clip=10.0, min_std=obs_min_std)
        self.net = nn.Sequential(nn.Linear(obs_dim + action_dim, hidden), nn.Tanh(),
                                 nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, 1))

    def inputs(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Normalised obs and clipped action."""
        return torch.cat([self.obs_norm(obs), actions.clamp(-1.0, 1.0)], dim=-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)


class GAIL:
    """Discriminator training and the GAIL reward for one task."""

    def __init__(self, segments: TaskSegments, config: GAILConfig, device: str = "cpu", seed: int = 0):
        self.config = config
        self.device = device
        obs = torch.as_tensor(segments.obs, device=device)
        actions = torch.as_tensor(segments.actions, device=device)
        self.discriminator = Discriminator(obs.shape[-1], actions.shape[-1], config.hidden,
                                           config.obs_min_std).to(device)
        self.discriminator.obs_norm.update(obs)
        self.optimizer = torch.optim.Adam(self.discriminator.parameters(), lr=config.lr)
        with torch.no_grad():
            self.expert = self.discriminator.inputs(obs, actions)
        # every demo segment of a successful demo ends with its task's success: one absorbing entry each
        segments_count = float(segments.episode_starts.sum())
        self.demo_success_rate = segments_count / (len(segments.obs) + segments_count)
        self.policy_success_rate: float | None = None
        """running rate of the policy's samples that are success-absorbing entries"""
        self.reward_norm = RunningNorm(1, clip=float("inf")).to(device)
        self.generator = torch.Generator(device="cpu").manual_seed(seed)

    def set_lr(self, lr: float) -> None:
        for group in self.optimizer.param_groups:
            group["lr"] = lr

    def policy_inputs(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.discriminator.inputs(obs.reshape(-1, obs.shape[-1]), actions.reshape(-1, actions.shape[-1]))

    def update(self, obs: torch.Tensor, actions: torch.Tensor, terminated: torch.Tensor,
               success: torch.Tensor) -> dict[str, float]:
        """`updates_per_batch` steps of logistic loss + gradient penalty, each on `minibatch` policy
        steps against as many demo steps; then the absorbing-state rates."""
        policy_steps = self.policy_inputs(obs, actions)
        stats = []
        n = self.config.minibatch
        for _ in range(self.config.updates_per_batch):
            fake = policy_steps[torch.randint(policy_steps.shape[0], (n,), generator=self.generator)]
            real = self.expert[torch.randint(self.expert.shape[0], (n,), generator=self.generator)]
            logits_real, logits_fake = self.discriminator(real), self.discriminator(fake)
            loss = (F.binary_cross_entropy_with_logits(logits_real, torch.ones_like(logits_real))
                    + F.binary_cross_entropy_with_logits(logits_fake, torch.zeros_like(logits_fake)))
            penalty = self._gradient_penalty(real, fake)
            self.optimizer.zero_grad()
            (loss + self.config.gradient_penalty * penalty).backward()
            self.optimizer.step()
            stats.append((loss.item(), penalty.item(), (logits_real > 0).float().mean().item(),
                          (logits_fake < 0).float().mean().item()))
        successes = float((terminated & success).sum())
        rate = successes / (policy_steps.shape[0] + float(terminated.sum()))
        self.policy_success_rate = rate if self.policy_success_rate is None else 0.8 * self.policy_success_rate + 0.2 * rate
        loss, penalty, acc_real, acc_fake = (sum(s[i] for s in stats) / len(stats) for i in range(4))
        return {"gail/loss": loss, "gail/gradient_penalty": penalty, "gail/demo_accuracy": acc_real,
                "gail/policy_accuracy": acc_fake, "gail/policy_success_absorbing_rate": self.policy_success_rate}

    def absorbing_logits(self) -> torch.Tensor:
        """The optimal discriminator's logits on the (success, failure) absorbing states."""
        p_demo, p_policy = self.demo_success_rate, self.policy_success_rate or 0.0
        success = math.log(p_demo / p_policy) if p_policy > 0 else math.inf  # logit of p_demo / (p_demo + p_policy)
        return torch.tensor([success, -math.inf])

    def _gradient_penalty(self, real: torch.Tensor, fake: torch.Tensor) -> torch.Tensor:
        alpha = torch.rand(real.shape[0], 1, generator=self.generator).to(real.device)
        mixed = (alpha * real + (1 - alpha) * fake).requires_grad_(True)
        grad, = torch.autograd.grad(self.discriminator(mixed).sum(), mixed, create_graph=True)
        return grad.pow(2).sum(dim=-1).mean()

    @torch.no_grad()
    def rewards(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(per-step GAIL reward [...], absorbing rewards [2] for (success, failure)), both on the
        normalised scale; the running scale is updated with this batch's raw rewards first."""
        flat = F.softplus(self.discriminator(self.policy_inputs(obs, actions)))  # -log(1 - D) = softplus(logit)
        absorbing = F.softplus(self.absorbing_logits()).to(obs.device)
        if self.config.normalize_reward:
            self.reward_norm.update(flat[:, None])
            scale = torch.sqrt(self.reward_norm.var).clamp(min=0.1)
        else:
            scale = torch.ones(1, device=obs.device)
        clip = self.config.reward_clip
        return (flat / scale).clamp(max=clip).reshape(obs.shape[:-1]), (absorbing / scale).clamp(max=clip)

    def state_dict(self) -> dict:
        return {"discriminator": self.discriminator.state_dict(), "optimizer": self.optimizer.state_dict(),
                "reward_norm": self.reward_norm.state_dict(), "policy_success_rate": self.policy_success_rate}

    def load_state_dict(self, state: dict) -> None:
        self.discriminator.load_state_dict(state["discriminator"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.reward_norm.load_state_dict(state["reward_norm"])
        self.policy_success_rate = state["policy_success_rate"]

