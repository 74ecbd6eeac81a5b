"""What a policy's network sees, and what (if anything) acts beside it: the pose state followed by
the derived inputs its variant enables, computed inside the network from those 63 numbers.

Learned variants add the grasp-relative features (`grasp_features.py`) and may give the state's
rotations as matrix columns; helper variants add the IK hint and may act as a residual on it
(`helpers/`). The core network (`policy.py`) only sees `PolicyInputs`: its width and an action
prior to add to the mean (zero unless a residual)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from ..objects.cup import grasp_at_origin, load_cup_spec
from ..rotations import rotation_6d
from ..tasks.pose_state import FRAME_DIM, FRAME_NAMES, POSE_STATE_DIM
from .grasp_features import GRASP_FEATURE_DIM, GraspFeatures
from .helpers.ik_hint import IK_HINT_DIM, IKHint

if TYPE_CHECKING:
    from .policy import PolicyConfig


ROTATION_6D_STATE_DIM = len(FRAME_NAMES) * (3 + 6)


def pose_state_6d(obs: torch.Tensor) -> torch.Tensor:
    """[..., 63] pose state -> [..., 81]: each frame's position, then its rotation's two matrix
    columns. The state's canonical quaternions (w >= 0) jump sign where w crosses 0, for the cup
    at a yaw of 180 degrees, the middle of its start distribution."""
    frames = obs.reshape(*obs.shape[:-1], len(FRAME_NAMES), FRAME_DIM)
    return torch.cat([frames[..., :3], rotation_6d(frames[..., 3:])], dim=-1).flatten(-2)


class PolicyInputs(nn.Module):
    """The observation followed by the derived inputs `config` enables (none: the observation)."""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        derived = config.grasp_features or config.ik_hint is not None
        if (derived or config.rotation_6d) and config.obs_dim != POSE_STATE_DIM:
            raise ValueError(f"grasp features, rotation matrices and the IK hint need obs_dim {POSE_STATE_DIM} (the pose "
                             f"state), got {config.obs_dim}; use TrainConfig.policy_variant 'pose63' for other observations")
        spec = None
        if derived:  # the grasp the inputs compose with the target slot: none left to compose with the grasp frame
            spec = load_cup_spec() if config.target_frame == "cup" else grasp_at_origin(load_cup_spec())
        self.blocks = nn.ModuleList([*([GraspFeatures(spec)] if config.grasp_features else []),
                                     *([IKHint(spec, config.ik_hint)] if config.ik_hint else [])])
        self.rotation_6d = config.rotation_6d
        state_dim = ROTATION_6D_STATE_DIM if config.rotation_6d else config.obs_dim
        self.dim = state_dim + (GRASP_FEATURE_DIM if config.grasp_features else 0) + (IK_HINT_DIM if config.ik_hint else 0)
        self.residual, self.action_dim = config.hint_residual, config.action_dim

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        state = pose_state_6d(obs) if self.rotation_6d else obs
        if not self.blocks:
            return state
        return torch.cat([state, *(block(obs) for block in self.blocks)], dim=-1)

    def action_prior(self, inputs: torch.Tensor) -> torch.Tensor | None:
        """What the action mean adds to the network's output: the IK hint (the last input block, in
        action units) on the arm joints for a residual policy (Silver et al. 2018); else None."""
        if not self.residual:
            return None
        return nn.functional.pad(inputs[..., -IK_HINT_DIM:], (0, self.action_dim - IK_HINT_DIM))
