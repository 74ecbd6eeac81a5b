"""The observed cup points of one or more depth cameras, fused in the world frame, the geometry
that judges a fitted model against them, and the cup's isolation without segmentation.

Every camera's cloud is already in the world frame, so fusing views is their union; what a view
keeps of its own is its viewpoint. Normals are oriented toward the camera that saw each point,
a model point counts as seen when it faces some camera and is not hidden from it, and the ICP
matches against the model points that face any camera (the wall is 4 mm thick: a seen outer
wall must not slide onto the inner one).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from .config import EstimatorConfig

View = tuple[np.ndarray, np.ndarray]
"""(the cup's points [N, 3] from one camera, that camera's position [3]), world frame"""


@dataclass(frozen=True)
class Observation:
    """The observed cup points prepared once for every start: downsampled, with normals toward
    their camera, a coarser copy for the starts' ICP, a KD-tree for coverage, the cameras."""

    cloud: o3d.geometry.PointCloud
    coarse: o3d.geometry.PointCloud
    points: np.ndarray
    tree: cKDTree | None
    cameras: np.ndarray
    """[K, 3] the cameras that saw these points"""
    toward_axis: np.ndarray
    """[3] horizontal direction from the points' centroid toward the cup's axis: each camera sees
    the wall on its side, so the axis lies behind the points, away from the cameras"""

    @classmethod
    def of(cls, views: list[View], config: EstimatorConfig) -> Observation:
        fused, away, total = o3d.geometry.PointCloud(), np.zeros(3), 0
        up = np.asarray(config.up, dtype=np.float64)
        for points, camera in views:
            if len(points) == 0:
                continue
            cloud = point_cloud(points).voxel_down_sample(config.voxel)
            if len(cloud.points) >= 3:
                cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=config.normal_radius, max_nn=30))
                cloud.orient_normals_towards_camera_location(camera)
            fused += cloud
            seen = np.asarray(cloud.points)
            direction = seen.mean(0) - camera
            direction -= (direction @ up) * up
            away += len(seen) * direction / max(np.linalg.norm(direction), 1e-9)
            total += len(seen)
        if len(views) > 1 and len(fused.points):
            fused = fused.voxel_down_sample(config.voxel)  # one grid over the overlapping views
        down = np.asarray(fused.points)
        return cls(cloud=fused, coarse=fused.voxel_down_sample(config.coarse_voxel), points=down,
                   tree=cKDTree(down) if len(down) else None,
                   cameras=np.asarray([camera for _, camera in views], dtype=np.float64).reshape(-1, 3),
                   toward_axis=away / max(total, 1))


def facing_indices(model: o3d.geometry.PointCloud, pose: np.ndarray, cameras: np.ndarray) -> np.ndarray:
    """Indices of the model points whose normals face at least one of `cameras` [K, 3] when the
    model is at `pose`."""
    points, normals = np.asarray(model.points), np.asarray(model.normals)
    cameras_in_model = (np.atleast_2d(cameras) - pose[:3, 3]) @ pose[:3, :3]
    toward = cameras_in_model[None, :, :] - points[:, None, :]
    return np.flatnonzero((np.einsum("ikj,ij->ik", toward, normals) > 0).any(axis=1))


def visible_indices(model: o3d.geometry.PointCloud, pose: np.ndarray, cameras: np.ndarray) -> np.ndarray:
    """Indices of the model points some camera sees at `pose`: facing it and not hidden behind the
    model itself from it (open3d's hidden point removal, per camera)."""
    seen = []
    for camera in np.atleast_2d(cameras):
        facing = facing_indices(model, pose, camera)
        if len(facing) < 4:
            continue
        front = np.asarray(model.points)[facing] @ pose[:3, :3].T + pose[:3, 3]
        _, visible = point_cloud(front).hidden_point_removal(camera, 100 * np.linalg.norm(camera - front.mean(0)))
        seen.append(facing[np.asarray(visible, dtype=np.int64)])
    return np.unique(np.concatenate(seen)) if seen else np.zeros(0, dtype=np.int64)


def cluster_masks(points: np.ndarray, c: EstimatorConfig) -> list[np.ndarray]:
    """Without segmentation: boolean masks over `points` of the cup-sized clusters standing on the
    dominant plane (the table; RANSAC), inside `c.crop` if set (DBSCAN clusters of the rest)."""
    index = np.arange(len(points))
    if c.crop is not None:
        low, high = np.asarray(c.crop[0]), np.asarray(c.crop[1])
        index = index[np.all((points >= low) & (points <= high), axis=1)]
    if len(index) < 3:
        return []
    o3d.utility.random.seed(c.seed)
    plane, inliers = point_cloud(points[index]).segment_plane(c.plane_distance, 3, 200)
    plane = np.asarray(plane) if plane[2] >= 0 else -np.asarray(plane)  # normal up, toward the cup
    index = np.delete(index, inliers)
    index = index[points[index] @ plane[:3] + plane[3] > c.plane_distance]
    if len(index) == 0:
        return []
    labels = np.asarray(point_cloud(points[index]).cluster_dbscan(c.cluster_eps, c.cluster_min_points))
    out = []
    for label in range(labels.max() + 1):
        member = points[index[labels == label]]
        extent = np.linalg.norm(member.max(0) - member.min(0))
        stands = (member @ plane[:3] + plane[3]).min() <= c.support_gap
        if c.cup_extent[0] <= extent <= c.cup_extent[1] and stands:
            mask = np.zeros(len(points), dtype=bool)
            mask[index[labels == label]] = True
            out.append(mask)
    return out


def point_cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
