"""Shared fixtures: simulator-backed envs are created per test (CPU sim allows one env per process
at a time cheaply) and always closed."""

from __future__ import annotations

import gymnasium as gym
import mani_skill.envs  # noqa: F401  (registers Empty-v1, PickCube-v1)
import pytest

import ms_rcgrasp  # noqa: F401  (registers our agent and envs)


@pytest.fixture
def make_env():
    """Factory for ManiSkill envs that closes everything it made when the test ends."""
    made = []

    def factory(env_id: str, **kwargs):
        kwargs.setdefault("render_backend", "cpu")
        env = gym.make(env_id, **kwargs)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()


@pytest.fixture
def arm_env(make_env):
    """The rcgrasp_arm alone in ManiSkill's Empty-v1 scene, velocity controlled."""
    env = make_env("Empty-v1", robot_uids="rcgrasp_arm", control_mode="pd_joint_vel")
    env.reset(seed=0)
    return env


@pytest.fixture(scope="session")
def recorded_demos(tmp_path_factory):
    """(folder, summary): three demonstrations by the scripted operator in its own process, over
    Zenoh, lockstep; shared read-only by the teleop and learning tests."""
    from ms_rcgrasp.teleop.record import record_demos

    from .net import free_endpoint

    folder = tmp_path_factory.mktemp("demos")
    return folder, record_demos(folder, episodes=3, seed=11, endpoint=free_endpoint(), session="ci")


@pytest.fixture(scope="session")
def lab(tmp_path_factory):
    """A lab folder: its CA and one certificate per role (two workers, two operators), read-only."""
    from ms_rcgrasp import certs

    folder = tmp_path_factory.mktemp("lab")
    certs.init_ca(folder)
    for role, name in (("learner", "main"), ("worker", "a"), ("worker", "b"), ("teleop", "robot"), ("operator", "quest"),
                       ("operator", "watch")):
        certs.issue(folder, role, name)
    return folder
