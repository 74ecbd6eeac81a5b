"""The perceived target: what the state's target entry shows when the envs run on estimated poses.

With `target_source="perceived"` an RCGrasp env fills the 63-dim state's target frame (columns
56-62) from `CupPoseEstimator` on its depth camera instead of the simulator's cup pose. Rewards,
success tests and every other observation keep the simulator's truth: the option changes what the
policy is told, not the task.

Per env the entry holds the latest confident estimate of the current episode. Before there is one
(the estimator said "no estimate": yaw ambiguous, occluded, empty view) it holds the workspace
prior, the centre of the cup's spawn region with the handle toward the robot, and
`info["target_estimated"]` is False, so nothing downstream mistakes the prior for a measurement.
"""

from __future__ import annotations

import numpy as np
import sapien
import torch
from mani_skill.utils.structs.pose import Pose
from scipy.spatial.transform import Rotation

from .config import PerceptionConfig
from .estimator import CupPoseEstimator
from .pointclouds import capture_views
from .tracker import CupTracker


class PerceivedTarget:
    def __init__(self, config: PerceptionConfig, prior: np.ndarray, num_envs: int):
        self.config = config
        self.estimator = CupPoseEstimator(config.estimator)
        self.trackers = [CupTracker(self.estimator) for _ in range(num_envs)]
        """per env: with `config.tracking`, estimates after the first start from the last confident one"""
        self.prior = np.asarray(prior, dtype=np.float64)
        self.pose = np.repeat(self.prior[None], num_envs, axis=0)
        """[B, 4, 4] world pose each env's target entry shows"""
        self.estimated = np.zeros(num_envs, dtype=bool)
        self.confidence = np.zeros(num_envs)
        """confidence of each env's latest estimate, confident or not"""
        self._as_pose: Pose | None = None

    def reset(self, env_idx: torch.Tensor) -> None:
        idx = env_idx.cpu().numpy()
        self.pose[idx] = self.prior
        self.estimated[idx] = False
        self.confidence[idx] = 0.0
        for i in idx.tolist():
            self.trackers[i].reset()
        self._as_pose = None

    def update(self, env, env_idx: torch.Tensor) -> None:
        """Capture the cameras and estimate the cup's pose in the envs `env_idx`."""
        views = capture_views(env, self.config.cameras)
        for i in env_idx.cpu().numpy().tolist():
            cup_id = env.cup._objs[i].per_scene_id if self.config.use_segmentation else None
            if self.config.tracking:
                estimate = self.trackers[i].estimate(views[i], cup_id)
            else:
                estimate = self.estimator.estimate(views[i], cup_id)
            self.confidence[i] = estimate.confidence
            if estimate.ok:
                self.pose[i] = estimate.pose
                self.estimated[i] = True
        self._as_pose = None

    def info(self, device) -> dict[str, torch.Tensor]:
        """The env's info entries: whether each env's target entry is an estimate (not the prior)
        and the confidence of its latest estimate."""
        return dict(target_estimated=torch.as_tensor(self.estimated, device=device),
                    target_confidence=torch.as_tensor(self.confidence, dtype=torch.float32, device=device))

    def as_pose(self, device) -> Pose:
        """The target poses as a batched ManiSkill `Pose`: built once per change, read every step."""
        if self._as_pose is None:
            self._as_pose = Pose.create([sapien.Pose(matrix.astype(np.float32)) for matrix in self.pose], device=device)
        return self._as_pose


def workspace_prior(cup_center: tuple[float, float], yaw: float) -> np.ndarray:
    """The cup upright on the table at `cup_center` with yaw `yaw`: what is assumed before an estimate."""
    prior = np.eye(4)
    prior[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
    prior[:2, 3] = cup_center
    return prior
