"""Helpers for driving the task envs with scripted IK motions."""

from __future__ import annotations

import numpy as np
import pytest

from ms_rcgrasp.scripted import IKExpert

ALL_ENV_IDS = ["RCGrasp-FaceGraspDirection-v1", "RCGrasp-ApproachGraspPoint-v1", "RCGrasp-CloseHand-v1",
               "RCGrasp-Grasp-v1"]


@pytest.fixture
def task_env(make_env):
    """A state-obs, pd_joint_vel task env with raw (unnormalised) dense rewards."""

    def factory(env_id: str, **kwargs):
        kwargs.setdefault("obs_mode", "state")
        kwargs.setdefault("control_mode", "pd_joint_vel")
        kwargs.setdefault("reward_mode", "dense")
        return make_env(env_id, **kwargs)

    return factory


def drive(env, target_fn, gripper: float = 1.0, steps: int = 60, until=None):
    """Step `env` with IK toward `target_fn(expert)` (a 4x4 base-frame pose); stop when `until(info)`
    holds or the episode ends. Returns the list of (reward, info) per step."""
    expert = IKExpert(env)
    history = []
    for _ in range(steps):
        _, reward, terminated, truncated, info = env.step(expert.action_to(target_fn(expert), gripper))
        history.append((float(reward[0]), info))
        if (until is not None and until(info)) or bool(terminated[0]) or bool(truncated[0]):
            break
    return history


def offset(pose: np.ndarray, xyz) -> np.ndarray:
    out = pose.copy()
    out[:3, 3] += np.asarray(xyz, dtype=float)
    return out
