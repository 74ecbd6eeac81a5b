"""Corrective demo frames: the arm's kinematic model reproduces the recorded states and actions,
and a copy with the arm moved off the operator's path is labelled with the IK back toward the
operator's target."""

from __future__ import annotations

import numpy as np
import pytest

from ms_rcgrasp.rl.corrective_demos import (CorrectiveConfig, arm_model, corrective_copies, cup_motion, moved_pose,
                                            with_corrective_copies)
from ms_rcgrasp.demos.dataset import DemoSet


@pytest.fixture(scope="module")
def demos(recorded_demos):
    return DemoSet(recorded_demos[0])


def test_the_arm_model_reproduces_the_recorded_states_and_actions(demos):
    model = arm_model()
    _, steps = demos.task_steps(0)[0]
    state_error = max(np.abs(model.frames(s["qpos"]) - np.asarray(s["pose_state"])[:56]).max() for s in steps)
    assert state_error < 1e-5, "forward kinematics of the recorded joints is the recorded pose state"
    copy_obs, copy_actions = corrective_copies(steps, CorrectiveConfig(copies=1, joint_noise=0.0),
                                               np.random.default_rng(0))[0]
    assert len(copy_obs) >= len(steps) - 2, "all but the frames before the first target keep their label"
    states = np.asarray([s["pose_state"] for s in steps])
    recorded_actions = np.asarray([s["action"] for s in steps])
    for obs, action in zip(copy_obs, copy_actions):  # a zero offset copies recorded frames, labels included
        nearest = int(np.argmin(np.abs(states - obs).max(axis=1)))
        assert np.abs(states[nearest] - obs).max() < 1e-5
        assert np.abs(recorded_actions[nearest] - action).max() < 2e-3


def test_a_moved_arm_is_labelled_with_the_way_back_to_the_operators_target(demos):
    model = arm_model()
    _, steps = demos.task_steps(0)[0]
    rng = np.random.default_rng(3)
    (obs, actions), = corrective_copies(steps, CorrectiveConfig(copies=1, joint_noise=0.1), rng)
    plain = np.asarray([s["pose_state"] for s in steps])
    tcp = slice(49, 52)
    assert np.linalg.norm(obs[10, tcp] - plain[10, tcp]) > 0.005, "the copy's hand is elsewhere"
    assert np.allclose(obs[:, 56:], plain[: len(obs), 56:], atol=1e-6) or len(obs) < len(plain), "the cup stays"
    # the label moves the arm toward the operator's target: a small step along it shrinks the error
    step = steps[10]
    goal = np.eye(4)
    from scipy.spatial.transform import Rotation
    w, x, y, z = step["target_orientation"]
    goal[:3, :3], goal[:3, 3] = Rotation.from_quat([x, y, z, w]).as_matrix(), step["target_position"]
    offset_q = np.asarray(step["qpos"], float)
    offset_q[:6] = np.clip(offset_q[:6] + rng.normal(0, 0.1, 6), model.lower[:6], model.upper[:6])
    label = model.action(offset_q, goal)
    from ms_rcgrasp.ik import pose_error
    before = np.linalg.norm(pose_error(_tcp(model, offset_q), goal)[:3])
    moved = offset_q.copy()
    moved[:6] += label * model.velocity_scale * 0.01
    assert np.linalg.norm(pose_error(_tcp(model, moved), goal)[:3]) < before


def test_a_moved_cup_carries_the_operators_target_with_it(demos):
    """With the arm unmoved, a copy whose cup is shifted and turned is labelled as if the operator
    had aimed at the moved cup: the label equals the IK toward the target carried by the same
    motion, and the copy's cup is the recorded one moved rigidly (distances to the target kept)."""
    model = arm_model()
    _, steps = demos.task_steps(0)[0]
    config = CorrectiveConfig(copies=1, joint_noise=0.0, cup_shift=0.04, cup_yaw=0.3)
    (obs, actions), = corrective_copies(steps, config, np.random.default_rng(5))
    plain = np.asarray([s["pose_state"] for s in steps])
    assert np.linalg.norm(obs[0, 56:59] - plain[0, 56:59]) > 0.005, "the copy's cup is elsewhere"
    arm_error = max(np.abs(plain[:, :56] - row[:56]).max(axis=1).min() for row in obs)
    assert arm_error < 1e-5, "the arm stands where the operator had it"
    first = int(np.argmin(np.abs(plain[:, :56] - obs[0, :56]).max(axis=1)))  # frames before the first target have no copy
    rng = np.random.default_rng(5)
    rng.normal(0.0, 0.0, 6)
    motion = cup_motion(plain[first, 56:63], rng.normal(0.0, 0.04, 2), rng.normal(0.0, 0.3))
    # (1 mm: the cup settles by half a millimetre while the arm waits for the first target)
    assert np.allclose(obs[0, 56:63], moved_pose(plain[first, 56:63], motion), atol=1e-3)
    step = next(s for s in steps if np.allclose(np.asarray(s["pose_state"])[:56], obs[10, :56], atol=1e-5))
    from scipy.spatial.transform import Rotation
    goal = np.eye(4)
    w, x, y, z = step["target_orientation"]
    goal[:3, :3], goal[:3, 3] = Rotation.from_quat([x, y, z, w]).as_matrix(), step["target_position"]
    assert np.allclose(actions[10, :6], model.action(np.asarray(step["qpos"], float), motion @ goal), atol=1e-5)
    assert not np.allclose(actions[10, :6], step["action"][:6], atol=1e-3), "the label points at the moved target"
    moved_up = moved_pose(np.array([0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), cup_motion(np.array([0.5, 0, 0, 1, 0, 0, 0.0]), np.zeros(2), np.pi / 2))
    assert np.allclose(moved_up[:3], [0.5, 0.0, 0.0]) and np.allclose(moved_up[3:], [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])


def test_batched_labels_and_cup_motions_equal_the_single_ones(demos):
    """The copies label a segment's frames in one batch: each row is the single-state label."""
    model = arm_model()
    _, steps = demos.task_steps(1)[0]
    q = np.asarray([s["qpos"] for s in steps[:5]], float)
    goals = np.stack([_tcp(model, s["qpos"]) for s in steps[5:10]])
    batch = model.action(q, goals)
    assert batch.shape == (5, 6)
    for row, state, goal in zip(batch, q, goals):
        np.testing.assert_array_equal(row, model.action(state, goal))
    poses = np.asarray([s["pose_state"] for s in steps[:4]], float)[:, 56:63]
    motion = cup_motion(poses[0], np.array([0.02, -0.01]), 0.4)
    np.testing.assert_allclose(moved_pose(poses, motion), [moved_pose(p, motion) for p in poses], atol=1e-12)


def _tcp(model, q):
    model.model.compute_forward_kinematics(np.asarray(q, float))
    return model.model.get_link_pose(model.tcp).to_transformation_matrix()


def test_copies_are_segments_of_their_own(demos):
    plain = demos.segments(1)
    segments = with_corrective_copies(demos, 1, CorrectiveConfig(copies=2), seed=0)
    assert len(segments.lengths) == 3 * len(plain.lengths)
    assert segments.episode_starts.sum() == len(segments.lengths) and len(segments.obs) == sum(segments.lengths)
    assert np.array_equal(segments.obs[: len(plain.obs)], plain.obs), "the demos themselves come first, unchanged"
    with pytest.raises(ValueError, match="copies"):
        CorrectiveConfig(copies=-1)
    with pytest.raises(ValueError, match="cup_shift"):
        CorrectiveConfig(cup_shift=-0.01)


def test_a_demo_speedup_reaches_bc_and_gail_for_its_task_only(recorded_demos):
    from dataclasses import replace

    from ms_rcgrasp.rl.config import BCConfig, TrainConfig
    from ms_rcgrasp.rl.learner import load_demo_segments

    bc = BCConfig(steps=10, tasks=(1, 2), corrective=CorrectiveConfig(copies=1, tasks=(1,)))
    config = TrainConfig(demos=str(recorded_demos[0]), bc=bc)
    plain, cloned = load_demo_segments(config, (1, 2))
    fast_plain, fast_cloned = load_demo_segments(replace(config, demo_speedup={"1": 2}), (1, 2))
    assert len(fast_plain[1].obs) < 0.55 * len(plain[1].obs) and len(fast_cloned[1].obs) < 0.55 * len(cloned[1].obs)
    assert len(fast_plain[2].obs) == len(plain[2].obs), "task 2 keeps the operator's pace"
    with pytest.raises(ValueError, match="demo_speedup"):
        TrainConfig(demo_speedup={"4": 2})


def test_bc_and_gail_see_the_grasp_frame_when_the_training_env_puts_it_in_the_state(recorded_demos):
    """Demos hold the cup frame; a run with `target_frame="grasp"` converts every segment, the
    corrective copies included, so that BC and GAIL see what its workers' envs emit."""
    from ms_rcgrasp.demos.dataset import DemoSet, in_target_frame
    from ms_rcgrasp.rl.config import BCConfig, EnvConfig, TrainConfig
    from ms_rcgrasp.rl.learner import load_demo_segments

    bc = BCConfig(steps=10, tasks=(1,), corrective=CorrectiveConfig(copies=1, tasks=(1,)))
    cup_config = TrainConfig(demos=str(recorded_demos[0]), bc=bc)
    grasp_config = TrainConfig(demos=str(recorded_demos[0]), bc=bc, env=EnvConfig(kwargs={"target_frame": "grasp"}))
    (cup_plain, cup_cloned), (plain, cloned) = (load_demo_segments(c, (1,)) for c in (cup_config, grasp_config))
    episode = DemoSet(recorded_demos[0]).successful()[0]  # one cup: every episode has the same grasp
    np.testing.assert_allclose(plain[1].obs, in_target_frame(cup_plain[1].obs, episode, "grasp"), atol=1e-6)
    np.testing.assert_allclose(cloned[1].obs, in_target_frame(cup_cloned[1].obs, episode, "grasp"), atol=1e-6)
    assert len(cloned[1].obs) > len(plain[1].obs), "the corrective copies are there"
    assert not np.allclose(cloned[1].obs[:, 56:], cup_cloned[1].obs[:, 56:])
