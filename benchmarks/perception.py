"""Cup pose estimates against the simulator's truth, ours beside open3d's textbook pipeline.

Seeded Task 1 scenes put the cup where the workspace does (position and handle yaw random), two
depth cameras (128 x 96: the default one and its mirror across the workspace, `depth_cameras=2`)
capture each once, and every method estimates from the same clouds, one core, in one process:

- `ours`: `CupPoseEstimator` on the cup's segmented points (the simulator's ids), the default
  camera alone (the paper's one sensor);
- `ours_two_cameras`: the same on both cameras' clouds fused (the chosen set-up);
- `ours_two_cameras_tracked`: the cup then moved by 1 cm and captured again, estimated by a
  `CupTracker` that found it in the first capture (ICP from there; a global registration only
  if that fit is lost): the estimate in the loop;
- `ours_no_segmentation`, `ours_two_cameras_no_segmentation`: from the whole clouds (table-plane
  removal and clustering);
- `open3d_reference`: open3d's documented global registration (FPFH + RANSAC, then point-to-plane
  ICP, voxel 5 mm, as in its "Global registration" tutorial) on the segmented points. It always
  returns a pose; counting it as an estimate every time shows what our "no estimate" saves;
- `open3d_upright`: the fair reference: the same prior ours has (the cup stands upright on the
  table, only its position and yaw are unknown) and multi-start point-to-plane ICP through
  open3d's own API (12 yaw starts at the observed points' centre, the best fitness wins), on the
  segmented points. What separates it from ours is our estimator's design: the handle deciding
  the yaw, the coverage test and the refusal to guess.

Every method is scored over all scenes: *success* = an estimate within 1 cm and 5 degrees (no
estimate counts as a miss), *wrong* = a confident estimate beyond them (worse than no answer: it
would pass into the state), *no estimate* = declined. Error percentiles are over the estimates a
method gave.

    python benchmarks/perception.py [--scenes 100]      (or: rcgrasp bench perception)

writes benchmarks/results/perception.json; the README's table quotes it.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # "one core": before open3d starts its OpenMP pool

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402
import sapien  # noqa: E402

import ms_rcgrasp  # noqa: E402, F401
from ms_rcgrasp.perception.cup_model import fpfh, load_cup_model  # noqa: E402
from ms_rcgrasp.perception.estimator import CupPoseEstimator, pose_error  # noqa: E402
from ms_rcgrasp.perception.pointclouds import CameraCloud, capture_views  # noqa: E402
from ms_rcgrasp.perception.tracker import CupTracker  # noqa: E402
from ms_rcgrasp.results import write_results  # noqa: E402

RESULT = Path(__file__).resolve().parent / "results" / "perception.json"
WRONG_M, WRONG_DEG = 0.01, 5.0
reg = o3d.pipelines.registration


CAMERAS = ("depth_camera", "depth_camera_2")
MOVE_M = 0.01


@dataclass(frozen=True)
class Scene:
    views: list[CameraCloud]
    """one cloud per camera of `CAMERAS`"""
    truth: np.ndarray
    cup_id: int
    moved_views: list[CameraCloud]
    """the same scene with the cup moved by `MOVE_M` on the table"""
    moved_truth: np.ndarray

    @property
    def cloud(self) -> CameraCloud:
        """the default camera's: what the one-camera methods see"""
        return self.views[0]


def capture_scenes(n: int) -> list[Scene]:
    env = gym.make("RCGrasp-FaceGraspDirection-v1", obs_mode="state", render_backend="cpu", depth_cameras=2)
    rng, scenes = np.random.default_rng(0), []
    for seed in range(n):
        env.reset(seed=seed)
        raw = env.unwrapped
        truth = raw.cup.pose.to_transformation_matrix()[0].numpy().astype(np.float64)
        views = capture_views(env, CAMERAS)[0]
        heading = rng.uniform(0, 2 * np.pi)
        raw.cup.set_pose(sapien.Pose(p=truth[:3, 3] + MOVE_M * np.array([np.cos(heading), np.sin(heading), 0.0]),
                                     q=raw.cup.pose.q[0].numpy()))
        moved = raw.cup.pose.to_transformation_matrix()[0].numpy().astype(np.float64)
        scenes.append(Scene(views, truth, raw.cup._objs[0].per_scene_id, capture_views(env, CAMERAS)[0], moved))
    env.close()
    return scenes


def open3d_reference(cloud: CameraCloud, cup_id: int, voxel: float = 0.005) -> np.ndarray:
    """open3d's tutorial pipeline: model -> observed by FPFH RANSAC, then point-to-plane ICP."""
    model = load_cup_model().dense.voxel_down_sample(voxel)
    observed = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points[cloud.segmentation == cup_id]))
    observed = observed.voxel_down_sample(voxel)
    observed.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
    distance = 1.5 * voxel
    result = reg.registration_ransac_based_on_feature_matching(
        model, observed, fpfh(model, 5 * voxel), fpfh(observed, 5 * voxel), True, distance,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(distance)],
        reg.RANSACConvergenceCriteria(100000, 0.999))
    refined = reg.registration_icp(model, observed, 0.4 * voxel, result.transformation,
                                   reg.TransformationEstimationPointToPlane())
    return np.asarray(refined.transformation)


def open3d_upright(cloud: CameraCloud, cup_id: int, starts: int = 12, voxel: float = 0.005) -> np.ndarray:
    """Upright-prior multi-start ICP: yaw starts about the table normal at the observed centre."""
    model = load_cup_model().dense.voxel_down_sample(voxel)
    observed = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points[cloud.segmentation == cup_id]))
    observed = observed.voxel_down_sample(voxel)
    observed.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
    centre = np.asarray(observed.points).mean(0)
    best, best_key = np.eye(4), (-1.0, 0.0)
    for yaw in np.linspace(0.0, 2 * np.pi, starts, endpoint=False):
        start = np.eye(4)
        start[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        start[:2, 3] = centre[:2]  # on the table: z = 0 is the cup's bottom
        coarse = reg.registration_icp(model, observed, 0.02, start, reg.TransformationEstimationPointToPlane())
        fine = reg.registration_icp(model, observed, 0.4 * voxel, coarse.transformation,
                                    reg.TransformationEstimationPointToPlane())
        key = (fine.fitness, -fine.inlier_rmse)
        if key > best_key:
            best, best_key = np.asarray(fine.transformation), key
    return best


def measure(name: str, estimate, scenes: list[Scene], moved: bool = False) -> dict:
    """Run `estimate(scene) -> (pose | None, reason)` on every scene, timed, and summarise against
    the scene's truth (`moved`: the moved cup's; the estimate times itself then, see `tracked`)."""
    errors, seconds, reasons = [], [], {}
    for scene in scenes:
        t0 = time.perf_counter()
        pose, reason, *timed = estimate(scene)
        seconds.append(timed[0] if timed else time.perf_counter() - t0)
        truth = scene.moved_truth if moved else scene.truth
        if pose is None:
            key = reason.split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
        else:
            errors.append(pose_error(pose, truth))
    n = len(scenes)
    trans = np.array([e[0] for e in errors]) * 1000
    rot = np.degrees([e[1] for e in errors])
    wrong = int(np.sum((trans > WRONG_M * 1000) | (rot > WRONG_DEG))) if errors else 0
    out = dict(
        scenes=n, estimates=len(errors), success_rate=(len(errors) - wrong) / n, failure_rate=(n - len(errors)) / n,
        wrong_rate=wrong / n,
        median_trans_mm=_pct(trans, 50), p90_trans_mm=_pct(trans, 90),
        median_rot_deg=_pct(rot, 50), p90_rot_deg=_pct(rot, 90),
        ms_per_estimate=1000 * float(np.median(seconds)), p90_ms_per_estimate=1000 * float(np.percentile(seconds, 90)),
        no_estimate_reasons=reasons,
    )
    print(f"{name:22s} success {out['success_rate']:5.1%}  no estimate {out['failure_rate']:5.1%}  "
          f"wrong {out['wrong_rate']:5.1%}  "
          f"error median {out['median_trans_mm']:.2f} mm {out['median_rot_deg']:.2f} deg  "
          f"(p90 {out['p90_trans_mm']:.2f} mm {out['p90_rot_deg']:.2f} deg)  {out['ms_per_estimate']:.0f} ms")
    return out


def _pct(values: np.ndarray, q: float) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", type=int, default=100)
    parser.add_argument("--quick", action="store_true", help="a few scenes (tests)")
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args()
    if args.quick:
        args.scenes = 4
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, whatever threads start
    t0 = time.perf_counter()
    scenes = capture_scenes(args.scenes)
    capture_ms = 1000 * (time.perf_counter() - t0) / args.scenes
    print(f"{args.scenes} scenes captured ({capture_ms:.0f} ms each incl. reset), "
          f"{np.mean([(s.cloud.segmentation == s.cup_id).sum() for s in scenes]):.0f} cup points on average "
          f"from the default camera, {np.mean([sum((v.segmentation == s.cup_id).sum() for v in s.views) for s in scenes]):.0f} from both")
    ours = CupPoseEstimator()

    def estimated(views, cup_id=None):
        e = ours.estimate(views, cup_id)
        return e.pose, e.reason

    def tracked(scene: Scene):
        """The moved cup's estimate by a tracker that found it before the move (timed alone)."""
        tracker = CupTracker(ours)
        tracker.estimate(scene.views, scene.cup_id)
        t0 = time.perf_counter()
        e = tracker.estimate(scene.moved_views, scene.cup_id)
        return e.pose, e.reason, time.perf_counter() - t0

    results = {
        "ours": measure("ours, one camera", lambda s: estimated(s.cloud, s.cup_id), scenes),
        "ours_two_cameras": measure("ours, two cameras", lambda s: estimated(s.views, s.cup_id), scenes),
        "ours_two_cameras_tracked": measure("ours, two, tracked", tracked, scenes, moved=True),
        "ours_no_segmentation": measure("ours, one, no segm.", lambda s: estimated(s.cloud), scenes),
        "ours_two_cameras_no_segmentation": measure("ours, two, no segm.", lambda s: estimated(s.views), scenes),
        "open3d_reference": measure("open3d reference", lambda s: (open3d_reference(s.cloud, s.cup_id), None), scenes),
        "open3d_upright": measure("open3d upright + ICP", lambda s: (open3d_upright(s.cloud, s.cup_id), None), scenes),
    }
    head, reference = results["ours"], results["open3d_reference"]
    upright = results["open3d_upright"]
    ratios = dict(
        reference_over_ours_median_trans=reference["median_trans_mm"] / head["median_trans_mm"],
        reference_over_ours_median_rot=reference["median_rot_deg"] / head["median_rot_deg"],
        reference_over_ours_time=reference["ms_per_estimate"] / head["ms_per_estimate"],
        upright_over_ours_time=upright["ms_per_estimate"] / head["ms_per_estimate"],
        ours_minus_upright_success=head["success_rate"] - upright["success_rate"],
        upright_minus_ours_wrong=upright["wrong_rate"] - head["wrong_rate"],
    )
    print(f"open3d reference / ours: median translation error {ratios['reference_over_ours_median_trans']:.1f}x, "
          f"rotation {ratios['reference_over_ours_median_rot']:.1f}x, time {ratios['reference_over_ours_time']:.2f}x; "
          f"reference wrong {reference['wrong_rate']:.0%} vs ours {head['wrong_rate']:.0%}")
    print(f"over all {args.scenes} scenes: success ours {head['success_rate']:.0%}, upright ICP {upright['success_rate']:.0%}, "
          f"tutorial {reference['success_rate']:.0%}; confident wrong answers ours {head['wrong_rate']:.0%}, upright ICP "
          f"{upright['wrong_rate']:.0%}, tutorial {reference['wrong_rate']:.0%}")
    two, loop = results["ours_two_cameras"], results["ours_two_cameras_tracked"]
    print(f"two cameras: success {two['success_rate']:.0%} ({two['ms_per_estimate']:.0f} ms a global registration), "
          f"tracked after a 1 cm move {loop['success_rate']:.0%} in {loop['ms_per_estimate']:.0f} ms")
    summary = {key: head[key] for key in ("median_trans_mm", "median_rot_deg", "success_rate", "failure_rate",
                                          "ms_per_estimate")}
    write_results(args.out, dict(
        **summary, wrong_rate=head["wrong_rate"], ratios=ratios, methods=results, capture_ms=capture_ms,
        camera_setups=dict(one="depth_camera", two=" + ".join(CAMERAS)), move_m=MOVE_M,
        camera="depth_camera 128 x 96, fov 54 deg, fixed beside the workspace; depth_camera_2 its mirror across it",
        threads="one core (sched_setaffinity) and OMP_NUM_THREADS=" + os.environ["OMP_NUM_THREADS"],
        machine=f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
    ))


if __name__ == "__main__":
    main()
