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

Several cameras' clouds are fused in the world frame (`views.py`: each point keeps its camera
for normals and visibility), so the handle counts wherever any camera sees it. `track` refines the
previous estimate by ICP alone, for the loop once the cup was found (`tracker.CupTracker`).

Anything that is not a confident, unambiguous fit comes back as "no estimate" with its reason and
confidence: a wrong pose must never pass silently into the state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import open3d as o3d

from ..objects.cup import load_cup_spec
from .config import EstimatorConfig
from .cup_model import CupModel, fpfh, load_cup_model
from .pointclouds import CameraCloud
from .views import Observation, View, cluster_masks, facing_indices, visible_indices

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
    tracked: bool = False
    """refined from the previous estimate (`CupPoseEstimator.track`), not registered globally: no
    yaw starts competed, so `yaw_margin` is not measured; the handle's points confirm the yaw"""

    @property
    def ok(self) -> bool:
        return self.pose is not None

    def summary(self) -> dict:
        """JSON-ready scalars (the teleop state and recordings carry these)."""
        return dict(ok=self.ok, confidence=self.confidence, fitness=self.fitness, coverage=self.coverage,
                    rmse=None if np.isnan(self.rmse) else self.rmse, yaw_margin=self.yaw_margin,
                    handle_points=self.handle_points, num_points=self.num_points, reason=self.reason,
                    tracked=self.tracked)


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

    def estimate(self, cloud: CameraCloud | Sequence[CameraCloud], cup_id: int | None = None) -> PoseEstimate:
        """The cup's pose from one camera's cloud or several (fused: each keeps its viewpoint);
        `cup_id` selects its points by segmentation when known."""
        candidates = self._candidates(cloud, cup_id)
        if not candidates:
            return no_estimate("no cup points in the cloud" if cup_id is not None else "no cup-sized cluster in the cloud")
        return max((self._estimate_one(views) for views in candidates), key=lambda e: e.confidence)

    def track(self, cloud: CameraCloud | Sequence[CameraCloud], previous: np.ndarray,
              cup_id: int | None = None) -> PoseEstimate:
        """Refine `previous` (a confident pose of this cup moments ago) on `cloud` by ICP alone, no
        global registration: what runs in the loop once the cup was found (`CupTracker`). Judged
        like a global fit, with the handle's points as the yaw's evidence; a fit that fails (the cup
        moved beyond ICP's reach, or out of view) is "no estimate", and the caller registers anew."""
        candidates = self._candidates(cloud, cup_id)
        if not candidates:
            return no_estimate("tracking lost: no cup points in the cloud")
        near = min(candidates, key=lambda views: np.linalg.norm(_centroid(views) - previous[:3, 3]))
        c, view = self.config, Observation.of(near, self.config)
        if len(view.points) < c.min_points:
            return no_estimate(f"tracking lost: only {len(view.points)} cup points", len(view.points))
        start = self._shifted(previous, view)
        jump = float(np.linalg.norm(start[:3, 3] - previous[:3, 3]))
        if jump > c.track_max_shift:  # picked up and put down, perhaps turned: register it anew
            return no_estimate(f"tracking lost: the cup moved {100 * jump:.0f} cm since the last estimate", len(view.points))
        best = self._fit(view, start, view.cloud, self.model.dense, c.track_icp_distances, with_coverage=True)
        result = dict(confidence=best.confidence, fitness=best.fitness, coverage=best.coverage, rmse=best.rmse,
                      handle_points=best.handle_seen, num_points=len(view.points), fit=best.pose, tracked=True)
        if best.confidence < c.min_confidence or best.handle_seen < c.min_handle_points:
            return PoseEstimate(pose=None, reason=f"tracking lost: confidence {best.confidence:.2f}, "
                                f"{best.handle_seen} handle points", **result)
        return PoseEstimate(pose=best.pose, **result)

    def _shifted(self, previous: np.ndarray, view: Observation) -> np.ndarray:
        """`previous` moved along the table by how far the observed points' centroid lies from the
        centroid of what the cameras would see of the cup at `previous`: ICP then starts close, and
        a body of revolution pulled sideways by ICP does not turn about its axis on the way."""
        visible = visible_indices(self.model.coarse, previous, view.cameras)
        if len(visible) == 0:
            return previous
        expected = (np.asarray(self.model.coarse.points)[visible] @ previous[:3, :3].T + previous[:3, 3]).mean(0)
        up = np.asarray(self.config.up, dtype=np.float64)
        shift = view.points.mean(0) - expected
        moved = previous.copy()
        moved[:3, 3] += shift - (shift @ up) * up
        return moved

    def _candidates(self, cloud: CameraCloud | Sequence[CameraCloud], cup_id: int | None) -> list[list[View]]:
        """The point sets that may be the cup, each as its views (points, camera): the segmented
        cup's, or every cup-sized cluster of the fused cloud split back into its cameras' points."""
        views = [cloud] if isinstance(cloud, CameraCloud) else list(cloud)
        if not views or not all(np.isfinite(v.points).all() for v in views):
            raise ValueError("point cloud contains NaN or infinite coordinates" if views else "no camera cloud given")
        if cup_id is not None:
            candidates = [[(v.points[v.segmentation == cup_id], v.camera_position) for v in views]]
        else:
            points = np.concatenate([v.points for v in views])
            source = np.concatenate([np.full(len(v.points), k) for k, v in enumerate(views)])
            candidates = [[(points[mask & (source == k)], v.camera_position) for k, v in enumerate(views)]
                          for mask in cluster_masks(points, self.config)]
        return [[(p, camera) for p, camera in views if len(p)] for views in candidates
                if sum(len(p) for p, _ in views)]

    # ---------------------------------------------------------------- isolation without segmentation
    def clusters(self, points: np.ndarray) -> list[np.ndarray]:
        """Cup-sized clusters standing on the dominant plane (the table), inside `crop` if set."""
        return [points[mask] for mask in cluster_masks(points, self.config)]

    # ---------------------------------------------------------------- registration
    def _estimate_one(self, views: list[View]) -> PoseEstimate:
        c = self.config
        view = Observation.of(views, c)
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

    def _starts(self, view: Observation) -> list[np.ndarray]:
        """RANSAC's guess turned to every yaw both ways up, plus the cup standing upright on the
        support plane at every yaw (the prior of a cup on a table: RANSAC on a few hundred points
        of a body of revolution often gets the axis wrong)."""
        guess = self._global_guess(view.cloud)
        up = np.asarray(self.config.up, dtype=np.float64)
        # the visible wall lies on the cameras' side of the axis: start up to half a radius behind it
        centre = view.points.mean(0) + 0.5 * load_cup_spec().outer_radius * view.toward_axis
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

    def _fit(self, view: Observation, start: np.ndarray, source: o3d.geometry.PointCloud,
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
            target = model.select_by_index(facing_indices(model, pose, view.cameras))
            world_to_model = reg.registration_icp(
                source, target, distance, np.linalg.inv(pose), reg.TransformationEstimationPointToPlane(),
                reg.ICPConvergenceCriteria(max_iteration=self.config.icp_iterations)).transformation
            pose = np.linalg.inv(world_to_model)
        return self._score(view, pose, with_coverage)

    def _judged(self, fits: list[_Fit], view: Observation) -> list[_Fit]:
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

    def _score(self, view: Observation, pose: np.ndarray, with_coverage: bool = False) -> _Fit:
        """Fitness and RMSE of the observed points against the dense model; with coverage of the
        model points visible from the camera (hidden point removal) by the observed ones."""
        c = self.config
        in_model = (view.points - pose[:3, 3]) @ pose[:3, :3]
        gaps, _ = self.model.dense_tree.query(in_model, distance_upper_bound=c.inlier_distance)
        inliers = np.isfinite(gaps)
        rmse = float(np.sqrt(np.mean(gaps[inliers] ** 2))) if inliers.any() else float("nan")
        coverage, handle_seen = self._coverage(view, pose) if with_coverage else (0.0, 0)
        return _Fit(pose=pose, fitness=float(inliers.mean()), coverage=coverage, rmse=rmse, handle_seen=handle_seen)

    def _coverage(self, view: Observation, pose: np.ndarray) -> tuple[float, int]:
        """(share of the model points some camera sees at `pose` that have an observed neighbour,
        how many of those matched points lie on the handle)."""
        visible = visible_indices(self.model.coarse, pose, view.cameras)
        if len(visible) == 0:
            return 0.0, 0
        front = np.asarray(self.model.coarse.points)[visible] @ pose[:3, :3].T + pose[:3, 3]
        gaps, _ = view.tree.query(front, distance_upper_bound=self.config.coverage_distance)
        matched = np.isfinite(gaps)
        return float(matched.mean()), int((matched & self.model.coarse_handle[visible]).sum())


def _centroid(views: list[View]) -> np.ndarray:
    return np.concatenate([points for points, _ in views]).mean(0)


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
