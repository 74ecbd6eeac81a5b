"""The paper's network: observation -> 3 LSTM layers of 256 -> action (Gaussian) and value heads.

Observations (the pose state, followed by what the policy variant derives from it,
`policy_inputs.py`) are normalised by running statistics that travel with the weights. Hidden states are reset where an observation starts an
episode (`episode_starts`), inside a sequence too, so BPTT over stored chunks matches what the
acting policy saw; CleanRL's `ppo_atari_lstm` does the same.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.distributions import Normal

from ..tasks.pose_state import TARGET_FRAMES
from .policy_inputs import PolicyInputs


_HALF_LOG_2PI = 0.5 * float(np.log(2 * np.pi))


@dataclass(frozen=True)
class PolicyConfig:
    """The paper's network: `layers` LSTM layers of `hidden` units over the task state, a Gaussian head."""

    obs_dim: int = 63
    """the task state's size: the paper's 63-dim pose state (derived inputs are appended to it)"""
    action_dim: int = 7
    """six arm joint velocities and the gripper command"""
    hidden: int = 256
    layers: int = 3
    init_log_std: float = -0.5
    """the Gaussian head's starting log-std, before BC fits it to the demos"""
    obs_clip: float = 10.0
    """normalised inputs are clipped to +-this many stds, so a state unlike the demos' stays bounded"""
    obs_min_std: float = 0.01
    """floor of the input normaliser's std, so an input the demos hold nearly constant does not
    turn a small deviation at a new start into a clipped many-sigma input"""
    grasp_features: bool = False
    """append the grasp-relative features (`GraspFeatures`) to the 63-dim pose state before the
    LSTM; which tasks' policies get them is their `TrainConfig.policy_variant`'s"""
    ik_hint: str | None = None
    """append the IK hint (`IKHint`: the Jacobian IK's joint velocities toward the goal) with this
    goal, 'pregrasp' or 'grasp'; None: no hint. Set per task by `TrainConfig.policy_variant`"""
    rotation_6d: bool = False
    """the pose state's nine quaternions enter the network as `rotations.rotation_6d` (continuous)
    instead of as they are; which tasks' policies get it is their `TrainConfig.policy_variant`'s"""
    target_frame: str = "cup"
    """what the pose state's target slot holds (the env's `target_frame`, set from the training
    env's by `TrainConfig.policy_for`): derived inputs compose the cup frame with the default cup's
    grasp, or take the grasp frame as it is"""
    hint_residual: bool = False
    """add the IK hint to the action mean's arm joints, so the network learns a correction to the
    IK controller (residual policy learning, Silver et al. 2018) instead of reproducing it
    (docs/learning.md). Needs `ik_hint`; set per task by `TrainConfig.policy_variant`"""

    def __post_init__(self):
        if self.hint_residual and not self.ik_hint:
            raise ValueError("hint_residual needs an IK hint (ik_hint 'pregrasp' or 'grasp')")
        if self.target_frame not in TARGET_FRAMES:
            raise ValueError(f"target_frame must be one of {TARGET_FRAMES}, got {self.target_frame!r}")


class RunningNorm(nn.Module):
    """Running mean / variance (Chan's parallel update), stored as buffers so they checkpoint."""

    def __init__(self, dim: int, clip: float, min_std: float = 0.0):
        super().__init__()
        self.clip, self.min_var = clip, min_std**2
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.tensor([1e-4]))  # 1-d: safetensors has no 0-d arrays

    @torch.no_grad()
    def reset(self) -> None:
        """Forget the statistics: the next `update` alone defines them."""
        self.mean.zero_()
        self.var.fill_(1.0)
        self.count.fill_(1e-4)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, x.shape[-1])
        batch_mean, batch_var, n = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        delta, total = batch_mean - self.mean, self.count + n
        self.mean += delta * n / total
        self.var = (self.var * self.count + batch_var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.clamp((x - self.mean) / torch.sqrt(self.var.clamp(min=self.min_var) + 1e-8), -self.clip, self.clip)


class RecurrentPolicy(nn.Module):
    def __init__(self, config: PolicyConfig = PolicyConfig()):
        super().__init__()
        self.config = config
        self.inputs = PolicyInputs(config)
        self.obs_norm = RunningNorm(self.inputs.dim, config.obs_clip, config.obs_min_std)
        self.value_norm = RunningNorm(1, clip=float("inf"))
        """statistics of the returns the value head learns (standardised); see `value_scale`"""
        self.lstm = nn.LSTM(self.inputs.dim, config.hidden, num_layers=config.layers)
        self.mean_head = nn.Linear(config.hidden, config.action_dim)
        self.value_head = nn.Linear(config.hidden, 1)
        self.log_std = nn.Parameter(torch.full((config.action_dim,), config.init_log_std))
        nn.init.orthogonal_(self.mean_head.weight, 0.01)
        nn.init.zeros_(self.mean_head.bias)
        nn.init.orthogonal_(self.value_head.weight, 1.0)
        nn.init.zeros_(self.value_head.bias)

    def initial_state(self, batch: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        shape = (self.config.layers, batch, self.config.hidden)
        device = self.log_std.device
        return torch.zeros(shape, device=device), torch.zeros(shape, device=device)

    def forward(self, obs: torch.Tensor, episode_starts: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]):
        """obs [T, B, D], episode_starts [T, B] -> (action mean [T, B, A], value [T, B], final state)."""
        inputs = self.inputs(obs)
        features, state = self._features(inputs, episode_starts, state)
        return self._mean(features, inputs), self.value_head(features).squeeze(-1), state

    def _mean(self, features: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
        """The action mean: the head's output, plus the inputs' action prior where a helper has one."""
        mean = self.mean_head(features)
        prior = self.inputs.action_prior(inputs)
        return mean if prior is None else mean + prior

    def features(self, obs: torch.Tensor, episode_starts: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]):
        """The last LSTM layer's output [T, B, H] and the final state."""
        return self._features(self.inputs(obs), episode_starts, state)

    def _features(self, inputs: torch.Tensor, episode_starts: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]):
        """The state is zeroed before every step whose observation starts an episode. The LSTM runs
        over the spans between such steps in one call each (not step by step): episodes are much
        longer than chunks, so a BPTT minibatch is a handful of native LSTM calls."""
        x = self.obs_norm(inputs)
        h, c = state
        any_start = episode_starts.any(dim=1)
        any_start[0] = True
        bounds = [*torch.nonzero(any_start).flatten().tolist(), x.shape[0]]
        outputs = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            keep = (1.0 - episode_starts[a].float()).view(1, -1, 1)
            out, (h, c) = self.lstm(x[a:b], (h * keep, c * keep))
            outputs.append(out)
        return torch.cat(outputs, dim=0), (h, c)

    def update_obs_norm(self, obs: torch.Tensor) -> None:
        """Fold observations [..., obs_dim] into the input normaliser's statistics."""
        self.obs_norm.update(self.inputs(obs))

    def denormalize_values(self, values: torch.Tensor) -> torch.Tensor:
        """Value-head outputs (standardised returns) -> returns."""
        return values * torch.sqrt(self.value_norm.var + 1e-8) + self.value_norm.mean

    def normalize_returns(self, returns: torch.Tensor) -> torch.Tensor:
        return (returns - self.value_norm.mean) / torch.sqrt(self.value_norm.var + 1e-8)

    def distribution(self, mean: torch.Tensor) -> Normal:
        return Normal(mean, self.log_std.exp().expand_as(mean))

    def arrays(self) -> dict[str, np.ndarray]:
        """Parameters and normaliser buffers as float32 numpy arrays: the weights message's payload."""
        return {name: t.detach().cpu().numpy().astype(np.float32) for name, t in self.state_dict().items()}

    def check_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Raise unless `arrays` fit this policy exactly: the same names and shapes, finite values
        (a foreign network or NaN weights from the network are errors before anything is loaded)."""
        own = self.state_dict()
        if set(arrays) != set(own):
            raise ValueError(f"weights do not fit this policy: missing {sorted(set(own) - set(arrays))}, "
                             f"unexpected {sorted(set(arrays) - set(own))}")
        for name, value in arrays.items():
            if tuple(value.shape) != tuple(own[name].shape):
                raise ValueError(f"weights {name!r} have shape {tuple(value.shape)}, the policy expects {tuple(own[name].shape)}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"weights {name!r} hold NaN or infinite values")

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Load `arrays()` output (checked by `check_arrays` first)."""
        self.check_arrays(arrays)
        own = self.state_dict()
        self.load_state_dict({name: torch.as_tensor(np.asarray(v)).to(own[name]) for name, v in arrays.items()})

    @torch.no_grad()
    def act(self, obs: torch.Tensor, episode_start: torch.Tensor, state, deterministic: bool = False):
        """One step for B envs: obs [B, D] -> (action [B, A], logprob [B], value [B], new state).
        The same function as `forward` on one step (the tests pin them together), computed by
        `_lstm_step`: acting is half of a worker's time, and `nn.LSTM` on a single step took 2.6x
        as long as the cell's own arithmetic on this machine's CPU."""
        inputs = self.inputs(obs)
        keep = (1.0 - episode_start.float()).view(1, -1, 1)
        features, state = self._lstm_step(self.obs_norm(inputs), (state[0] * keep, state[1] * keep))
        mean = self._mean(features, inputs)
        std = self.log_std.exp()
        action = mean if deterministic else mean + std * torch.randn_like(mean)
        logprob = (-0.5 * ((action - mean) / std) ** 2 - self.log_std - _HALF_LOG_2PI).sum(-1)  # Normal's, inlined
        return action, logprob, self.value_head(features).squeeze(-1), state

    def _lstm_step(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]):
        """`self.lstm` on one step, x [B, D] -> (last layer's output [B, H], (h, c) [L, B, H]);
        PyTorch's gate order (input, forget, cell, output)."""
        h, c = state
        hs, cs = [], []
        for layer in range(self.config.layers):
            gates = (torch.addmm(getattr(self.lstm, f"bias_ih_l{layer}"), x, getattr(self.lstm, f"weight_ih_l{layer}").t())
                     + torch.addmm(getattr(self.lstm, f"bias_hh_l{layer}"), h[layer], getattr(self.lstm, f"weight_hh_l{layer}").t()))
            i, f, g, o = gates.chunk(4, dim=-1)
            cell = torch.sigmoid(f) * c[layer] + torch.sigmoid(i) * torch.tanh(g)
            x = torch.sigmoid(o) * torch.tanh(cell)
            hs.append(x)
            cs.append(cell)
        return x, (torch.stack(hs), torch.stack(cs))
