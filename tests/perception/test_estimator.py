"""The cup pose estimator on clouds from the default depth camera: accuracy, the handle's role,
and "no estimate" rather than a wrong pose."""

from __future__ import annotations

import numpy as np
import pytest

from ms_rcgrasp.perception.config import EstimatorConfig
from ms_rcgrasp.perception.estimator import CupPoseEstimator, pose_error
from ms_rcgrasp.perception.pointclouds import CameraCloud

TRANSLATION, ROTATION = 0.01, np.deg2rad(5)


@pytest.fixture(scope="module")
def estimator():
    return CupPoseEstimator()


def _close(estimate, truth) -> bool:
    translation, rotation = pose_error(estimate.pose, truth)
    return translation < TRANSLATION and rotation < ROTATION


def test_estimates_on_seeded_scenes_are_within_1cm_and_5deg(scenes, estimator):
    estimates = [(estimator.estimate(s.cloud, s.cup_id), s.truth) for s in map(scenes.seeded, range(12))]
    confident = [(e, truth) for e, truth in estimates if e.ok]
    assert len(confident) >= 9, [e.reason for e, _ in estimates]
    for estimate, truth in confident:
        assert _close(estimate, truth), (pose_error(estimate.pose, truth), estimate)
        assert estimate.confidence >= estimator.config.min_confidence and estimate.rmse < 0.003


def test_without_segmentation_the_table_plane_goes_and_the_cup_cluster_is_found(scenes, estimator):
    estimates = [(estimator.estimate(s.cloud), s.truth) for s in map(scenes.seeded, range(6))]
    confident = [(e, truth) for e, truth in estimates if e.ok]
    assert len(confident) >= 4, [e.reason for e, _ in estimates]
    assert all(_close(e, truth) for e, truth in confident)


@pytest.mark.parametrize("yaw_deg", [150.0, 330.0])
def test_the_handle_resolves_the_yaw_of_a_body_of_revolution(scenes, estimator, yaw_deg):
    """Opposite yaws show the same body; only the handle tells them apart, and the estimate gets
    each right. With the handle's points removed the same view is reported as ambiguous."""
    scene = scenes.at(-0.12, 0.0, np.deg2rad(yaw_deg))
    estimate = estimator.estimate(scene.cloud, scene.cup_id)
    assert estimate.ok and _close(estimate, scene.truth), (estimate.reason, pose_error(estimate.fit, scene.truth))

    axis_xy = scene.truth[:2, 3]
    body = np.linalg.norm(scene.cloud.points[:, :2] - axis_xy, axis=1) < 0.043  # outer radius + 3 mm
    no_handle = CameraCloud(scene.cloud.points[body], scene.cloud.segmentation[body], scene.cloud.camera_position)
    blind = estimator.estimate(no_handle, scene.cup_id)
    assert not blind.ok and "yaw ambiguous" in blind.reason, blind


def test_an_empty_cloud_or_a_cup_out_of_view_gives_no_estimate(scenes, estimator):
    scene = scenes.seeded(0)
    empty = CameraCloud(np.zeros((0, 3)), np.zeros(0, dtype=np.int64), scene.cloud.camera_position)
    for cloud, cup_id in ((empty, scene.cup_id), (empty, None), (scene.cloud.without([scene.cup_id]), scene.cup_id),
                          (scene.cloud.without([scene.cup_id]), None)):
        estimate = estimator.estimate(cloud, cup_id)
        assert not estimate.ok and estimate.pose is None, estimate
        assert estimate.confidence < estimator.config.min_confidence and estimate.reason


def test_an_occluded_cup_gives_no_estimate_with_low_confidence(scenes, estimator):
    """Something in front of the cup hides all but its top 2 cm: what is left fits the model well
    (high fitness) but most of what the camera should see is missing (low coverage)."""
    scene = scenes.seeded(1)
    points, cup = scene.cloud.points, scene.cloud.segmentation == scene.cup_id
    hidden = cup & (points[:, 2] < points[cup, 2].max() - 0.02)
    occluded = CameraCloud(points[~hidden], scene.cloud.segmentation[~hidden], scene.cloud.camera_position)
    estimate = estimator.estimate(occluded, scene.cup_id)
    assert not estimate.ok and estimate.confidence < estimator.config.min_confidence, estimate
    assert "confidence" in estimate.reason or "cup points" in estimate.reason


def test_a_cloud_with_nan_points_is_refused_by_name(scenes, estimator):
    scene = scenes.seeded(0)
    points = scene.cloud.points.copy()
    points[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        estimator.estimate(CameraCloud(points, scene.cloud.segmentation, scene.cloud.camera_position), scene.cup_id)


def test_a_config_that_can_never_be_confident_says_why(scenes):
    scene = scenes.seeded(0)
    estimate = CupPoseEstimator(EstimatorConfig(min_confidence=1.01)).estimate(scene.cloud, scene.cup_id)
    assert not estimate.ok and "below 1.01" in estimate.reason
    assert estimate.fit is not None and pose_error(estimate.fit, scene.truth)[0] < TRANSLATION  # kept for display


def test_a_maniskill_pointcloud_observation_is_estimated_from_directly(make_env, estimator):
    env = make_env("RCGrasp-FaceGraspDirection-v1", obs_mode="pointcloud")
    obs, _ = env.reset(seed=1)
    raw = env.unwrapped
    estimate = estimator.estimate(CameraCloud.from_observation(obs), raw.cup._objs[0].per_scene_id)
    truth = raw.cup.pose.to_transformation_matrix()[0].numpy().astype(np.float64)
    assert estimate.ok and _close(estimate, truth), estimate.reason
