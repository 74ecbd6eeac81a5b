"""What a policy's network sees, and what (if anything) acts beside it: the pose state followed by
the derived inputs its variant enables, computed inside the network from those 63 numbers.

Learned variants add the grasp-relative features (`grasp_features.py`); helper variants add the
IK hint and may act as a residual on it (`helpers/`). The core network (`policy.py`) only sees
`PolicyInputs`: its width and an action prior to add to the mean (zero unless a residual)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from ..objects.cup import load_cup_spec
from ..tasks.pose_state import POSE_STATE_DIM
from .grasp_features import GRASP_FEATURE_DIM, GraspFeatures
from .helpers.ik_hint import IK_HINT_DIM, IKHint

if TYPE_CHECKING:
    from .policy import PolicyConfig


class PolicyInputs(nn.Module):
    """The observation followed by the derived inputs `config` enables (none: the observation)."""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        derived = config.grasp_features or config.ik_hint is not None
        if derived and config.obs_dim != POSE_STATE_DIM:
            raise ValueError(f"grasp features and the IK hint need obs_dim {POSE_STATE_DIM} (the pose state), got "
                             f"{config.obs_dim}; use TrainConfig.policy_variant 'pose63' for other observations")
        spec = load_cup_spec() if derived else None
        self.blocks = nn.ModuleList([*([GraspFeatures(spec)] if config.grasp_features else []),
                                     *([IKHint(spec, config.ik_hint)] if config.ik_hint else [])])
        self.dim = config.obs_dim + (GRASP_FEATURE_DIM if config.grasp_features else 0) + (IK_HINT_DIM if config.ik_hint else 0)
        self.residual, self.action_dim = config.hint_residual, config.action_dim

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if not self.blocks:
            return obs
        return torch.cat([obs, *(block(obs) for block in self.blocks)], dim=-1)

    def action_prior(self, inputs: torch.Tensor) -> torch.Tensor | None:
        """What the action mean adds to the network's output: the IK hint (the last input block, in
        action units) on the arm joints for a residual policy (Silver et al. 2018); else None."""
        if not self.residual:
            return None
        return nn.functional.pad(inputs[..., -IK_HINT_DIM:], (0, self.action_dim - IK_HINT_DIM))
