"""Seeded scenes for the estimator: the Task 1 env's cup where the workspace puts it, captured
from the default depth camera."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest
import sapien
from transforms3d.euler import euler2quat

from ms_rcgrasp.perception.pointclouds import CameraCloud, capture_camera_cloud


@dataclass
class Scene:
    cloud: CameraCloud
    truth: np.ndarray
    """4x4 true cup pose, world frame"""
    cup_id: int


class SceneMaker:
    def __init__(self):
        self.env = gym.make("RCGrasp-FaceGraspDirection-v1", obs_mode="state", render_backend="cpu")
        self.raw = self.env.unwrapped

    def seeded(self, seed: int) -> Scene:
        self.env.reset(seed=seed)
        return self.capture()

    def at(self, x: float, y: float, yaw: float) -> Scene:
        """The cup placed by hand (world frame), yaw in radians."""
        self.env.reset(seed=0)
        self.raw.cup.set_pose(sapien.Pose(p=[x, y, 0.0005], q=euler2quat(0, 0, yaw)))
        return self.capture()

    def capture(self) -> Scene:
        truth = self.raw.cup.pose.to_transformation_matrix()[0].numpy().astype(np.float64)
        return Scene(capture_camera_cloud(self.env), truth, self.raw.cup._objs[0].per_scene_id)


@pytest.fixture(scope="module")
def scenes():
    maker = SceneMaker()
    yield maker
    maker.env.close()
