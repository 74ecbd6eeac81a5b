"""One task's learner state and its update: PPO on mixed env + GAIL rewards, BPTT over chunks.

Everything a task's policy learns from lives here: the policy and its optimiser, the GAIL
discriminator, the reward mix of the current stage and the counters. The learner process and
the synchronous trainer each hold one `TaskLearner` per task and call `update` with a batch of
chunks; nothing here knows about transport.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np
import torch

from ..messages import TRAJECTORY_STEP_FLAGS, TRAJECTORY_STEP_FLOATS, TrajectoryChunk, WeightsMessage
from ..demos.dataset import TaskSegments
from .bc import action_error, behaviour_cloning, demo_loss, demo_windows
from .config import RewardMix, TrainConfig
from .gae import compute_gae
from .gail import GAIL
from .policy import RecurrentPolicy
from .ppo_loss import PPOLossConfig, ppo_loss
from ..demos.starts import DemoStarts
from .reverse_curriculum import ReverseCurriculum


@dataclass
class Batch:
    """Chunks stacked along the env axis: step tensors [T, B], obs [T, B, D], LSTM state [L, B, H]."""

    obs: torch.Tensor
    actions: torch.Tensor
    logprobs: torch.Tensor
    values: torch.Tensor
    rewards: torch.Tensor
    next_task_rewards: torch.Tensor
    episode_starts: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    success: torch.Tensor
    truncation_values: torch.Tensor
    h0: torch.Tensor
    c0: torch.Tensor
    last_value: torch.Tensor

    @classmethod
    def from_chunks(cls, chunks: list[TrajectoryChunk], device: str = "cpu") -> "Batch":
        def stack(name: str, axis: int = 1) -> torch.Tensor:
            return torch.as_tensor(np.stack([c.arrays[name] for c in chunks], axis=axis), device=device)

        bools = {name: stack(name).bool() for name in TRAJECTORY_STEP_FLAGS}
        floats = {name: stack(name).float() for name in TRAJECTORY_STEP_FLOATS}
        return cls(**bools, **floats, h0=stack("h0"), c0=stack("c0"), last_value=stack("last_value", 0)[:, 0])

    @property
    def steps(self) -> int:
        return self.rewards.numel()


DEMO_PROBE_SEGMENTS = 10


class TaskLearner:
    def __init__(self, task: int, config: TrainConfig, demos: TaskSegments | None = None,
                 bc_demos: TaskSegments | None = None):
        """`demos`: the task's demo segments (GAIL's expert data); `bc_demos`: what behaviour
        cloning and the DAPG demo term fit (default `demos`; with corrective copies, more)."""
        self.task, self.config, self.device = task, config, config.device
        torch.manual_seed(config.seed + 1000 * task)
        self.policy = RecurrentPolicy(config.policy_for(task)).to(self.device)
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=config.ppo.lr, eps=1e-5)
        if demos is None and (config.mix.gail > 0 or config.bc.steps_for(task) > 0):
            raise ValueError(f"task {task}: GAIL (mix.gail > 0) and BC (bc.steps > 0) need demo segments; "
                             "set `demos` to a demo set folder")
        self.demos = demos
        self.bc_demos = bc_demos if bc_demos is not None else demos
        self.gail = GAIL(demos, config.gail, self.device, seed=config.seed + task) if demos is not None else None
        self.mix = replace(config.mix)
        self.warm_started = False
        self.warm_start_update: int | None = None
        """`updates` when the BC warm start ran: the demo term counts from it"""
        self.critic_only_until = 0
        """updates before this train the value head alone (after BC, after a reward-mix change)"""
        self.demo_term = True
        """whether PPO adds the DAPG demo term (`BCConfig.demo_loss_weight`); `end_demo_term` stops it"""
        self._critic_optimizer = torch.optim.Adam(self.policy.value_head.parameters(), lr=config.ppo.lr, eps=1e-5)
        self._demo_windows = demo_windows(self.bc_demos, config.bc.sequence_steps) if demos is not None else []
        self._demo_probe = demos.first(DEMO_PROBE_SEGMENTS) if demos is not None else None
        """the segments the per-update demo action error is measured on (a diagnostic: on all 50 it
        took half a second of every update)"""
        self._demo_rng = np.random.default_rng(config.seed + 7 * task)
        self.version = 0
        self.env_steps = 0
        self.updates = 0
        self.lr_factor = 1.0
        """multiplies the PPO learning rate (the orchestrator's whole-motion stage fine-tunes slower)"""
        self.curriculum = self._curriculum(task, config)

    @staticmethod
    def _curriculum(task: int, config: TrainConfig) -> ReverseCurriculum | None:
        """The task's reverse curriculum, if the config gives it one (frontiers over the inlined demo frames)."""
        if task not in config.curriculum.tasks or config.single_policy:
            return None
        if str(task) not in config.demo_starts:
            raise ValueError(f"task {task}: curriculum.tasks names it but the config carries no demo frames for it "
                             "(build the config with TrainConfig.with_demo_starts)")
        return ReverseCurriculum(DemoStarts.from_dict(config.demo_starts[str(task)]).lengths, config.curriculum)

    # ------------------------------------------------------------------ stage controls
    def set_mix(self, **weights: float) -> RewardMix:
        """Change the reward mix (a stage switch). Once the task has learned, a changed mix also
        restarts the critic: the value normaliser's statistics are the old reward's (GAIL's 0.65
        per step against the GAIL+RL stage's 0.04), so standardised with them the new returns were
        nearly constant and the critic's explained variance stayed at 0 for the 45k steps of the
        quick preset's Task 1 stage (`restart_critic`)."""
        mix = replace(self.mix, **weights)
        if mix.gail > 0 and self.gail is None:
            raise ValueError(f"task {self.task}: a GAIL weight needs demo segments for this task")
        if mix != self.mix:
            self.restart_critic()
        self.mix = mix
        return self.mix

    def restart_critic(self) -> None:
        """For a change of what the task is rewarded for (`set_mix`; the orchestrator's step
        penalty, which changes the env's reward): new return statistics, the critic alone first.
        Nothing to restart before the first update."""
        if self.updates > 0:
            self.policy.value_norm.reset()
            self.critic_only_until = self.updates + self.config.ppo.critic_warmup_updates

    def end_demo_term(self) -> None:
        """Stop adding the demo term for good (the orchestrator's RL-only stage): from here the
        policy is to improve on the demos, not stay near them."""
        self.demo_term = False

    def bound_exploration(self, min_std: float | Sequence[float] | None = None, max_std: float | None = None) -> float:
        """Clamp the policy's std into [`min_std`, `max_std`] (a floor for every action or one per
        action, 0 leaving that action's std; None: no bound), for the orchestrator's step-penalty
        stage (`TaskPlan.step_min_std`, `step_max_std`); returns the new mean std."""
        log_std = self.policy.log_std
        with torch.no_grad():
            if min_std is not None:
                floor = torch.as_tensor(min_std, dtype=log_std.dtype, device=log_std.device).log().expand_as(log_std)
                log_std.copy_(torch.maximum(log_std, floor))
            if max_std is not None:
                log_std.clamp_(max=math.log(max_std))
        return float(log_std.detach().exp().mean())

    def set_gail_lr(self, lr: float) -> None:
        if self.gail is not None:
            self.gail.set_lr(lr)

    def warm_start(self) -> dict[str, float]:
        """Behaviour cloning from the task's demos (config.bc.steps > 0); bumps the version."""
        bc = self.config.bc
        picked = self.config.single_policy or self.task in bc.tasks
        if self.demos is None or bc.steps_for(self.task) <= 0 or not picked or self.warm_started:
            return {}
        self.warm_started, self.warm_start_update = True, self.updates
        self.critic_only_until = self.updates + self.config.ppo.critic_warmup_updates
        threads = torch.get_num_threads()
        torch.set_num_threads(bc.torch_threads or os.cpu_count() or 1)  # the workers wait for these weights
        try:
            stats = behaviour_cloning(self.policy, self.bc_demos, replace(bc, steps=bc.steps_for(self.task)), self.device,
                                      self.config.seed + self.task)
        finally:
            torch.set_num_threads(threads)
        broken = [name for name, t in self.policy.state_dict().items() if t.is_floating_point() and not torch.isfinite(t).all()]
        if broken:  # caught here, before any worker is sent weights it would refuse
            raise RuntimeError(f"task {self.task}: behaviour cloning left non-finite weights {broken[:3]} ({stats})")
        self.version += 1
        return stats

    def weights(self) -> WeightsMessage:
        return WeightsMessage(policy_version=self.version, task=self.task, arrays=self.policy.arrays())

    # ------------------------------------------------------------------ learning
    def _learning_rate(self) -> float:
        ppo = self.config.ppo
        progress = min(1.0, self.env_steps / max(1, self.config.total_env_steps))
        decay = 1.0 - progress if ppo.lr_schedule == "linear" else 1.0
        return ppo.lr * self.lr_factor * max(decay, 0.02)

    def _rewards(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, dict[str, float]]:
        """(mixed per-step rewards, terminal bootstrap values, stats) under the current stage's mix."""
        mix = self.mix
        env = mix.env_scale * (mix.env * batch.rewards + mix.next_task * batch.next_task_rewards)
        terminal = torch.zeros_like(env)
        stats = {"reward/env": float(batch.rewards.mean()), "reward/next_task": float(batch.next_task_rewards.sum())}
        if mix.gail <= 0 or self.gail is None:
            return env, terminal, stats
        stats.update(self.gail.update(batch.obs, batch.actions, batch.terminated, batch.success))
        gail, absorbing = self.gail.rewards(batch.obs, batch.actions)
        absorbing_value = torch.where(batch.success, absorbing[0], absorbing[1]) * self.config.absorbing_horizon
        terminal = torch.where(batch.terminated, mix.gail * absorbing_value, terminal)
        stats.update({"reward/gail": float(gail.mean()), "reward/gail_absorbing_success": float(absorbing[0]),
                      "reward/gail_absorbing_failure": float(absorbing[1])})
        return env + mix.gail * gail, terminal, stats

    def update(self, chunks: list[TrajectoryChunk]) -> dict[str, float]:
        """One PPO (+ discriminator) update on a batch of this task's chunks; bumps the version."""
        batch = Batch.from_chunks(chunks, self.device)
        rewards, terminal_values, stats = self._rewards(batch)
        ppo = self.config.ppo
        values, truncation_values, last_value = batch.values, batch.truncation_values, batch.last_value
        if ppo.normalize_values:  # the stored values are standardised: back to returns for GAE
            denormalize = self.policy.denormalize_values
            values, truncation_values, last_value = denormalize(values), denormalize(truncation_values), denormalize(last_value)
        advantages, returns = compute_gae(rewards, values, batch.terminated, batch.truncated, truncation_values,
                                          last_value, ppo.gamma, ppo.gae_lambda, terminal_values=terminal_values)
        stats["ppo/explained_variance"] = _explained_variance(values, returns)
        stats.update(_ending_values(values, batch))
        if ppo.normalize_values:
            self.policy.value_norm.update(returns.reshape(-1, 1))
            targets = self.policy.normalize_returns(returns)
        else:
            targets = returns
        lr = self._learning_rate()
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        since_bc = None if self.warm_start_update is None else self.updates - self.warm_start_update
        if self.updates < self.critic_only_until:
            stats.update(self._critic_epochs(batch, targets))
        else:
            demo_weight = 0.0
            if since_bc is not None and self.demos is not None and self.demo_term:
                bc = self.config.bc
                demo_weight = bc.demo_loss_weight * bc.demo_loss_decay ** max(0, since_bc - ppo.critic_warmup_updates)
            stats.update(self._ppo_epochs(batch, advantages, targets, demo_weight))
        if not (self.warm_started and self.config.bc.freeze_obs_norm):
            self.policy.update_obs_norm(batch.obs)  # for the next version: the batch was acted with the old one
        self.env_steps += batch.steps
        self.updates += 1
        self.version += 1
        stats.update({"ppo/lr": lr, "policy/log_std": float(self.policy.log_std.detach().mean()), "reward/mixed": float(rewards.mean())})
        if self.demos is not None:
            stats["policy/demo_action_error"] = action_error(self.policy, self._demo_probe, self.device)
        if self.curriculum is not None:
            stats.update(self.curriculum.stats())
        return stats

    def _ppo_epochs(self, batch: Batch, advantages: torch.Tensor, returns: torch.Tensor,
                    demo_weight: float = 0.0) -> dict[str, float]:
        ppo = self.config.ppo
        loss_config = PPOLossConfig(clip=ppo.clip, value_coef=ppo.value_coef, entropy_coef=ppo.entropy_coef)
        totals: dict[str, float] = {}
        steps, stopped = 0, False
        for envs in self._minibatches(batch):
            mean, value, _ = self.policy(batch.obs[:, envs], batch.episode_starts[:, envs],
                                         (batch.h0[:, envs], batch.c0[:, envs]))
            dist = self.policy.distribution(mean)
            loss = ppo_loss(dist.log_prob(batch.actions[:, envs]).sum(-1), batch.logprobs[:, envs],
                            advantages[:, envs], value, returns[:, envs], dist.entropy().sum(-1), loss_config)
            if ppo.target_kl is not None and float(loss.approx_kl) > 1.5 * ppo.target_kl:
                stopped = True  # this minibatch already strays too far from the acting policy: stop before stepping
                break
            total, parts = loss.total, {"policy_loss": loss.policy, "value_loss": loss.value, "entropy": loss.entropy,
                                        "clip_fraction": loss.clip_fraction, "approx_kl": loss.approx_kl}
            if demo_weight > 0:
                parts["demo_loss"] = demo_loss(self.policy, self.bc_demos, self._demo_windows, self._demo_rng,
                                               self.config.bc, self.device)
                total = total + demo_weight * parts["demo_loss"]
            parts["grad_norm"] = self._step(self.optimizer, total, self.policy.parameters())
            _accumulate(totals, parts)
            steps += 1
        stats = {f"ppo/{name}": total / max(steps, 1) for name, total in totals.items()}
        stats.update({"ppo/minibatch_steps": float(steps), "ppo/kl_stopped": float(stopped)})
        return stats | ({"ppo/demo_weight": demo_weight} if demo_weight > 0 else {})

    def _critic_epochs(self, batch: Batch, returns: torch.Tensor) -> dict[str, float]:
        """Value-head-only epochs on the frozen features: the actor does not move."""
        totals: dict[str, float] = {}
        for envs in self._minibatches(batch):
            with torch.no_grad():
                features, _ = self.policy.features(batch.obs[:, envs], batch.episode_starts[:, envs],
                                                   (batch.h0[:, envs], batch.c0[:, envs]))
            value = self.policy.value_head(features).squeeze(-1)
            loss = 0.5 * (returns[:, envs] - value).pow(2).mean()
            self._step(self._critic_optimizer, loss, self.policy.value_head.parameters())
            _accumulate(totals, {"value_loss": loss})
        ppo = self.config.ppo
        return {f"ppo/{name}": total / (ppo.epochs * ppo.minibatches) for name, total in totals.items()} | {
            "ppo/critic_warmup": 1.0}

    def _minibatches(self, batch: Batch):
        """Env columns of each minibatch, `epochs` passes over the batch (chunks stay whole)."""
        ppo = self.config.ppo
        for _ in range(ppo.epochs):
            yield from torch.randperm(batch.obs.shape[1]).chunk(ppo.minibatches)

    def _step(self, optimizer: torch.optim.Optimizer, loss: torch.Tensor, parameters) -> torch.Tensor:
        optimizer.zero_grad()
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(list(parameters), self.config.ppo.max_grad_norm)
        optimizer.step()
        return grad_norm

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {"policy": self.policy.state_dict(), "optimizer": self.optimizer.state_dict(),
                "gail": self.gail.state_dict() if self.gail else None, "mix": asdict(self.mix),
                "warm_started": self.warm_started, "warm_start_update": self.warm_start_update,
                "critic_only_until": self.critic_only_until, "demo_term": self.demo_term,
                "critic_optimizer": self._critic_optimizer.state_dict(), "version": self.version,
                "env_steps": self.env_steps, "updates": self.updates, "lr_factor": self.lr_factor,
                "curriculum": self.curriculum.state_dict() if self.curriculum else None}

    def load_state_dict(self, state: dict) -> None:
        self.policy.load_state_dict(state["policy"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.gail is not None and state["gail"] is not None:
            self.gail.load_state_dict(state["gail"])
        self.mix = RewardMix(**state["mix"])
        self.version, self.warm_started = state["version"], state["warm_started"]
        self.env_steps, self.updates = state["env_steps"], state["updates"]
        self.warm_start_update = state.get("warm_start_update")  # absent in checkpoints before it existed
        self.critic_only_until = state.get("critic_only_until", 0)
        self.demo_term = state.get("demo_term", True)
        self.lr_factor = state.get("lr_factor", 1.0)
        if "critic_optimizer" in state:
            self._critic_optimizer.load_state_dict(state["critic_optimizer"])
        if self.curriculum is not None and state.get("curriculum"):
            self.curriculum.load_state_dict(state["curriculum"])


def _accumulate(totals: dict[str, float], parts: dict[str, torch.Tensor]) -> None:
    for name, value in parts.items():
        totals[name] = totals.get(name, 0.0) + float(value.detach())


def _ending_values(values: torch.Tensor, batch: Batch) -> dict[str, float]:
    """The critic's value at the last step of episodes that succeeded and of those cut by the time
    limit: finishing must be worth more than hovering until the timeout, or the policy learns to hover."""
    out = {}
    for name, mask in (("success", batch.terminated & batch.success), ("timeout", batch.truncated)):
        if bool(mask.any()):
            out[f"value/at_{name}"] = float(values[mask].mean())
    return out


def _explained_variance(values: torch.Tensor, returns: torch.Tensor) -> float:
    var = returns.var()
    return float(1 - (returns - values).var() / var) if var > 0 else 0.0
