"""Seeded scenes for the estimator: the Task 1 env's cup where the workspace puts it, captured
from the default depth camera (and, for `two_camera_scenes`, from its mirror too)."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest
import sapien
from transforms3d.euler import euler2quat

from ms_rcgrasp.perception.config import CAMERAS
from ms_rcgrasp.perception.pointclouds import CameraCloud, capture_views


@dataclass
class Scene:
    cloud: CameraCloud
    truth: np.ndarray
    """4x4 true cup pose, world frame"""
    cup_id: int
    views: list[CameraCloud]
    """every camera's cloud, the default camera's first (`cloud`)"""


class SceneMaker:
    def __init__(self, depth_cameras: int = 1):
        self.env = gym.make("RCGrasp-FaceGraspDirection-v1", obs_mode="state", render_backend="cpu",
                            depth_cameras=depth_cameras)
        self.raw, self.cameras = self.env.unwrapped, CAMERAS[:depth_cameras]

    def seeded(self, seed: int) -> Scene:
        self.env.reset(seed=seed)
        return self.capture()

    def at(self, x: float, y: float, yaw: float) -> Scene:
        """The cup placed by hand (world frame), yaw in radians."""
        self.env.reset(seed=0)
        self.raw.cup.set_pose(sapien.Pose(p=[x, y, 0.0005], q=euler2quat(0, 0, yaw)))
        return self.capture()

    def moved(self, dx: float, dy: float) -> Scene:
        """The cup of the last scene shifted on the table by (dx, dy), m."""
        pose = self.raw.cup.pose
        self.raw.cup.set_pose(sapien.Pose(p=pose.p[0].numpy() + np.array([dx, dy, 0.0]), q=pose.q[0].numpy()))
        return self.capture()

    def capture(self) -> Scene:
        truth = self.raw.cup.pose.to_transformation_matrix()[0].numpy().astype(np.float64)
        views = capture_views(self.env, self.cameras)[0]
        return Scene(views[0], truth, self.raw.cup._objs[0].per_scene_id, views)


@pytest.fixture(scope="module")
def scenes():
    maker = SceneMaker()
    yield maker
    maker.env.close()


@pytest.fixture(scope="module")
def two_camera_scenes():
    maker = SceneMaker(depth_cameras=2)
    yield maker
    maker.env.close()
