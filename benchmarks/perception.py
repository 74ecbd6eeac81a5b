"""Cup pose estimates against the simulator's truth, ours beside open3d's textbook pipeline.

Seeded Task 1 scenes put the cup where the workspace does (position and handle yaw random), the
default depth camera (128 x 96) captures each once, and every method estimates from the same
clouds, one core, in one process:

- `ours`: `CupPoseEstimator` on the cup's segmented points (the simulator's ids), the default;
- `ours_no_segmentation`: the same from the whole cloud (table-plane removal and clustering);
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
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402

import ms_rcgrasp  # noqa: E402, F401
from ms_rcgrasp.perception.cup_model import fpfh, load_cup_model  # noqa: E402
from ms_rcgrasp.perception.estimator import CupPoseEstimator, pose_error  # noqa: E402
from ms_rcgrasp.perception.pointclouds import CameraCloud, capture_camera_cloud  # noqa: E402
from ms_rcgrasp.results import write_results  # noqa: E402

RESULT = Path(__file__).resolve().parent / "results" / "perception.json"
WRONG_M, WRONG_DEG = 0.01, 5.0
reg = o3d.pipelines.registration


def capture_scenes(n: int) -> list[tuple[CameraCloud, np.ndarray, int]]:
    env = gym.make("RCGrasp-FaceGraspDirection-v1", obs_mode="state", render_backend="cpu")
    scenes = []
    for seed in range(n):
        env.reset(seed=seed)
        raw = env.unwrapped
        truth = raw.cup.pose.to_transformation_matrix()[0].numpy().astype(np.float64)
        scenes.append((capture_camera_cloud(env), truth, raw.cup._objs[0].per_scene_id))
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


def measure(name: str, estimate, scenes) -> dict:
    """Run `estimate(cloud, cup_id) -> (pose | None, reason)` on every scene and summarise."""
    errors, seconds, reasons = [], [], {}
    for cloud, truth, cup_id in scenes:
        t0 = time.perf_counter()
        pose, reason = estimate(cloud, cup_id)
        seconds.append(time.perf_counter() - t0)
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
          f"{np.mean([(c.segmentation == i).sum() for c, _, i in scenes]):.0f} cup points on average")
    ours = CupPoseEstimator()

    def with_ids(cloud, cup_id):
        e = ours.estimate(cloud, cup_id)
        return e.pose, e.reason

    def without_ids(cloud, cup_id):
        e = ours.estimate(cloud)
        return e.pose, e.reason

    results = {
        "ours": measure("ours", with_ids, scenes),
        "ours_no_segmentation": measure("ours, no segmentation", without_ids, scenes),
        "open3d_reference": measure("open3d reference", lambda c, i: (open3d_reference(c, i), None), scenes),
        "open3d_upright": measure("open3d upright + ICP", lambda c, i: (open3d_upright(c, i), None), scenes),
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
    summary = {key: head[key] for key in ("median_trans_mm", "median_rot_deg", "success_rate", "failure_rate",
                                          "ms_per_estimate")}
    write_results(args.out, dict(
        **summary, wrong_rate=head["wrong_rate"], ratios=ratios, methods=results, capture_ms=capture_ms,
        camera="depth_camera 128 x 96, fov 54 deg, fixed beside the workspace",
        threads="one core (sched_setaffinity) and OMP_NUM_THREADS=" + os.environ["OMP_NUM_THREADS"],
        machine=f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
    ))


if __name__ == "__main__":
    main()
