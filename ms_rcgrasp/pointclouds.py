"""World-frame point clouds from the envs' depth camera, on demand and downsampled with open3d.

The envs' `pointcloud` observation mode renders every step; the teleop client wants a cloud only
every so often (to record at a low rate while stepping in `state` mode), so this captures the
fixed depth camera directly and uses ManiSkill's own `sensor_data_to_pointcloud` for the
camera-to-world conversion.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
from mani_skill.envs.utils.observations import sensor_data_to_pointcloud

CAMERA = "depth_camera"


def capture_point_cloud(env, voxel_size: float = 0.005, camera: str = CAMERA) -> np.ndarray:
    """[N, 3] float32 world points of everything the camera sees (background dropped), voxel-downsampled."""
    raw = env.unwrapped
    sensor = raw._sensors[camera]
    raw.scene.update_render()
    sensor.capture()
    images = sensor.get_obs(rgb=False, depth=False, position=True, segmentation=True)
    observation = dict(sensor_data={camera: images}, sensor_param={camera: sensor.get_params()})
    xyzw = sensor_data_to_pointcloud(observation, {camera: sensor})["pointcloud"]["xyzw"][0].cpu().numpy()
    points = xyzw[xyzw[:, 3] > 0, :3].astype(np.float64)
    if voxel_size > 0 and len(points):
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        points = np.asarray(cloud.voxel_down_sample(voxel_size).points)
    return points.astype(np.float32)
