"""Every RCGrasp env takes `cup=`: one shape, or a set whose shape each episode's seed draws."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import ms_rcgrasp  # noqa: F401  (registers the envs)
from ms_rcgrasp.objects.catalog import resolve_cups
from ms_rcgrasp.objects.cup import load_cup_spec
from ms_rcgrasp.objects.mug_family import family
from ms_rcgrasp.scripted import IKExpert


@pytest.fixture(autouse=True)
def cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("MS_RCGRASP_CACHE", str(tmp_path_factory.getbasetemp() / "cup-cache"))


def _env(env_id="RCGrasp-Grasp-v1", **kwargs):
    return gym.make(env_id, obs_mode="state", control_mode="pd_joint_vel", **kwargs)


def test_the_default_env_builds_todays_cup_once():
    env = _env()
    try:
        env.reset(seed=0)
        raw = env.unwrapped
        assert raw.cup_spec is load_cup_spec() and raw.reconfiguration_freq == 0
        mass = raw.cup._objs[0].find_component_by_type(__import__("sapien").physx.PhysxRigidDynamicComponent).mass
        assert mass == pytest.approx(load_cup_spec().mass)
    finally:
        env.close()


def test_a_set_draws_each_episodes_shape_from_its_seed():
    env = _env("RCGrasp-FaceGraspDirection-v1", cup="test")
    try:
        raw = env.unwrapped
        drawn = {}
        for seed in range(6):
            env.reset(seed=seed)
            drawn[seed] = raw.cup_spec.name
            assert raw.cup_spec.folder in resolve_cups("test")
            point = raw.grasp_pose().p[0].numpy()  # the grasp follows the drawn shape's metadata
            expected = raw.cup.pose.p[0].numpy() + _rotate(raw.cup.pose.q[0], raw.cup_spec.grasp_point)
            assert np.allclose(point, expected, atol=1e-5)
        assert len(set(drawn.values())) >= 3
        for seed in (4, 1):
            env.reset(seed=seed)
            assert raw.cup_spec.name == drawn[seed]
    finally:
        env.close()


def _rotate(q: torch.Tensor, v: np.ndarray) -> np.ndarray:
    from ms_rcgrasp.rotations import rotate_vectors
    return rotate_vectors(q[None].double(), torch.as_tensor(v)[None, None])[0, 0].numpy()


def test_the_scripted_expert_grasps_a_held_out_mug():
    mug = family("test")[1]
    env = _env(cup=mug.name)
    try:
        _, info = env.reset(seed=3)
        assert env.unwrapped.cup_spec.name == mug.name
        expert = IKExpert(env.unwrapped)
        for _ in range(300):
            _, _, terminated, truncated, info = env.step(expert.act(int(info["next_task"])).numpy())
            if bool(terminated) or bool(truncated):
                break
        assert bool(info["success"]), {k: info[k] for k in ("task", "fail", "elapsed_steps")}
    finally:
        env.close()
