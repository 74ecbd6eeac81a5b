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
from ms_rcgrasp.tasks.pose_state import frame_slice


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


def test_target_frame_grasp_puts_each_shapes_grasp_frame_in_the_state():
    """The state's target slot holds the grasp frame (the simulator's grasp pose in the base frame),
    a different one per mug; every other column is the paper's state unchanged."""
    targets = {}
    for cup in ("default", family("test")[1].name):
        grasp_env, cup_env = _env(cup=cup, target_frame="grasp"), _env(cup=cup)
        try:
            grasp_obs, cup_obs = grasp_env.reset(seed=2)[0][0], cup_env.reset(seed=2)[0][0]
            raw = grasp_env.unwrapped
            grasp = raw.agent.robot.pose.inv() * raw.grasp_pose()
            target = grasp_obs[frame_slice("target")]
            torch.testing.assert_close(target[:3], grasp.p[0], atol=1e-5, rtol=0)
            assert abs(float(target[3:] @ grasp.q[0])) == pytest.approx(1.0, abs=1e-5)  # the same rotation (q or -q)
            torch.testing.assert_close(grasp_obs[:56], cup_obs[:56])
            assert not torch.allclose(target, cup_obs[frame_slice("target")])
            targets[cup] = target
        finally:
            grasp_env.close()
            cup_env.close()
    assert not torch.allclose(*targets.values(), atol=1e-3)
    with pytest.raises(ValueError, match="target_frame one of"):
        _env(target_frame="handle")


def _first_start(env):
    """After a reset with seed 5: the env, its drawn mug's name, the arm's joints and the cup's pose."""
    env.reset(seed=5)
    raw = env.unwrapped
    return raw, raw.cup_spec.name, raw.agent.robot.get_qpos()[0].numpy().copy(), raw.cup.pose.raw_pose[0].numpy()


def test_over_a_set_an_episode_starts_only_from_pool_states_of_its_own_shape():
    """A pool rolled out over a set names each state's cup: Task 2 on the drawn mug starts from
    that mug's states, and with none of them from the env's scripted start."""
    from ms_rcgrasp.tasks.initial_states import InitialStatePool

    env = _env("RCGrasp-ApproachGraspPoint-v1", cup="test")
    try:
        raw, drawn, scripted, cup_pose = _first_start(env)
        mine, other = scripted.copy(), scripted.copy()
        mine[:6] += 0.05
        other[:6] -= 0.05
        pool = InitialStatePool(np.stack([other, mine]), np.stack([cup_pose, cup_pose]), cups=("elsewhere", drawn))
        env.reset(seed=5, options={"initial_states": pool.to_dict()})
        assert raw.cup_spec.name == drawn
        np.testing.assert_allclose(raw.agent.robot.get_qpos()[0].numpy(), mine, atol=1e-5)
        env.reset(seed=5, options={"initial_states": InitialStatePool(other[None], cup_pose[None], cups=("elsewhere",))})
        np.testing.assert_allclose(raw.agent.robot.get_qpos()[0].numpy(), scripted, atol=1e-5)
    finally:
        env.close()
    with pytest.raises(ValueError, match="cups must name the cup of each"):
        InitialStatePool(mine[None], cup_pose[None], cups=("a", "b"))


def test_a_single_start_over_a_set_rebuilds_the_scene_on_the_shape_it_was_reached_on():
    """A replayed failure or a demo frame is one state on one mug: the env takes that mug for the
    episode, whatever the set would have drawn, and the state itself."""
    from ms_rcgrasp.tasks.initial_states import InitialStatePool

    env = _env("RCGrasp-FaceGraspDirection-v1", cup="test")
    try:
        raw, drawn, qpos, cup_pose = _first_start(env)
        other = next(folder.name for folder in raw.cups if folder.name != drawn)
        qpos[:6] += 0.05
        env.reset(seed=5, options={"initial_states": InitialStatePool(qpos[None], cup_pose[None], cups=(other,)).to_dict()})
        assert raw.cup_spec.name == other and raw.cup_spec.folder.name == other
        np.testing.assert_allclose(raw.agent.robot.get_qpos()[0].numpy(), qpos, atol=1e-5)
        np.testing.assert_allclose(raw.cup.pose.raw_pose[0].numpy(), cup_pose, atol=1e-5)
        env.reset(seed=5)
        assert raw.cup_spec.name == drawn, "the next ordinary reset draws from its seed again"
    finally:
        env.close()
