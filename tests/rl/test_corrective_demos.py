"""Corrective demo frames: the arm's kinematic model reproduces the recorded states and actions,
and a copy with the arm moved off the operator's path is labelled with the IK back toward the
operator's target."""

from __future__ import annotations

import numpy as np
import pytest

from ms_rcgrasp.rl.corrective_demos import CorrectiveConfig, arm_model, corrective_copies, with_corrective_copies
from ms_rcgrasp.demos.dataset import DemoSet


@pytest.fixture(scope="module")
def demos(recorded_demos):
    return DemoSet(recorded_demos[0])


def test_the_arm_model_reproduces_the_recorded_states_and_actions(demos):
    model = arm_model()
    steps = demos.task_steps(0)[0]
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
    steps = demos.task_steps(0)[0]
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
