"""The 63-dim pose state: layout, frames and canonical quaternions."""

from __future__ import annotations

import numpy as np
import torch
from mani_skill.utils.structs.pose import Pose

from ms_rcgrasp.tasks.pose_state import FRAME_NAMES, canonical_quaternion, frame_slice, pose_state


def test_layout_is_nine_frames_of_seven():
    assert len(FRAME_NAMES) == 9 and FRAME_NAMES[-2:] == ("tcp", "target")
    assert frame_slice("target") == slice(56, 63)


def test_canonical_quaternion_keeps_the_rotation_and_makes_w_non_negative():
    q = torch.tensor([[-0.5, 0.5, -0.5, 0.5], [0.5, 0.5, 0.5, 0.5]])
    out = canonical_quaternion(q)
    assert torch.all(out[:, 0] >= 0)
    torch.testing.assert_close(out[0], -q[0])
    torch.testing.assert_close(out[1], q[1])


def test_frames_are_relative_to_the_base():
    base = Pose.create_from_pq(torch.tensor([[1.0, 2.0, 0.0]]), torch.tensor([[np.cos(0.4), 0, 0, np.sin(0.4)]]))
    frames = [base * Pose.create_from_pq(torch.tensor([[0.1 * i, 0.0, 0.2]])) for i in range(9)]
    state = pose_state(base, frames)
    assert state.shape == (1, 63)
    for i in range(9):
        torch.testing.assert_close(state[0, 7 * i: 7 * i + 3], torch.tensor([0.1 * i, 0.0, 0.2]), atol=1e-6, rtol=0)
        torch.testing.assert_close(state[0, 7 * i + 3: 7 * i + 7], torch.tensor([1.0, 0, 0, 0]), atol=1e-6, rtol=0)


def test_env_state_matches_the_simulators_poses(task_env):
    env = task_env("RCGrasp-Grasp-v1")
    obs, _ = env.reset(seed=0)
    raw = env.unwrapped
    base = raw.agent.robot.pose.p[0]
    tcp = raw.agent.tcp_pose
    torch.testing.assert_close(obs[0, frame_slice("tcp")][:3], tcp.p[0] - base, atol=1e-5, rtol=0)
    torch.testing.assert_close(obs[0, frame_slice("target")][:3], raw.cup.pose.p[0] - base, atol=1e-5, rtol=0)
    link1 = raw.agent.robot.links_map["link1"].pose.p[0]
    torch.testing.assert_close(obs[0, frame_slice("joint1")][:3], link1 - base, atol=1e-5, rtol=0)
