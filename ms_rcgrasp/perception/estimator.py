"""The cup's 6-DOF pose from a depth camera's point cloud: isolate, register globally, refine.

1. **Isolate** the cup's points: by segmentation id when the caller knows it (the simulator
   does), otherwise by removing the table plane and keeping the point clusters of a cup's size
   (each is registered and the best one wins).
2. **Register** the cup model to them: RANSAC on FPFH correspondences gives a global guess. A cup
   is a body of revolution plus a handle, so FPFH matches the body at any yaw; the guess is
   therefore turned about the cup's axis into `yaw_hypotheses` starts, each refined by
   point-to-plane ICP, and the handle decides between them. The side wall also looks the same
   upside down, so every yaw is tried both ways up; the winner is refined on the dense model.
3. **Judge** the fit: *fitness* is the share of observed points the fitted model explains,
   *coverage* the share of model points the camera should see from where it stands (hidden point
   removal) that were observed. A wrong or half-hidden fit scores low on one of the two; the
   confidence is their product. When the best start beats every start at a clearly different yaw
   by less than `min_yaw_margin`, or when fewer than `min_handle_points` of the fitted handle's
   points visible from the camera were observed (a handle hidden behind the body fits "no handle
   points" perfectly, but then nothing has measured the yaw), the yaw is ambiguous.

Anything that is not a confident, unambiguous fit comes back as "no estimate" with its reason and
confidence: a wrong pose must never pass silently into the state.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from ..objects.cup import load_cup_spec
from .pointclouds import CameraCloud
from .config import EstimatorConfig
from .cup_model import CupModel, fpfh, load_cup_model

reg = o3d.pipelines.registration


@dataclass(frozen=True)
class PoseEstimate:
    """The cup's pose in the world frame, or why there is none.

    `pose` is set only for a confident, unambiguous fit; `fit` holds the best registration found
    either way (for display and debugging, never for control).
    """

    pose: np.ndarray | None
    """4x4 cup-frame-to-world transform"""
    confidence: float
    fitness: float = 0.0
    coverage: float = 0.0
    rmse: float = float("nan")
    """RMS distance of the inlier points to the model, m"""
    yaw_margin: float = 0.0
    handle_points: int = 0
    """observed points on the fitted handle: the evidence for the yaw"""
    num_points: int = 0
    reason: str | None = None
    """None when `pose` is set; otherwise what went wrong, in words"""
    fit: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.pose is not None

    def summary(self) -> dict:
        """JSON-ready scalars (the teleop state and recordings carry these)."""
        return dict(ok=self.ok, confidence=self.confidence, fitness=self.fitness, coverage=self.coverage,
                    rmse=None if np.isnan(self.rmse) else self.rmse, yaw_margin=self.yaw_margin,
                    handle_points=self.handle_points, num_points=self.num_points, reason=self.reason)


def no_estimate(reason: str, num_points: int = 0) -> PoseEstimate:
    return PoseEstimate(pose=None, confidence=0.0, num_points=num_points, reason=reason)


@dataclass(frozen=True)
class _Fit:
    pose: np.ndarray
    fitness: float
    coverage: float
    rmse: float
    handle_seen: int = 0

    @property
    def confidence(self) -> float:
        return self.fitness * self.coverage


class CupPoseEstimator:
    def __init__(self, config: EstimatorConfig = EstimatorConfig(), model: CupModel | None = None):
        self.config = config
        self.model = model or load_cup_model(feature_radius=config.feature_radius, normal_radius=config.normal_radius)
        flip = _flip_about_mid_height(load_cup_spec().height)
        self._yaws = [_rot_z(2 * np.pi * k / config.yaw_hypotheses) for k in range(config.yaw_hypotheses)]
        self._turns = self._yaws + [yaw @ flip for yaw in self._yaws]
        """the starts made from RANSAC's guess: every yaw, upright and upside down (a cup's side wall
        looks the same both ways up; the rim, bottom and handle tell them apart)"""

    def estimate(self, cloud: CameraCloud, cup_id: int | None = None) -> PoseEstimate:
        """The cup's pose from `cloud`; `cup_id` selects its points by segmentation when known."""
        if not np.isfinite(cloud.points).all():
            raise ValueError("point cloud contains NaN or infinite coordinates")
        candidates = ([cloud.points[cloud.segmentation == cup_id]] if cup_id is not None
                      else self.clusters(cloud.points))
        candidates = [c for c in candidates if len(c)]
        if not candidates:
            return no_estimate("no cup points in the cloud" if cup_id is not None else "no cup-sized cluster in the cloud")
        return max((self._estimate_one(points, cloud.camera_position) for points in candidates),
                   key=lambda e: e.confidence)

    # ---------------------------------------------------------------- isolation without segmentation
    def clusters(self, points: np.ndarray) -> list[np.ndarray]:
        """Cup-sized clusters standing on the dominant plane (the table), inside `crop` if set."""
        c = self.config
        if c.crop is not None:
            low, high = np.asarray(c.crop[0]), np.asarray(c.crop[1])
            points = points[np.all((points >= low) & (points <= high), axis=1)]
        if len(points) < 3:
            return []
        o3d.utility.random.seed(c.seed)
        plane, inliers = _cloud(points).segment_plane(c.plane_distance, 3, 200)
        plane = np.asarray(plane) if plane[2] >= 0 else -np.asarray(plane)  # normal up, toward the cup
        rest = np.delete(points, inliers, axis=0)
        rest = rest[rest @ plane[:3] + plane[3] > c.plane_distance]
        if len(rest) == 0:
            return []
        labels = np.asarray(_cloud(rest).cluster_dbscan(c.cluster_eps, c.cluster_min_points))
        out = []
        for label in range(labels.max() + 1):
            member = rest[labels == label]
            extent = np.linalg.norm(member.max(0) - member.min(0))
            stands = (member @ plane[:3] + plane[3]).min() <= c.support_gap
            if c.cup_extent[0] <= extent <= c.cup_extent[1] and stands:
                out.append(member)
        return out

    # ---------------------------------------------------------------- registration
    def _estimate_one(self, points: np.ndarray, camera: np.ndarray) -> PoseEstimate:
        c = self.config
        view = _Observation.of(points, camera, c)
        n = len(view.points)
        if n < c.min_points:
            return no_estimate(f"only {n} cup points (at least {c.min_points} needed): empty or occluded view", n)
        starts = self._judged([self._fit(view, start, view.coarse, self.model.coarse, c.coarse_icp_distances)
                               for start in self._starts(view)], view)
        leader = max(starts, key=lambda f: f.confidence)
        rivals = [f.confidence for f in starts if _yaw_between(leader.pose, f.pose) > np.deg2rad(c.distinct_yaw_deg)]
        margin = leader.confidence - max(rivals, default=0.0)
        best = self._fit(view, leader.pose, view.cloud, self.model.dense, c.fine_icp_distances, with_coverage=True)
        result = dict(confidence=best.confidence, fitness=best.fitness, coverage=best.coverage, rmse=best.rmse,
                      yaw_margin=margin, handle_points=best.handle_seen, num_points=n, fit=best.pose)
        if best.confidence < c.min_confidence:
            return PoseEstimate(pose=None, reason=f"confidence {best.confidence:.2f} below {c.min_confidence} "
                                f"(fitness {best.fitness:.2f}, coverage {best.coverage:.2f}): occluded or not a cup",
                                **result)
        if best.handle_seen < c.min_handle_points:
            return PoseEstimate(pose=None, reason=f"yaw ambiguous: {best.handle_seen} handle points seen "
                                f"(at least {c.min_handle_points} needed), the handle is hidden", **result)
        if margin < c.min_yaw_margin:
            return PoseEstimate(pose=None, reason=f"yaw ambiguous: margin {margin:.3f} < {c.min_yaw_margin} over "
                                "the best fit at another yaw", **result)
        return PoseEstimate(pose=best.pose, **result)

    def _starts(self, view: _Observation) -> list[np.ndarray]:
        """RANSAC's guess turned to every yaw both ways up, plus the cup standing upright on the
        support plane at every yaw (the prior of a cup on a table: RANSAC on a few hundred points
        of a body of revolution often gets the axis wrong)."""
        guess = self._global_guess(view.cloud)
        up = np.asarray(self.config.up, dtype=np.float64)
        away = view.points.mean(0) - view.camera
        away -= (away @ up) * up
        # the visible wall lies on the camera's side of the axis: start half a radius behind it
        centre = view.points.mean(0) + 0.5 * load_cup_spec().outer_radius * away / max(np.linalg.norm(away), 1e-9)
        upright = np.eye(4)
        upright[:3, :3] = _frame_with_z(up)
        upright[:3, 3] = centre - ((centre - view.points[np.argmin(view.points @ up)]) @ up) * up  # on the lowest point
        starts = [upright @ yaw for yaw in self._yaws]
        if guess[:3, 2] @ up < np.cos(np.deg2rad(self.config.upright_tolerance_deg)):  # RANSAC sees it tilted
            starts += [guess @ turn for turn in self._turns]
        return starts

    def _global_guess(self, observed: o3d.geometry.PointCloud) -> np.ndarray:
        """RANSAC on FPFH matches: model frame -> world."""
        c = self.config
        o3d.utility.random.seed(c.seed)
        result = reg.registration_ransac_based_on_feature_matching(
            self.model.features_cloud, observed, self.model.features, fpfh(observed, c.feature_radius),
            mutual_filter=False, max_correspondence_distance=c.ransac_distance,
            estimation_method=reg.TransformationEstimationPointToPoint(False), ransac_n=3,
            checkers=[reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
                      reg.CorrespondenceCheckerBasedOnDistance(c.ransac_distance)],
            criteria=reg.RANSACConvergenceCriteria(c.ransac_iterations, 0.999))
        return np.asarray(result.transformation)

    def _fit(self, view: _Observation, start: np.ndarray, source: o3d.geometry.PointCloud,
             model: o3d.geometry.PointCloud, distances: tuple[float, ...], with_coverage: bool = False) -> _Fit:
        """Point-to-plane ICP of `source` (observed points) onto the side of `model` that faces the
        camera, from `start`, then the score.

        Point-to-plane ICP ignores which way a surface faces, and the cup's wall is 4 mm thick: a
        seen outer wall slides onto the model's inner wall and settles a wall's thickness off. Each
        round therefore matches against the model points whose normals face the camera at the
        current pose only, as a renderer would see them.
        """
        pose = start
        for distance in distances:
            target = model.select_by_index(_facing_indices(model, pose, view.camera))
            world_to_model = reg.registration_icp(
                source, target, distance, np.linalg.inv(pose), reg.TransformationEstimationPointToPlane(),
                reg.ICPConvergenceCriteria(max_iteration=self.config.icp_iterations)).transformation
            pose = np.linalg.inv(world_to_model)
        return self._score(view, pose, with_coverage)

    def _judged(self, fits: list[_Fit], view: _Observation) -> list[_Fit]:
        """The fits with coverage computed where it can matter, best fitness first.

        Confidence is fitness x coverage <= fitness, so once a fit's fitness is more than
        `min_yaw_margin` below the best confidence found, neither it nor any later one can lead or
        close the margin: their coverage (a hidden point removal each) is skipped and stays 0.
        """
        fits = sorted(fits, key=lambda f: -f.fitness)
        best = 0.0
        for i, fit in enumerate(fits):
            if fit.fitness < best - self.config.min_yaw_margin:
                break
            coverage, handle_seen = self._coverage(view, fit.pose)
            fits[i] = replace(fit, coverage=coverage, handle_seen=handle_seen)
            best = max(best, fits[i].confidence)
        return fits

    def _score(self, view: _Observation, pose: np.ndarray, with_coverage: bool = False) -> _Fit:
        """Fitness and RMSE of the observed points against the dense model; with coverage of the
        model points visible from the camera (hidden point removal) by the observed ones."""
        c = self.config
        in_model = (view.points - pose[:3, 3]) @ pose[:3, :3]
        gaps, _ = self.model.dense_tree.query(in_model, distance_upper_bound=c.inlier_distance)
        inliers = np.isfinite(gaps)
        rmse = float(np.sqrt(np.mean(gaps[inliers] ** 2))) if inliers.any() else float("nan")
        coverage, handle_seen = self._coverage(view, pose) if with_coverage else (0.0, 0)
        return _Fit(pose=pose, fitness=float(inliers.mean()), coverage=coverage, rmse=rmse, handle_seen=handle_seen)

    def _coverage(self, view: _Observation, pose: np.ndarray) -> tuple[float, int]:
        """(share of the model points visible from the camera at `pose` that have an observed
        neighbour, how many of those matched points lie on the handle)."""
        facing = _facing_indices(self.model.coarse, pose, view.camera)
        if len(facing) < 4:
            return 0.0, 0
        front = np.asarray(self.model.coarse.points)[facing] @ pose[:3, :3].T + pose[:3, 3]
        _, visible = _cloud(front).hidden_point_removal(view.camera, 100 * np.linalg.norm(view.camera - front.mean(0)))
        if not visible:
            return 0.0, 0
        gaps, _ = view.tree.query(front[visible], distance_upper_bound=self.config.coverage_distance)
        matched = np.isfinite(gaps)
        handle = self.model.coarse_handle[facing[visible]]
        return float(matched.mean()), int((matched & handle).sum())


@dataclass(frozen=True)
class _Observation:
    """The observed cup points prepared once for every start: downsampled, with camera-facing
    normals, a coarser copy for the starts' ICP and a KD-tree for coverage."""

    cloud: o3d.geometry.PointCloud
    coarse: o3d.geometry.PointCloud
    points: np.ndarray
    tree: cKDTree
    camera: np.ndarray

    @classmethod
    def of(cls, points: np.ndarray, camera: np.ndarray, config: EstimatorConfig) -> _Observation:
        cloud = _cloud(points).voxel_down_sample(config.voxel)
        if len(cloud.points) >= 3:
            cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=config.normal_radius, max_nn=30))
            cloud.orient_normals_towards_camera_location(camera)
        down = np.asarray(cloud.points)
        return cls(cloud=cloud, coarse=cloud.voxel_down_sample(config.coarse_voxel), points=down,
                   tree=cKDTree(down) if len(down) else None, camera=np.asarray(camera, dtype=np.float64))


def _facing_indices(model: o3d.geometry.PointCloud, pose: np.ndarray, camera: np.ndarray) -> np.ndarray:
    """Indices of the model points whose normals face `camera` when the model is at `pose`."""
    points, normals = np.asarray(model.points), np.asarray(model.normals)
    camera_in_model = (camera - pose[:3, 3]) @ pose[:3, :3]
    return np.flatnonzero(np.einsum("ij,ij->i", normals, camera_in_model - points) > 0)


def _cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))


def _rot_z(angle: float) -> np.ndarray:
    turn = np.eye(4)
    turn[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
    return turn


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is the unit vector `z` (x chosen arbitrarily: starts span every yaw)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _flip_about_mid_height(height: float) -> np.ndarray:
    """Half turn about the cup's x axis through its middle: the model upside down in place."""
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    flip[2, 3] = height
    return flip


def _yaw_between(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between the two poses' handle directions (cup x axes) seen along the cup axis, rad."""
    axis = a[:3, 2]
    ha, hb = (m[:3, 0] - (m[:3, 0] @ axis) * axis for m in (a, b))
    cos = ha @ hb / max(np.linalg.norm(ha) * np.linalg.norm(hb), 1e-9)
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def pose_error(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(translation error m, rotation error rad) between two 4x4 poses."""
    translation = float(np.linalg.norm(estimate[:3, 3] - truth[:3, 3]))
    relative = estimate[:3, :3].T @ truth[:3, :3]
    rotation = float(np.arccos(np.clip((np.trace(relative) - 1) / 2, -1.0, 1.0)))
    return translation, rotation
