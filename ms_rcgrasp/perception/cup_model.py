"""The cup as registration sees it: surface samples of the rendered mesh, with normals and FPFH.

Registration aligns the camera's cup points to this model, so the model is sampled from the same
visual mesh the depth camera renders (`assets/objects/cup/cup_visual.obj`), in the cup frame
(origin at the bottom centre, z up, handle toward +x), with the mesh's outward normals. It is built
once per process: Poisson-disk sampling and FPFH take tens of milliseconds, an estimate has fewer.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from ..objects.cup import load_cup_spec
from ..paths import CUP_DIR


@dataclass(frozen=True, eq=False)
class CupModel:
    dense: o3d.geometry.PointCloud
    """~3 mm spacing, with normals: the ICP target"""
    coarse: o3d.geometry.PointCloud
    """~6 mm spacing, with normals: the visibility test (which model points the camera should see)"""
    features_cloud: o3d.geometry.PointCloud
    features: o3d.pipelines.registration.Feature
    """FPFH of `features_cloud`, for RANSAC's correspondences"""
    dense_tree: cKDTree
    """nearest-neighbour index of `dense`: fitness of every start without rebuilding it"""
    coarse_handle: np.ndarray
    """[len(coarse)] bool: the point lies on the handle (outside the body's radius), the one part
    of the cup that fixes its yaw"""


@lru_cache(maxsize=4)
def load_cup_model(feature_voxel: float = 0.005, feature_radius: float = 0.03, normal_radius: float = 0.015,
                   dense_points: int = 6000, coarse_points: int = 1200) -> CupModel:
    mesh = o3d.io.read_triangle_mesh(str(CUP_DIR / "cup_visual.obj"))
    mesh.compute_triangle_normals()
    o3d.utility.random.seed(0)  # the model, and so every estimate, is the same in every process
    dense = mesh.sample_points_poisson_disk(dense_points, use_triangle_normal=True)
    coarse = mesh.sample_points_poisson_disk(coarse_points, use_triangle_normal=True)
    features_cloud = dense.voxel_down_sample(feature_voxel)
    features = fpfh(features_cloud, feature_radius)
    handle = np.linalg.norm(np.asarray(coarse.points)[:, :2], axis=1) > load_cup_spec().outer_radius + 0.002
    return CupModel(dense=dense, coarse=coarse, features_cloud=features_cloud, features=features,
                    dense_tree=cKDTree(np.asarray(dense.points)), coarse_handle=handle)


def fpfh(cloud: o3d.geometry.PointCloud, radius: float) -> o3d.pipelines.registration.Feature:
    """FPFH descriptors of a cloud that has normals."""
    return o3d.pipelines.registration.compute_fpfh_feature(
        cloud, o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=100))
