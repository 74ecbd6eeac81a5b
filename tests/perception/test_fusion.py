"""Two depth cameras fused in the world frame, and the tracker: every scene estimated, the yaw
decided by the handle wherever a camera sees it, and "no estimate" when none does."""

from __future__ import annotations

import numpy as np
import pytest

from ms_rcgrasp.perception.config import EstimatorConfig
from ms_rcgrasp.perception.estimator import CupPoseEstimator, pose_error
from ms_rcgrasp.perception.pointclouds import CameraCloud
from ms_rcgrasp.perception.tracker import CupTracker
from ms_rcgrasp.perception.views import Observation

HIDDEN_HANDLE_YAW = np.deg2rad(225)
"""a handle turned away from the default camera: one camera cannot tell the yaw (docs/perception.md)"""


@pytest.fixture(scope="module")
def estimator():
    return CupPoseEstimator()


def _close(estimate, truth) -> bool:
    translation, rotation = pose_error(estimate.pose, truth)
    return translation < 0.01 and rotation < np.deg2rad(5)


def _cup_points(cloud: CameraCloud, cup_id: int) -> np.ndarray:
    return cloud.points[cloud.segmentation == cup_id]


def test_fused_views_are_the_union_of_each_cameras_points_in_one_world_frame(two_camera_scenes, estimator):
    """Both cameras' cup points lie on the one true cup surface (their world frames agree), the
    fused observation holds both sides, and each point's normal faces the camera that saw it."""
    scene = two_camera_scenes.seeded(3)
    model = estimator.model
    for view in scene.views:
        points = _cup_points(view, scene.cup_id)
        in_cup = (points - scene.truth[:3, 3]) @ scene.truth[:3, :3]
        gaps, _ = model.dense_tree.query(in_cup)
        assert len(points) > 50 and np.percentile(gaps, 95) < 0.003  # the dense model is sampled every few mm
    views = [(_cup_points(v, scene.cup_id), v.camera_position) for v in scene.views]
    fused = Observation.of(views, estimator.config)
    singles = [Observation.of([view], estimator.config) for view in views]
    union = np.concatenate([s.points for s in singles])
    assert abs(len(fused.points) - len(union)) <= 0.1 * len(union), "one grid over two views keeps almost every point"
    gaps = np.linalg.norm(fused.points[:, None, :] - union[None, :, :], axis=-1).min(axis=1)
    assert gaps.max() < estimator.config.voxel, "the fused points are the union's, merged on one grid"
    for single, (_, camera) in zip(singles, views):
        toward = camera - single.points
        assert (np.einsum("ij,ij->i", np.asarray(single.cloud.normals), toward) > 0).all()
    sides = [np.sign((s.points.mean(0) - scene.truth[:3, 3])[1]) for s in singles]
    assert sides[0] != sides[1], "the two cameras see opposite sides of the cup"


def test_a_handle_hidden_from_one_camera_is_seen_by_the_other(two_camera_scenes, estimator):
    scene = two_camera_scenes.at(-0.1, 0.0, HIDDEN_HANDLE_YAW)
    one = estimator.estimate(scene.cloud, scene.cup_id)
    assert not one.ok and "yaw ambiguous" in one.reason, one
    two = estimator.estimate(scene.views, scene.cup_id)
    assert two.ok and _close(two, scene.truth), (two.reason, pose_error(two.fit, scene.truth))
    without_ids = estimator.estimate(scene.views)
    assert without_ids.ok and _close(without_ids, scene.truth), without_ids.reason


def test_when_no_camera_sees_the_handle_there_is_no_estimate_not_a_wrong_yaw(two_camera_scenes, estimator):
    scene = two_camera_scenes.at(-0.1, 0.0, HIDDEN_HANDLE_YAW)
    blind = []
    for view in scene.views:
        body = np.linalg.norm(view.points[:, :2] - scene.truth[:2, 3], axis=1) < 0.043  # outer radius + 3 mm
        blind.append(CameraCloud(view.points[body], view.segmentation[body], view.camera_position))
    estimate = estimator.estimate(blind, scene.cup_id)
    assert not estimate.ok and "yaw ambiguous" in estimate.reason, estimate


def test_the_tracker_follows_a_1cm_move_without_a_global_registration(two_camera_scenes, estimator):
    tracker = CupTracker(estimator)
    first = tracker.estimate(two_camera_scenes.seeded(5).views, two_camera_scenes.seeded(5).cup_id)
    assert first.ok and not first.tracked and tracker.global_registrations == 1
    moved = two_camera_scenes.moved(0.007, -0.007)
    estimate = tracker.estimate(moved.views, moved.cup_id)
    assert estimate.ok and estimate.tracked and _close(estimate, moved.truth), estimate
    assert tracker.global_registrations == 1 and tracker.tracked == 1
    assert pose_error(estimate.pose, first.pose)[0] > 0.007, "it followed the cup, not its last pose"


def test_the_tracker_registers_globally_again_when_the_cup_moved_10cm(two_camera_scenes, estimator):
    tracker = CupTracker(estimator)
    scene = two_camera_scenes.seeded(6)
    assert tracker.estimate(scene.views, scene.cup_id).ok
    far = two_camera_scenes.moved(0.0, 0.1 if scene.truth[1, 3] < 0 else -0.1)
    estimate = tracker.estimate(far.views, far.cup_id)
    assert estimate.ok and not estimate.tracked and _close(estimate, far.truth), estimate
    assert tracker.global_registrations == 2 and tracker.tracked == 0


def test_a_tracked_fit_that_loses_the_cup_says_so(two_camera_scenes, estimator):
    scene = two_camera_scenes.seeded(5)
    start = estimator.estimate(scene.views, scene.cup_id)
    empty = [CameraCloud(np.zeros((0, 3)), np.zeros(0, dtype=np.int64), v.camera_position) for v in scene.views]
    lost = estimator.track(empty, start.pose, scene.cup_id)
    assert not lost.ok and "tracking lost" in lost.reason
    strict = CupPoseEstimator(EstimatorConfig(min_handle_points=10_000))
    assert "tracking lost" in strict.track(scene.views, start.pose, scene.cup_id).reason


def test_camera_options_are_checked_by_name(make_env):
    with pytest.raises(ValueError, match="depth_cameras"):
        make_env("RCGrasp-FaceGraspDirection-v1", depth_cameras=3)
    with pytest.raises(ValueError, match="depth_camera_2"):
        make_env("RCGrasp-FaceGraspDirection-v1", target_source="perceived",
                 perception={"cameras": ["depth_camera", "depth_camera_2"]})
