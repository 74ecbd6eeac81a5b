"""The IK hint: the joint velocities the continuous Jacobian IK would command toward the task's
goal pose, computed from the 63-dim pose state inside the policy network.

The demonstrations are the teleop client's IK following an operator's hand (`ms_rcgrasp.ik`), so
an action is J#(q) times a small pose error: linear in the error, but through a pseudo-inverse
that depends on the arm's configuration. From 50 demos an LSTM does not learn that map well
enough to land within Task 1's 1.5 cm and 10 degrees (docs/learning.md). The pose state holds
everything the map needs: each arm link's frame, whose origin lies on its joint axis, gives the
joint's axis and position, so the geometric Jacobian is exact, and the cup's pose composed with
the grasp gives the goal. The hint is the same damped least-squares step as `ms_rcgrasp.ik`, on
an error clamped to about what the operator's hand leads the TCP by, so a demo's action and the
hint at its state are close; the policy still learns what to do with it (and where the operator
did something else: pauses, overshoot, Task 3's closing).
"""

from __future__ import annotations

import numpy as np
import torch
from mani_skill.utils.geometry.rotation_conversions import matrix_to_quaternion, quaternion_multiply
from torch import nn

from ...agents.rcgrasp_arm import ARM_VELOCITY_LIMITS, HAND_AXES, RCGraspArm
from ...ik import IKConfig, ik_velocity
from ...kinematics import UrdfChain
from ...objects.cup import CupSpec, grasp_frame
from ...paths import ARM_URDF
from ...rotations import conjugate, rotate, rotate_vectors
from ...tasks.pose_state import ARM_FRAME_LINKS, FRAME_DIM, POSE_STATE_DIM, canonical_quaternion, frame_slice

IK_HINT_DIM = 6
IK_HINT_GOALS = ("pregrasp", "grasp")
HINT_IK = IKConfig(max_linear_error=0.01, max_angular_error=0.06)
"""the error is clamped near the operator's lead (its hand moves 2.2 mm and 1.4 degrees per step
and the IK closes 40% of the gap per step: about 5 mm and 3.5 degrees), so far from the goal the
hint's size is a demo action's, not the velocity limit"""

_TCP, _TARGET = frame_slice("tcp"), frame_slice("target")
_HALF_TURN_Z = (0.0, 0.0, 0.0, 1.0)  # wxyz: the gripper's symmetry about its pointing axis


class IKHint(nn.Module):
    """[..., 63] pose state -> [..., 6]: IK joint velocities toward the goal, in action units."""

    def __init__(self, spec: CupSpec, goal: str, ik: IKConfig = HINT_IK):
        super().__init__()
        if goal not in IK_HINT_GOALS:
            raise ValueError(f"IK hint goal must be one of {IK_HINT_GOALS}, got {goal!r}")
        self.ik, self.spec = ik, spec
        self.back = spec.pregrasp_distance if goal == "pregrasp" else 0.0
        axes = [j.axis for j in UrdfChain(ARM_URDF, "tcp").active_joints[: len(ARM_FRAME_LINKS)]]
        local = torch.as_tensor(spec.grasp_rotation, dtype=torch.float32)
        grasp_q = matrix_to_quaternion(local)
        flipped_q = quaternion_multiply(grasp_q, torch.tensor(_HALF_TURN_Z))
        scale = ARM_VELOCITY_LIMITS * RCGraspArm.velocity_action_fraction
        # not persistent: robot and grasp constants, not learned and not shipped with weights
        for name, value in (("axes", np.stack(axes)), ("hand_axes", HAND_AXES),
                            ("grasp_q", torch.stack([grasp_q, flipped_q])), ("action_scale", scale)):
            self.register_buffer(name, torch.as_tensor(value, dtype=torch.float32), persistent=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.shape[-1] != POSE_STATE_DIM:
            raise ValueError(f"the IK hint needs the {POSE_STATE_DIM}-dim pose state, got {obs.shape[-1]} dims")
        error = self.pose_error(obs)
        return self.action(jacobian(obs, self.axes), error)

    def goal(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The goal's position and wxyz quaternion (base frame), of the two equivalent grasps the
        one nearer the hand in roll, as `objects.cup.nearest_equivalent_grasp` picks."""
        cup_p, cup_q = obs[..., _TARGET][..., :3], obs[..., _TARGET][..., 3:]
        point, approach, closing = grasp_frame(cup_p, cup_q, self.spec)
        hand_y = rotate_vectors(obs[..., _TCP][..., 3:], self.hand_axes)[..., 0, :]
        candidates = quaternion_multiply(cup_q[..., None, :], self.grasp_q.expand(*cup_q.shape[:-1], 2, 4))
        q = torch.where((closing * hand_y).sum(-1, keepdim=True) >= 0, candidates[..., 0, :], candidates[..., 1, :])
        return point - self.back * approach, q

    def pose_error(self, obs: torch.Tensor) -> torch.Tensor:
        return pose_error(obs[..., _TCP], *self.goal(obs))

    def action(self, jac: torch.Tensor, error: torch.Tensor) -> torch.Tensor:
        return ik_action(jac, error, self.ik, self.action_scale)


def pose_error(tcp: torch.Tensor, goal_p: torch.Tensor, goal_q: torch.Tensor) -> torch.Tensor:
    """[..., 6] = [dp; rotation vector of goal * tcp^-1] from a TCP pose [..., 7] (p, wxyz) to the
    goal's position and quaternion: `ms_rcgrasp.ik.pose_error`, batched."""
    q = canonical_quaternion(quaternion_multiply(goal_q, conjugate(tcp[..., 3:])))
    norm = q[..., 1:].norm(dim=-1, keepdim=True)
    angle_per_norm = torch.where(norm > 1e-7, 2.0 * torch.atan2(norm, q[..., :1]) / norm.clamp(min=1e-7), 2.0)
    return torch.cat([goal_p - tcp[..., :3], angle_per_norm * q[..., 1:]], dim=-1)


def ik_action(jac: torch.Tensor, error: torch.Tensor, ik: IKConfig, action_scale: torch.Tensor) -> torch.Tensor:
    """`ms_rcgrasp.ik.ik_velocity` on the batch (in float64, as the teleop client computes it),
    divided by the velocity controller's scale: the demos' own action at these states."""
    scale = action_scale.detach().cpu().double().numpy()
    qdot = ik_velocity(jac.detach().cpu().double().numpy(), error.detach().cpu().double().numpy(), scale, ik)
    return torch.as_tensor(qdot / scale, dtype=jac.dtype, device=jac.device)


def jacobian(obs: torch.Tensor, axes: torch.Tensor) -> torch.Tensor:
    """[..., 6, 6] geometric TCP Jacobian [v; w] (base frame) from the pose state: joint i's axis
    is its child link's local `axes[i]` rotated into the base frame, its origin that link's."""
    links = obs[..., : FRAME_DIM * len(ARM_FRAME_LINKS)].reshape(*obs.shape[:-1], len(ARM_FRAME_LINKS), FRAME_DIM)
    axis = rotate(links[..., 3:], axes.expand(*links.shape[:-1], 3))
    tcp_p = obs[..., _TCP][..., None, :3]
    linear = torch.linalg.cross(axis, tcp_p - links[..., :3], dim=-1)
    return torch.cat([linear, axis], dim=-1).transpose(-1, -2)
