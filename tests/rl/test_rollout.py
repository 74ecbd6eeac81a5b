"""The rollout collector: per-task streams, chunk boundaries, LSTM state continuity, the
next-task credit, truncation values and when new weights take effect."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_rcgrasp.messages import decode, encode
from ms_rcgrasp.rl.config import EnvConfig
from ms_rcgrasp.rl.policy import PolicyConfig, RecurrentPolicy
from ms_rcgrasp.rl.rollout import RolloutCollector, make_env

from .chain_env import ChainEnv

SMALL = PolicyConfig(obs_dim=3, action_dim=2, hidden=8, layers=2)


def _collector(env, chunk_steps=4, **kwargs):
    torch.manual_seed(0)
    policies = {task: RecurrentPolicy(SMALL) for task in env.task_sequence}
    return RolloutCollector(env, policies, chunk_steps, "w0", **kwargs)


def _by_task(chunks):
    out = {}
    for c in chunks:
        out.setdefault(c.task, []).append(c)
    return out


def test_each_task_policy_gets_its_own_stream_ending_in_success():
    collector = _collector(ChainEnv(task_steps=(4, 4, 4)), chunk_steps=4)
    chunks = _by_task(collector.collect(12))  # exactly one episode: 4 steps per task
    for task, (chunk,) in chunks.items():
        a = chunk.arrays
        assert a["episode_starts"].tolist() == [True, False, False, False]
        assert a["terminated"].tolist() == [False, False, False, True] and a["success"][-1]
        assert np.all(a["rewards"] == task)  # each policy only sees its own task's steps
        assert a["last_value"][0] == 0.0
    assert chunks[3][0].episode_stats == [{"return": 24.0, "length": 12, "success": True, "fail": False,
                                           "tasks_completed": 3}], "the episode's stats travel with its last step"
    assert chunks[1][0].episode_stats == [] and chunks[2][0].episode_stats == []


def test_next_task_return_is_credited_to_the_previous_tasks_last_step():
    collector = _collector(ChainEnv(task_steps=(5, 4, 3)), chunk_steps=5)
    chunks = _by_task(collector.collect(12))
    # task 1's chunk filled on its last step and waited for task 2 to complete: U(2) = 4 steps * 2
    task1 = chunks[1][0].arrays
    assert task1["next_task_rewards"].tolist() == [0, 0, 0, 0, 8.0]
    assert 3 not in chunks or chunks[3][0].arrays["next_task_rewards"].sum() == 0
    later = _by_task(collector.collect(12))  # second episode completes task 2's chunk (4 + 1 steps)
    task2 = later[2][0].arrays
    assert task2["next_task_rewards"][3] == 9.0  # U(3) = 3 steps * 3, at task 2's last step of episode 1


def test_credit_never_arrives_when_the_next_task_fails_to_complete():
    collector = _collector(ChainEnv(task_steps=(2, 50, 3), step_limit=6), chunk_steps=2)
    chunks = _by_task(collector.collect(6))
    assert chunks[1][0].arrays["next_task_rewards"].tolist() == [0.0, 0.0]  # released at the episode end
    task2 = chunks[2][-1].arrays
    assert task2["truncated"][-1] and not task2["terminated"][-1] and task2["truncation_values"][-1] != 0.0


def test_hidden_state_carries_across_chunk_boundaries():
    collector = _collector(ChainEnv(task_steps=(20, 1, 1)), chunk_steps=4)
    first, second = collector.collect(8)[:2]
    policy = collector.policies[1]
    a = first.arrays
    with torch.no_grad():
        _, _, (h, c) = policy(torch.as_tensor(a["obs"])[:, None], torch.as_tensor(a["episode_starts"])[:, None],
                              (torch.as_tensor(a["h0"])[:, None], torch.as_tensor(a["c0"])[:, None]))
    np.testing.assert_allclose(second.arrays["h0"], h[:, 0].numpy(), atol=1e-6)
    np.testing.assert_allclose(second.arrays["c0"], c[:, 0].numpy(), atol=1e-6)
    assert first.arrays["last_value"][0] == pytest.approx(second.arrays["values"][0], abs=1e-6)


def test_new_weights_take_effect_at_the_next_chunk_of_their_task():
    collector = _collector(ChainEnv(task_steps=(20, 1, 1)), chunk_steps=4)
    collector.collect(2)
    other = RecurrentPolicy(SMALL)
    collector.set_weights(1, 7, other.arrays())
    chunks = collector.collect(6)
    assert [c.policy_version for c in chunks] == [0, 7]
    torch.testing.assert_close(collector.policies[1].log_std, other.log_std)


def test_real_env_chunks_pass_the_wire_format():
    env = make_env(EnvConfig(env_id="RCGrasp-FaceGraspDirection-v1"))
    try:
        collector = RolloutCollector(env, {1: RecurrentPolicy(PolicyConfig(hidden=32))}, 16, "w1", seed=3)
        chunks = collector.collect(32)
        assert len(chunks) == 2
        back = decode(encode(chunks[0]), expect="trajectory")
        assert back.arrays["obs"].shape == (16, 63) and back.arrays["h0"].shape == (3, 32)
    finally:
        env.close()


def test_mismatched_policies_are_refused():
    with pytest.raises(ValueError, match="policies were given for"):
        RolloutCollector(ChainEnv(), {1: RecurrentPolicy(SMALL)}, 4, "w")
    with pytest.raises(ValueError, match="obs/action dims"):
        RolloutCollector(ChainEnv(), {t: RecurrentPolicy(PolicyConfig(hidden=8)) for t in (1, 2, 3)}, 4, "w")


def test_a_step_limit_beyond_the_registered_episode_length_is_kept():
    env = make_env(EnvConfig(env_id="RCGrasp-CloseHand-v1", kwargs={"step_limit": 75}))  # registered: 60
    try:
        env.reset(seed=0)
        for steps in range(1, 100):
            _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
            if terminated or truncated:
                break
    finally:
        env.close()
    assert steps == 75 and bool(info["timeout"]) and not terminated
