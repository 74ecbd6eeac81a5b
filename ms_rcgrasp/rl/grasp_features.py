"""Grasp-relative inputs computed from the 63-dim pose state inside the policy network.

The pose state holds the TCP's and the cup's poses in the robot base frame. What an action has to
depend on is where the hand is relative to the grasp, and that is the cup's pose composed with
the predetermined grasp, a fixed transform. A network can learn the composition, but not from 50
demonstrations: a Task 1 policy cloned from them (1000 BC steps, same seed and demos) reached the
pre-grasp pose in 5 of 50 seeded episodes on the bare state and in 14 of 50 with these inputs
appended (docs/learning.md, "Task 1's grasp and the policy's inputs"). They add no information
the paper's network lacks, only a better-conditioned form of it, and being computed in the
network, every actor, BC, PPO and checkpoint agrees on them by construction.
"""

from __future__ import annotations

import torch
from torch import nn

from ..objects.cup import CupSpec, grasp_frame
from ..rotations import conjugate, rotate, rotate_vectors
from ..agents.rcgrasp_arm import HAND_AXES
from ..tasks.pose_state import POSE_STATE_DIM, frame_slice

GRASP_FEATURE_DIM = 15
"""pre-grasp point - TCP and grasp point - TCP (base frame), approach direction - hand z, closing
axis - hand y (sign-matched: the gripper is symmetric), pre-grasp point - TCP in the TCP frame"""

_TCP, _TARGET = frame_slice("tcp"), frame_slice("target")


class GraspFeatures(nn.Module):
    """[..., 63] pose state -> [..., 15]: the grasp-relative features."""

    def __init__(self, spec: CupSpec):
        super().__init__()
        self.spec = spec
        # not persistent: the hand's axes are the robot's, not something a policy learns or ships
        self.register_buffer("hand_axes", torch.as_tensor(HAND_AXES, dtype=torch.float32), persistent=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.shape[-1] != POSE_STATE_DIM:
            raise ValueError(f"grasp features need the {POSE_STATE_DIM}-dim pose state, got {obs.shape[-1]} dims")
        tcp, target = obs[..., _TCP], obs[..., _TARGET]
        tcp_p, tcp_q = tcp[..., :3], tcp[..., 3:]
        grasp, approach, closing = grasp_frame(target[..., :3], target[..., 3:], self.spec)
        pregrasp = grasp - self.spec.pregrasp_distance * approach
        hand_y, hand_z = rotate_vectors(tcp_q, self.hand_axes).unbind(-2)
        sign = torch.where((closing * hand_y).sum(-1, keepdim=True) >= 0, 1.0, -1.0)
        to_pregrasp = pregrasp - tcp_p
        return torch.cat([to_pregrasp, grasp - tcp_p, approach - hand_z, sign * closing - hand_y,
                          rotate(conjugate(tcp_q), to_pregrasp)], dim=-1)
