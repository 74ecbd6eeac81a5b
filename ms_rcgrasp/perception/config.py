"""Configuration of the pose estimator and of the envs' perceived target (no open3d import here:
the envs read it whether or not they perceive)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..config_dicts import config_argument

CAMERA = "depth_camera"
CAMERAS = (CAMERA, "depth_camera_2")
"""the envs' depth cameras: the paper's one sensor, and with `depth_cameras=2` its mirror"""
TARGET_SOURCES = ("sim", "perceived")


@dataclass(frozen=True)
class EstimatorConfig:
    """The cup-pose estimator's registration settings (open3d FPFH + RANSAC, then ICP), in metres."""

    voxel: float = 0.004
    """observed cup points are downsampled to this grid first, m"""
    coarse_voxel: float = 0.008
    """... and to this grid for the ICP of the many starts, m"""
    normal_radius: float = 0.015
    feature_radius: float = 0.03
    ransac_distance: float = 0.01
    ransac_iterations: int = 4000
    yaw_hypotheses: int = 12
    coarse_icp_distances: tuple[float, ...] = (0.012,)
    """correspondence distance of each ICP round of every start (on the coarse model), m"""
    fine_icp_distances: tuple[float, ...] = (0.006, 0.003)
    """... and of the rounds that refine the winning start (on the dense model), m"""
    track_icp_distances: tuple[float, ...] = (0.02, 0.008, 0.003)
    """ICP rounds of a tracked estimate from the previous pose (on the dense model), m: the first
    reaches a cup moved a centimetre or two since"""
    track_max_shift: float = 0.03
    """a cup whose points moved farther than this along the table since the last estimate is
    registered globally again instead of tracked (it may have been turned as well), m"""
    icp_iterations: int = 15
    inlier_distance: float = 0.005
    """an observed point within this of the fitted model counts toward fitness, m"""
    coverage_distance: float = 0.008
    """a visible model point with an observed point within this counts toward coverage, m
    (about twice the default camera's pixel footprint on the cup)"""
    min_points: int = 40
    """fewer observed cup points than this: no estimate"""
    min_confidence: float = 0.6
    min_yaw_margin: float = 0.04
    """confidence lead the best start needs over every start at least `distinct_yaw` away"""
    distinct_yaw_deg: float = 20.0
    min_handle_points: int = 4
    """the fitted handle must be backed by this many matched points (of the ~6 mm model grid) for
    the yaw to count as measured"""
    # segmentation-free isolation
    plane_distance: float = 0.004
    cluster_eps: float = 0.02
    """DBSCAN radius, m: about four pixel footprints, so that the wall seen outside and the wall seen
    inside over the rim stay one cluster"""
    cluster_min_points: int = 4
    cup_extent: tuple[float, float] = (0.04, 0.2)
    """a cluster whose bounding-box diagonal lies outside this range is not the cup, m"""
    support_gap: float = 0.01
    """a cluster whose lowest point is farther than this above the table does not stand on it, m"""
    crop: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    """world-frame box (min corner, max corner) the cup can be in; points outside are ignored"""
    upright_tolerance_deg: float = 30.0
    """RANSAC's guess adds starts of its own only when it tilts the cup more than this from upright"""
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """the support plane's normal in the world frame (the table's; world z in every RCGrasp scene)"""
    seed: int = 0


@dataclass(frozen=True)
class PerceptionConfig:
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    use_segmentation: bool = True
    """isolate the cup by the simulator's segmentation ids; off: table-plane removal and clustering
    (what a real RGB-D camera without instance masks allows)"""
    every: int = 0
    """re-estimate every this many steps (0: once per episode, at its start, when the arm is clear
    of the cup; the cup moves only once the hand touches it)"""
    cameras: tuple[str, ...] = (CAMERA,)
    """the depth cameras whose clouds are fused for each estimate (the env needs as many:
    `depth_cameras=2` adds "depth_camera_2")"""
    tracking: bool = True
    """within an episode, start each estimate from the last confident one (`CupTracker`) and
    register globally only when that fit fails"""




def perceived_env_kwargs(cameras: int = 2, every: int = 10) -> dict:
    """Env kwargs for a perceived target fused from `cameras` depth cameras, re-estimated (tracked)
    every `every` steps (0: at the episode's start only): what `rcgrasp eval --perceived` runs."""
    if cameras not in (1, 2) or every < 0:
        raise ValueError(f"a perceived target needs 1 or 2 cameras and every >= 0, got {cameras} and {every}")
    return dict(target_source="perceived", depth_cameras=cameras,
                perception=dict(cameras=list(CAMERAS[:cameras]), every=every, tracking=True))


def perception_config(value: PerceptionConfig | dict | None) -> PerceptionConfig:
    """The env's `perception=` argument as a config (see `config_argument`)."""
    return config_argument(PerceptionConfig, value, "perception config")
