"""The cup: stable on the table, grasp data consistent with its handle geometry."""

from __future__ import annotations

import numpy as np
import pytest
import sapien
import torch
import trimesh
from mani_skill.utils.structs.pose import Pose
from scipy.spatial import cKDTree

from ms_rcgrasp.objects.cup import grasp_frame_world, grasp_pose_world, load_cup_spec
from ms_rcgrasp.paths import CUP_DIR
from ms_rcgrasp.tasks.base_env import RCGraspBaseEnv


@pytest.fixture
def scene_env():
    env = RCGraspBaseEnv(obs_mode="state_dict", reward_mode="none", render_backend="cpu")
    env.reset(seed=0)
    yield env
    env.close()


def _surface_points(mesh_file: str, n: int = 50_000) -> np.ndarray:
    mesh = trimesh.load(CUP_DIR / mesh_file, force="mesh")
    return trimesh.sample.sample_surface(mesh, n, seed=0)[0]


@pytest.mark.parametrize("yaw", [0.0, 1.3, 2.9])
def test_dropped_cup_comes_to_rest_within_one_second_and_then_stays(scene_env, yaw):
    env = scene_env
    q = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
    env.cup.set_pose(Pose.create_from_pq(torch.tensor([[-0.16, 0.05, 0.05]]), torch.tensor([q])))
    steps_per_second = env.control_freq
    for _ in range(steps_per_second):
        env.step(torch.zeros(7))
    assert env.cup.linear_velocity.norm() < 5e-3 and env.cup.angular_velocity.norm() < 5e-2
    rested = env.cup.pose.p.clone()
    for _ in range(2 * steps_per_second):
        env.step(torch.zeros(7))
    assert (env.cup.pose.p - rested).norm().item() < 1e-3
    upright = env.cup.pose.to_transformation_matrix()[0, :3, 2]
    assert upright[2] > 0.999, "the cup must stand upright"
    assert abs(env.cup.pose.p[0, 2].item()) < 2e-3, "the cup's bottom must rest on the table top"


def test_cup_mass_is_that_of_a_ceramic_mug(scene_env):
    mass = scene_env.cup.get_mass()[0].item()
    assert mass == pytest.approx(load_cup_spec().mass, rel=0.02)
    assert 0.2 <= mass <= 0.4


def test_collision_decomposition_loads_every_convex_part(scene_env):
    body = scene_env.cup._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    shapes = body.get_collision_shapes()
    text = (CUP_DIR / "cup_collision.obj").read_text()
    assert len(shapes) == text.count("\no part_") >= 8


def test_grasp_point_lies_in_the_handle_surface_region():
    spec = load_cup_spec()
    handle = _surface_points("handle.obj")
    whole = _surface_points("cup_visual.obj")
    distance, _ = cKDTree(handle).query(spec.grasp_point)
    # inside the handle's tube: within one tube radius of its surface (plus sampling slack)
    assert distance <= spec.grasp_width / 2 + 1e-3
    # and the nearest cup surface there is the handle's, not the body's
    nearest_body = np.min(np.linalg.norm(whole[np.linalg.norm(whole[:, :2], axis=1) <= spec.outer_radius + 1e-4]
                                         - spec.grasp_point, axis=1))
    assert nearest_body > 0.015


def test_grasp_direction_and_closing_axis_are_orthonormal():
    spec = load_cup_spec()
    assert np.linalg.norm(spec.approach_direction) == pytest.approx(1.0)
    assert np.linalg.norm(spec.closing_axis) == pytest.approx(1.0)
    assert spec.approach_direction @ spec.closing_axis == pytest.approx(0.0)
    np.testing.assert_allclose(spec.grasp_rotation.T @ spec.grasp_rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(spec.grasp_rotation) == pytest.approx(1.0)


def test_open_gripper_fits_around_the_handle():
    from ms_rcgrasp.agents.rcgrasp_arm import FINGER_RANGE

    assert 2 * FINGER_RANGE[1] > load_cup_spec().grasp_width * 2


def test_grasp_frame_follows_the_cup_pose():
    spec = load_cup_spec()
    yaw = 0.7
    pose = Pose.create_from_pq(torch.tensor([[0.1, -0.2, 0.0]]), torch.tensor([[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]]))
    point, approach, closing = grasp_frame_world(pose, spec)
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    np.testing.assert_allclose(point[0].numpy(), [0.1, -0.2, 0.0] + rot @ spec.grasp_point, atol=1e-6)
    np.testing.assert_allclose(approach[0].numpy(), rot @ spec.approach_direction, atol=1e-6)
    np.testing.assert_allclose(closing[0].numpy(), rot @ spec.closing_axis, atol=1e-6)
    grasp = grasp_pose_world(pose, spec).to_transformation_matrix()[0].numpy()
    np.testing.assert_allclose(grasp[:3, 3], point[0].numpy(), atol=1e-6)
    np.testing.assert_allclose(grasp[:3, 2], approach[0].numpy(), atol=1e-6)
    np.testing.assert_allclose(grasp[:3, 1], closing[0].numpy(), atol=1e-6)
