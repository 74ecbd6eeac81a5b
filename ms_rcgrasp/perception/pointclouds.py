"""World-frame point clouds from the envs' depth camera, on demand.

The envs' `pointcloud` observation mode renders every step; the teleop client and the perceived
target pose want a cloud only now and then (at an episode's start, every so often while recording)
while the env steps in `state` mode, so this captures the fixed depth camera directly and uses
ManiSkill's own `sensor_data_to_pointcloud` for the camera-to-world conversion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from mani_skill.envs.utils.observations import sensor_data_to_pointcloud

from .config import CAMERA


@dataclass(frozen=True)
class CameraCloud:
    """What one depth camera saw in one env, background dropped, in the world frame."""

    points: np.ndarray
    """[N, 3] float64 positions, m"""
    segmentation: np.ndarray
    """[N] int per-scene actor/link id of each point (ManiSkill's `per_scene_id`)"""
    camera_position: np.ndarray
    """[3] the camera's optical centre: what is visible is judged from here"""

    @classmethod
    def from_observation(cls, obs: dict, camera: str = CAMERA, env_index: int = 0) -> CameraCloud:
        """The cloud of a ManiSkill `pointcloud` observation (`obs_mode="pointcloud"`) of an env with
        one depth camera, `camera`, whose pose gives the viewpoint (ManiSkill fuses every camera
        into one cloud without saying which point came from which: for `depth_cameras=2` use
        `capture_views`)."""
        cloud = obs["pointcloud"]
        xyzw = _numpy(cloud["xyzw"][env_index])
        segmentation = _numpy(cloud["segmentation"][env_index]).reshape(-1).astype(np.int64)
        eye = _numpy(obs["sensor_param"][camera]["cam2world_gl"][env_index])[:3, 3].astype(np.float64)
        seen = xyzw[:, 3] > 0
        return cls(xyzw[seen, :3].astype(np.float64), segmentation[seen], eye)

    def without(self, ids) -> CameraCloud:
        """The cloud minus the points of the given segmentation ids (e.g. to hide an object)."""
        keep = ~np.isin(self.segmentation, list(ids))
        return CameraCloud(self.points[keep], self.segmentation[keep], self.camera_position)


def capture_camera_clouds(env, camera: str = CAMERA) -> list[CameraCloud]:
    """Render `camera` now and return every env's cloud with segmentation ids.

    Objects the env hides from its observations (the grasp marker) are hidden here too, as
    ManiSkill's own sensor observation does.
    """
    raw = env.unwrapped
    sensor = raw._sensors[camera]
    for obj in raw._hidden_objects:
        obj.hide_visual()
    try:
        raw.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        sensor.capture()
        images = sensor.get_obs(rgb=False, depth=False, position=True, segmentation=True)
    finally:
        for obj in raw._hidden_objects:
            obj.show_visual()
    params = sensor.get_params()
    observation = dict(sensor_data={camera: images}, sensor_param={camera: params})
    cloud = sensor_data_to_pointcloud(observation, {camera: sensor})["pointcloud"]
    xyzw = cloud["xyzw"].cpu().numpy()
    segmentation = cloud["segmentation"][..., 0].cpu().numpy().astype(np.int64)
    eyes = params["cam2world_gl"][:, :3, 3].cpu().numpy().astype(np.float64)
    seen = xyzw[..., 3] > 0
    return [CameraCloud(xyzw[i, seen[i], :3].astype(np.float64), segmentation[i, seen[i]], eyes[i])
            for i in range(len(xyzw))]


def capture_camera_cloud(env, camera: str = CAMERA, env_index: int = 0) -> CameraCloud:
    """Env `env_index`'s cloud (see `capture_camera_clouds`)."""
    return capture_camera_clouds(env, camera)[env_index]


def capture_views(env, cameras: tuple[str, ...] = (CAMERA,)) -> list[list[CameraCloud]]:
    """Every env's clouds from each of `cameras` ([env][camera]), each in the world frame with its
    own viewpoint: the estimator fuses them (`CupPoseEstimator.estimate` takes the list)."""
    per_camera = [capture_camera_clouds(env, camera) for camera in cameras]
    return [list(views) for views in zip(*per_camera)]


def _numpy(x) -> np.ndarray:
    return x.cpu().numpy() if hasattr(x, "cpu") else np.asarray(x)


def downsample(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """[M, 3] float32: one point per occupied voxel of `voxel_size` m (0: unchanged)."""
    if voxel_size > 0 and len(points):
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
        points = np.asarray(cloud.voxel_down_sample(voxel_size).points)
    return np.asarray(points, dtype=np.float32)
