"""Continuous Jacobian inverse kinematics: the paper's  dtheta = J# dq  with dq clamped.

One control step of `JacobianIK` maps the TCP's pose error to joint velocities: the error is
clamped in translation and rotation (the paper's constraint that keeps an operator's large jumps
from swinging the joints), turned into a desired twist, mapped through a damped least-squares
pseudo-inverse of the simulator's analytic TCP Jacobian (SAPIEN's Pinocchio model, no finite
differences), and finally scaled down uniformly so no joint exceeds its velocity limit. The math
lives in pure functions so it is testable without a simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class IKConfig:
    """Gains and clamps of the damped-least-squares IK: one twist per control step, bounded so a
    far target moves the hand at a steady pace instead of a jump."""

    max_linear_error: float = 0.05
    """clamp on the translation part of dq, m"""
    max_angular_error: float = 0.35
    """clamp on the rotation part of dq, rad"""
    gain: float = 8.0
    """desired twist = gain * clamped error, 1/s: the error decays with time constant 1/gain"""
    damping: float = 0.02
    """damped least squares: lambda applied in full at singularities (sigma_min -> 0)"""
    singular_threshold: float = 0.05
    """below this smallest singular value of J the damping fades in"""


def pose_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """6-vector [dp; dphi] taking the 4x4 pose `current` to `target`, both in one frame, for one
    pair or a batch ([..., 4, 4] each, giving [..., 6], in one scipy call).

    dphi is the rotation vector of target * current^-1, expressed in that same frame.
    """
    current, target = np.broadcast_arrays(np.asarray(current, dtype=np.float64), np.asarray(target, dtype=np.float64))
    dp = target[..., :3, 3] - current[..., :3, 3]
    relative = target[..., :3, :3] @ np.swapaxes(current[..., :3, :3], -1, -2)
    dphi = Rotation.from_matrix(relative.reshape(-1, 3, 3)).as_rotvec().reshape(dp.shape)
    return np.concatenate([dp, dphi], axis=-1)


def clamp_error(error: np.ndarray, config: IKConfig) -> np.ndarray:
    """Scale the translation and rotation parts [..., 6] down to their clamps, keeping their directions."""
    out = np.array(error, dtype=np.float64)
    for part, limit in ((slice(0, 3), config.max_linear_error), (slice(3, 6), config.max_angular_error)):
        norm = np.linalg.norm(out[..., part], axis=-1, keepdims=True)
        out[..., part] *= limit / np.maximum(norm, limit)
    return out


def damped_pseudo_inverse(jacobian: np.ndarray, config: IKConfig) -> np.ndarray:
    """J^T (J J^T + lambda^2 I)^-1 of J [..., 6, n], with lambda growing as J approaches a singularity."""
    sigma_min = np.linalg.svd(jacobian, compute_uv=False)[..., -1]
    lam2 = np.clip(1.0 - (sigma_min / config.singular_threshold) ** 2, 0.0, None) * config.damping**2
    transposed = np.swapaxes(jacobian, -1, -2)
    jjt = jacobian @ transposed
    return transposed @ np.linalg.inv(jjt + lam2[..., None, None] * np.eye(jjt.shape[-1]))


def limit_velocity(qdot: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Scale all joints by one factor so that every |qdot_i| <= limits_i (direction preserved)."""
    ratio = np.max(np.abs(qdot) / limits, axis=-1, keepdims=True)
    return np.where(ratio > 1.0, qdot / np.maximum(ratio, 1.0), qdot)


def ik_velocity(jacobian: np.ndarray, error: np.ndarray, limits: np.ndarray, config: IKConfig) -> np.ndarray:
    """Joint velocities (rad/s) that move the TCP along the clamped pose error: the one
    damped-least-squares step of the project, for one arm state (J [6, n], error [6]) or a batch
    ([..., 6, n], [..., 6]: the policy's IK hint). A step that is not finite is zero."""
    twist = config.gain * clamp_error(error, config)
    qdot = (damped_pseudo_inverse(jacobian, config) @ twist[..., None])[..., 0]
    finite = np.all(np.isfinite(qdot), axis=-1, keepdims=True)
    return limit_velocity(np.where(finite, qdot, 0.0), limits)


class ArmKinematics:
    """The arm's kinematics from SAPIEN's Pinocchio model of a ManiSkill articulation.

    Poses are in the articulation's base frame; the Jacobian is the TCP's, with its linear and
    angular parts expressed in that base frame (the frame `pose_error` works in).
    """

    def __init__(self, articulation, tcp_link_name: str = "tcp", n_arm_joints: int = 6):
        physx_art = articulation._objs[0]
        self.model = physx_art.create_pinocchio_model()
        names = [link.name for link in physx_art.get_links()]
        self.tcp_index = next(i for i, n in enumerate(names) if n.endswith(tcp_link_name))
        self.n_arm = n_arm_joints
        self.dof = physx_art.dof
        limits = np.asarray(physx_art.get_qlimits(), dtype=np.float64)
        self.lower, self.upper = limits[:, 0], limits[:, 1]

    def tcp_pose(self, qpos: np.ndarray) -> np.ndarray:
        self.model.compute_forward_kinematics(np.asarray(qpos, dtype=np.float64))
        return self.model.get_link_pose(self.tcp_index).to_transformation_matrix()

    def jacobian(self, qpos: np.ndarray) -> np.ndarray:
        """6 x n_arm Jacobian of the TCP, [v; w] in the base frame."""
        qpos = np.asarray(qpos, dtype=np.float64)
        rot = self.tcp_pose(qpos)[:3, :3]  # forward kinematics first: the Jacobian reads its frames
        local = self.model.compute_single_link_local_jacobian(qpos, self.tcp_index)[:, : self.n_arm]
        return np.vstack([rot @ local[:3], rot @ local[3:]])

    def solve(self, qpos: np.ndarray, target: np.ndarray, limits: np.ndarray, config: IKConfig = IKConfig(),
              dt: float = 0.05, iterations: int = 200, tol: tuple[float, float] = (1e-4, 1e-3)) -> tuple[np.ndarray, bool]:
        """Offline IK by integrating `ik_velocity` on the model: the same law the controller runs,
        so the configurations it finds are ones the continuous IK reaches too."""
        q = np.asarray(qpos, dtype=np.float64).copy()
        for _ in range(iterations):
            error = pose_error(self.tcp_pose(q), target)
            if np.linalg.norm(error[:3]) < tol[0] and np.linalg.norm(error[3:]) < tol[1]:
                return q, True
            q[: self.n_arm] += ik_velocity(self.jacobian(q), error, limits, config) * dt
            q = np.clip(q, self.lower, self.upper)
        error = pose_error(self.tcp_pose(q), target)
        return q, bool(np.linalg.norm(error[:3]) < tol[0] and np.linalg.norm(error[3:]) < tol[1])
