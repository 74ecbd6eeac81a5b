"""One cup's pose over an episode: tracked from the last confident estimate while that holds.

A global registration (RANSAC, a dozen yaw starts, the coverage test) is costly; refining the
previous pose by ICP costs a fraction of it (docs/perception.md), and between two estimates a
resting cup moves by nothing and a pushed one by millimetres. So once the cup was
found, each estimate starts from the last one (`CupPoseEstimator.track`), and the tracker falls
back to a global registration only when that fit is lost: the cup moved beyond ICP's reach, left
the view, or its handle is no longer seen. The judgement of every fit stays the estimator's: a
tracked pose it cannot trust is "no estimate" too, never a quiet wrong one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .estimator import CupPoseEstimator, PoseEstimate
from .pointclouds import CameraCloud


class CupTracker:
    def __init__(self, estimator: CupPoseEstimator):
        self.estimator = estimator
        self.pose: np.ndarray | None = None
        """the last confident estimate, where the next one starts; None: register globally"""
        self.global_registrations = 0
        self.tracked = 0

    def reset(self) -> None:
        """A new scene (episode): nothing to start from."""
        self.pose = None

    def estimate(self, cloud: CameraCloud | Sequence[CameraCloud], cup_id: int | None = None) -> PoseEstimate:
        if self.pose is not None:
            tracked = self.estimator.track(cloud, self.pose, cup_id)
            if tracked.ok:
                self.pose, self.tracked = tracked.pose, self.tracked + 1
                return tracked
        self.global_registrations += 1
        estimate = self.estimator.estimate(cloud, cup_id)
        self.pose = estimate.pose if estimate.ok else None
        return estimate
