"""A saved env state replays exactly: get_state_dict -> 30 steps -> set_state_dict -> the same 30
steps gives the same observations (resets to demo frames, pools and ManiSkill's
`replay_trajectory --use-env-states` rely on it)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import ms_rcgrasp  # noqa: F401


ALL_ENVS = ("RCGrasp-FaceGraspDirection-v1", "RCGrasp-ApproachGraspPoint-v1", "RCGrasp-CloseHand-v1", "RCGrasp-Grasp-v1")


def _round_trip(env_id: str, closing: bool) -> list[float]:
    """Per step, the largest observation difference between a run and its replay from the saved state."""
    env = gym.make(env_id, obs_mode="state", control_mode="pd_joint_vel", render_backend="cpu")
    try:
        env.reset(seed=3)
        rng = np.random.default_rng(0)

        def action():
            a = rng.uniform(-0.3, 0.3, 7)
            a[6] = -1.0 if closing else a[6]  # Task 3: the fingers close on the handle (contacts)
            return torch.as_tensor(a, dtype=torch.float32)

        for _ in range(5):
            env.step(action())
        actions = [action() for _ in range(30)]
        state = env.unwrapped.get_state_dict()
        first = [env.step(a)[0] for a in actions]
        env.unwrapped.set_state_dict(state)
        again = [env.step(a)[0] for a in actions]
        return [float((a - b).abs().max()) for a, b in zip(first, again)]
    finally:
        env.close()


@pytest.mark.parametrize("env_id", ALL_ENVS)
def test_a_state_round_trip_reproduces_30_steps(env_id):
    worst = max(_round_trip(env_id, closing=False))
    assert worst < 1e-5, f"{env_id}: the replay drifted by {worst:.2e}"


def test_with_the_fingers_pressing_the_handle_the_replay_stays_close_not_exact():
    """PhysX keeps contact state (persistent manifolds, friction anchors) that no state dict
    carries: setting the very state the scene is in changes the next contact solve. With the
    fingers closing on the handle the cup replays within about 3 cm after 30 steps (measured:
    3.4e-2 at step 30, 7.5e-4 after one step), the arm within a millimetre; two resets with the
    same seed and actions are exact (docs/tasks.md, *State round trips*)."""
    drift = _round_trip("RCGrasp-CloseHand-v1", closing=True)
    assert drift[0] < 2e-3 and max(drift) < 0.1


def test_a_saved_gripper_target_does_not_move_with_later_steps():
    env = gym.make("RCGrasp-FaceGraspDirection-v1", obs_mode="state", control_mode="pd_joint_vel", render_backend="cpu")
    try:
        env.reset(seed=0)
        saved = env.unwrapped.get_state_dict()["controller"]["gripper"]["target_qpos"].clone()
        state = env.unwrapped.get_state_dict()
        env.step(torch.tensor([0, 0, 0, 0, 0, 0, -1.0]))
        assert torch.equal(state["controller"]["gripper"]["target_qpos"], saved)
    finally:
        env.close()
