"""The paper's 63-dim pose state: 9 frames x (position xyz + quaternion wxyz).

This module is the one place the layout is defined (docs/observations.md quotes it):

| slot | frame                          | ManiSkill link / actor |
|------|--------------------------------|------------------------|
| 0-5  | arm joints 1-6 (child link frame, whose origin is on the joint axis) | link1 ... link6 |
| 6    | hand joint (the driven finger's frame) | left_finger |
| 7    | end effector (TCP, centre between the finger pads) | tcp |
| 8    | target (the cup, origin at its bottom centre; or the grasp frame) | cup |

Every pose is expressed in the robot base frame, so the state does not change when the whole
scene is moved. Quaternions follow ManiSkill/SAPIEN's (w, x, y, z) order and are made canonical
with w >= 0, because q and -q are the same rotation and a network should not have to learn that.

The target slot holds the cup's frame, as in the paper, or with the envs' `target_frame="grasp"`
the grasp frame (origin at the grasp point, z along the approach, y along the closing axis): one
cup's grasp is a fixed transform of its frame, but across a family of shapes only the grasp frame
tells a policy where each one is grasped.
"""

from __future__ import annotations

import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_multiply
from mani_skill.utils.structs.pose import Pose

from ..rotations import conjugate, rotate

ARM_FRAME_LINKS = ("link1", "link2", "link3", "link4", "link5", "link6")
HAND_FRAME_LINK = "left_finger"
TCP_FRAME_LINK = "tcp"
FRAME_NAMES = (*[f"joint{i}" for i in range(1, 7)], "hand_joint", "tcp", "target")
FRAME_DIM = 7
POSE_STATE_DIM = FRAME_DIM * len(FRAME_NAMES)  # 63
TARGET_FRAMES = ("cup", "grasp")


def canonical_quaternion(q: torch.Tensor) -> torch.Tensor:
    """Flip quaternions (wxyz) with negative w so each rotation has one representation."""
    return torch.where(q[..., :1] < 0, -q, q)


def pose_state(base: Pose, frames: list[Pose]) -> torch.Tensor:
    """[B, 63]: each of the nine frames relative to `base`, as (p, canonical q).

    All frames go through one batched quaternion product: nine separate `Pose` products cost
    ten times more on the CPU backend, where this runs every step.
    """
    if len(frames) != len(FRAME_NAMES):
        raise ValueError(f"pose state needs {len(FRAME_NAMES)} frames, got {len(frames)}")
    raw = torch.stack([frame.raw_pose for frame in frames], dim=1)  # [B, 9, 7]
    base_p, base_q = base.p[:, None, :], base.q[:, None, :]
    inv_q = conjugate(base_q).expand(-1, raw.shape[1], -1)
    rel_p = rotate(inv_q, raw[..., :3] - base_p)
    rel_q = canonical_quaternion(quaternion_multiply(inv_q, raw[..., 3:]))
    return torch.cat([rel_p, rel_q], dim=-1).reshape(raw.shape[0], -1)


def frame_slice(name: str) -> slice:
    """Columns of frame `name` in the 63-dim state, e.g. frame_slice('target')."""
    i = FRAME_NAMES.index(name)
    return slice(FRAME_DIM * i, FRAME_DIM * (i + 1))


def with_grasp_target(state: torch.Tensor, grasp_p: torch.Tensor, grasp_q: torch.Tensor) -> torch.Tensor:
    """[..., 63] states whose target slot is the cup's frame -> the same with the grasp frame there,
    the grasp's pose in the cup frame (`grasp_p` [..., 3], wxyz `grasp_q` [..., 4], broadcast)
    composed onto it. The envs' `target_frame="grasp"` and recorded demos go through this one routine."""
    target = frame_slice("target")
    cup_p, cup_q = state[..., target][..., :3], state[..., target][..., 3:]
    grasp_p, grasp_q = grasp_p.to(state).expand_as(cup_p), grasp_q.to(state).expand_as(cup_q)
    grasp = torch.cat([cup_p + rotate(cup_q, grasp_p), canonical_quaternion(quaternion_multiply(cup_q, grasp_q))], dim=-1)
    return torch.cat([state[..., : target.start], grasp, state[..., target.stop:]], dim=-1)
