"""The teleop client's view of the cup: pose estimates from the depth camera, off the control loop.

The paper shows the operator the robot model and the point cloud together so that the pose
estimate's confidence is apparent. The client captures the camera on its control thread (the
renderer is not thread-safe) and hands the cloud to one background thread that runs the
estimator (~80 ms), so the 20 Hz loop never waits for registration. Finished estimates go out with
the next `state` messages (`perception` field) and into the episode's recording; the downsampled
cloud travels once per estimate, in the robot base frame like every other state field.
"""

from __future__ import annotations

import base64
import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import sapien

from ..perception.config import PerceptionConfig
from ..perception.estimator import CupPoseEstimator, PoseEstimate
from ..perception.pointclouds import CameraCloud, downsample


@dataclass(frozen=True)
class PerceivedCup:
    """One finished estimate, with everything in the robot base frame."""

    step: int
    """the control step whose camera capture it was made from"""
    episode: int
    estimate: PoseEstimate
    pose: tuple[list[float], list[float]] | None
    """(position, quaternion wxyz) of the confident estimate, else None"""
    fit: tuple[list[float], list[float]] | None
    """the best registration even when rejected (to draw greyed out), else None"""
    cloud: np.ndarray
    """[N, 3] float32 downsampled cloud the estimate came from"""

    def message(self, with_cloud: bool) -> dict:
        """The `perception` field of the teleop `state` message (docs/teleop-protocol.md)."""
        out = dict(step=self.step, episode=self.episode, **self.estimate.summary(),
                   position=self.pose[0] if self.pose else None, orientation=self.pose[1] if self.pose else None,
                   fit_position=self.fit[0] if self.fit else None, fit_orientation=self.fit[1] if self.fit else None)
        if with_cloud:
            out["cloud"] = base64.b64encode(np.ascontiguousarray(self.cloud, dtype="<f4").tobytes()).decode()
        return out


class PerceptionFeed:
    def __init__(self, config: PerceptionConfig, cloud_voxel: float, max_cloud_points: int):
        self.config = config
        self.cloud_voxel = cloud_voxel
        self.max_cloud_points = max_cloud_points
        self.estimator = CupPoseEstimator(config.estimator)
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rcgrasp-perception",
                                            initializer=_lower_priority)
        self._pending: list[Future] = []
        self.latest: PerceivedCup | None = None
        self._cloud_sent = True

    def submit(self, step: int, episode: int, cloud: CameraCloud, cup_id: int | None, base_inv: np.ndarray) -> None:
        """Queue an estimate from a capture made at `step` (world frame; `base_inv` maps world -> base)."""
        self._pending.append(self._executor.submit(self._estimate, step, episode, cloud, cup_id, base_inv))

    def finished(self, wait: bool = False) -> list[PerceivedCup]:
        """Estimates completed since the last call, oldest first (all pending ones when `wait`)."""
        done = [f for f in self._pending if wait or f.done()]
        self._pending = [f for f in self._pending if f not in done]
        results = [f.result() for f in done]
        if results:
            self.latest, self._cloud_sent = results[-1], False
        return results

    def state_field(self) -> dict | None:
        """The latest estimate for the next state message; its cloud only the first time."""
        if self.latest is None:
            return None
        message = self.latest.message(with_cloud=not self._cloud_sent)
        self._cloud_sent = True
        return message

    def close(self) -> None:
        self._executor.shutdown(wait=True, cancel_futures=True)

    def _estimate(self, step: int, episode: int, cloud: CameraCloud, cup_id: int | None,
                  base_inv: np.ndarray) -> PerceivedCup:
        estimate = self.estimator.estimate(cloud, cup_id if self.config.use_segmentation else None)
        points = downsample(cloud.points, self.cloud_voxel)
        if len(points) > self.max_cloud_points:  # an even stride keeps the cloud's shape
            points = points[np.linspace(0, len(points) - 1, self.max_cloud_points).astype(int)]
        in_base = points @ base_inv[:3, :3].T.astype(np.float32) + base_inv[:3, 3].astype(np.float32)
        return PerceivedCup(step=step, episode=episode, estimate=estimate, pose=_in_base(estimate.pose, base_inv),
                            fit=_in_base(estimate.fit, base_inv), cloud=in_base.astype(np.float32))


def _lower_priority(niceness: int = 10) -> None:
    """Make the estimator thread yield the cores to the control loop and Zenoh: on Linux a
    thread's niceness is its own (setpriority on its thread id)."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), niceness)
    except (AttributeError, OSError):  # not Linux, or not allowed: it runs at normal priority
        pass


def _in_base(pose: np.ndarray | None, base_inv: np.ndarray) -> tuple[list[float], list[float]] | None:
    if pose is None:
        return None
    local = sapien.Pose((base_inv @ pose).astype(np.float32))
    return local.p.tolist(), local.q.tolist()  # q is (w, x, y, z)
