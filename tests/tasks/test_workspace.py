"""The env's `workspace` kwarg from JSON configs: a dict of `Workspace` fields."""

import numpy as np
import pytest

from ms_rcgrasp.config_dicts import config_argument
from ms_rcgrasp.tasks.base_env import Workspace


def as_workspace(value):
    return config_argument(Workspace, value, "workspace")


def test_dict_gives_workspace_with_tuples():
    w = as_workspace({"robot_init_qpos_noise": 0.1, "cup_lateral": [-0.05, 0.05]})
    assert w == Workspace(robot_init_qpos_noise=0.1, cup_lateral=(-0.05, 0.05))


def test_none_and_workspace_pass_through():
    custom = Workspace(robot_init_qpos_noise=0.0)
    assert as_workspace(None) == Workspace() and as_workspace(custom) is custom


def test_unknown_field_is_named():
    with pytest.raises(ValueError, match="robot_init_noise"):
        as_workspace({"robot_init_noise": 0.1})


def test_wrong_type_is_an_error():
    with pytest.raises(TypeError, match="workspace"):
        as_workspace(0.1)


def test_env_takes_the_dict(task_env):
    """Widened start noise (as a training config sets it) reaches the arm's start configuration."""
    still = task_env("RCGrasp-FaceGraspDirection-v1", workspace={"robot_init_qpos_noise": 0.0})
    still.reset(seed=0)
    rest = still.unwrapped.agent.keyframes["rest"].qpos[:6]
    assert np.allclose(still.unwrapped.agent.robot.get_qpos()[0, :6].numpy(), rest, atol=1e-6)
    wide = task_env("RCGrasp-FaceGraspDirection-v1", workspace={"robot_init_qpos_noise": 0.2})
    wide.reset(seed=0)
    assert np.abs(wide.unwrapped.agent.robot.get_qpos()[0, :6].numpy() - rest).max() > 0.05
