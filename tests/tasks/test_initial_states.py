"""Tasks 2 and 3 start from a supplied pool when given one, and from scripted IK otherwise."""

from __future__ import annotations

import numpy as np
import pytest

from ms_rcgrasp.scripted import run_expert_episode
from ms_rcgrasp.tasks.initial_states import InitialStatePool


def _pool_from_episodes(task_env, env_id: str, seeds) -> InitialStatePool:
    """End states of the expert on the previous task: what the orchestrator's pools contain."""
    env = task_env(env_id)
    qpos, cups = [], []
    for seed in seeds:
        result = run_expert_episode(env, seed)
        assert result["success"]
        qpos.append(env.unwrapped.agent.robot.get_qpos()[0].numpy())
        cups.append(env.unwrapped.cup.pose.raw_pose[0].numpy())
    return InitialStatePool(qpos=np.stack(qpos), cup_pose=np.stack(cups))


@pytest.mark.parametrize("source", ["kwarg", "reset_option", "file"])
def test_task2_starts_from_a_supplied_pool(task_env, tmp_path, source):
    pool = _pool_from_episodes(task_env, "RCGrasp-FaceGraspDirection-v1", [0, 1])
    if source == "file":
        pool.save(tmp_path / "pool.npz")
        env = task_env("RCGrasp-ApproachGraspPoint-v1", initial_state_pool=str(tmp_path / "pool.npz"))
        options = None
    elif source == "kwarg":
        env = task_env("RCGrasp-ApproachGraspPoint-v1", initial_state_pool=pool)
        options = None
    else:
        env = task_env("RCGrasp-ApproachGraspPoint-v1")
        options = {"initial_states": {"qpos": pool.qpos, "cup_pose": pool.cup_pose}}
    for seed in range(4):
        env.reset(seed=seed, options=options)
        qpos = env.unwrapped.agent.robot.get_qpos()[0].numpy()
        cup = env.unwrapped.cup.pose.raw_pose[0].numpy()
        match = np.flatnonzero(np.all(np.abs(pool.qpos - qpos) < 1e-5, axis=1))
        assert len(match) == 1, "the arm starts in one of the pool's states"
        np.testing.assert_allclose(cup, pool.cup_pose[match[0]], atol=1e-5)


def test_task3_starts_from_a_pool_of_task2_end_states(task_env):
    pool = _pool_from_episodes(task_env, "RCGrasp-ApproachGraspPoint-v1", [0])
    env = task_env("RCGrasp-CloseHand-v1", initial_state_pool=pool)
    _, info = env.reset(seed=5)
    np.testing.assert_allclose(env.unwrapped.agent.robot.get_qpos()[0].numpy(), pool.qpos[0], atol=1e-5)
    assert float(info["geometry"]["grasp_distance"][0]) < 0.015


@pytest.mark.parametrize("env_id,distance", [("RCGrasp-ApproachGraspPoint-v1", (0.04, 0.17)),
                                             ("RCGrasp-CloseHand-v1", (0.0, 0.012))])
def test_without_a_pool_the_scripted_start_is_near_the_previous_goal(task_env, env_id, distance):
    env = task_env(env_id)
    for seed in range(3):
        _, info = env.reset(seed=seed)
        d = float(info["geometry"]["grasp_distance"][0])
        assert distance[0] <= d <= distance[1]
        assert float(info["geometry"]["direction_error"][0]) < np.deg2rad(15)
        assert float(info["geometry"]["opening"][0]) > 0.07, "the hand starts open"


def test_bad_pools_are_rejected_with_the_reason(tmp_path):
    good_q, good_cup = np.zeros((2, 8)), np.tile([0, 0, 0, 1, 0, 0, 0.0], (2, 1))
    with pytest.raises(ValueError, match="qpos must be"):
        InitialStatePool(qpos=np.zeros((2, 6)), cup_pose=good_cup)
    with pytest.raises(ValueError, match="cup_pose must be"):
        InitialStatePool(qpos=good_q, cup_pose=good_cup[:1])
    with pytest.raises(ValueError, match="NaN"):
        InitialStatePool(qpos=np.full((2, 8), np.nan), cup_pose=good_cup)
    with pytest.raises(ValueError, match="unit"):
        InitialStatePool(qpos=good_q, cup_pose=np.tile([0, 0, 0, 2, 0, 0, 0.0], (2, 1)))
    np.savez(tmp_path / "other.npz", something=np.zeros(3))
    with pytest.raises(ValueError, match="not an initial state pool"):
        InitialStatePool.load(tmp_path / "other.npz")
    pool = InitialStatePool(qpos=good_q, cup_pose=good_cup)
    pool.save(tmp_path / "p.npz")
    assert len(InitialStatePool.load(tmp_path / "p.npz")) == 2


def test_a_pool_whose_member_is_flagged_encrypted_is_not_a_pool(tmp_path):
    """The fault drill's fuzzing found it: one flipped bit in a member's flags makes zipfile ask for
    a password (RuntimeError) instead of raising a format error."""
    pool = InitialStatePool(qpos=np.zeros((2, 8)), cup_pose=np.tile([0, 0, 0, 1, 0, 0, 0.0], (2, 1)))
    pool.save(tmp_path / "p.npz")
    data = bytearray((tmp_path / "p.npz").read_bytes())
    for header in (b"PK\x03\x04", b"PK\x01\x02"):  # every local and central header: set bit 0 (encrypted)
        at = data.find(header)
        while at != -1:
            data[at + (6 if header == b"PK\x03\x04" else 8)] |= 1
            at = data.find(header, at + 4)
    (tmp_path / "locked.npz").write_bytes(bytes(data))
    with pytest.raises(ValueError, match="not an initial state pool.*RuntimeError"):
        InitialStatePool.load(tmp_path / "locked.npz")


def test_a_pool_over_a_set_keeps_each_states_cup_through_its_file_and_its_inlined_form(tmp_path):
    qpos, cup = np.zeros((3, 8), np.float32), np.tile(np.array([0.5, 0, 0, 1, 0, 0, 0], np.float32), (3, 1))
    pool = InitialStatePool(qpos, cup, cups=("mug-a", "mug-b", "mug-a"))
    pool.save(tmp_path / "pool.npz")
    for again in (InitialStatePool.load(tmp_path / "pool.npz"), InitialStatePool.coerce(pool.to_dict())):
        assert again.cups == ("mug-a", "mug-b", "mug-a")
        assert len(again.for_cup("mug-a")) == 2 and again.for_cup("mug-c") is None
    plain = InitialStatePool(qpos, cup)
    plain.save(tmp_path / "plain.npz")
    assert InitialStatePool.load(tmp_path / "plain.npz").cups is None and plain.for_cup("anything") is plain
    with pytest.raises(ValueError, match="cups must name"):
        InitialStatePool.coerce({**pool.to_dict(), "cups": "mug-a"})
