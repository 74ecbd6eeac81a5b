"""A worker's chunk is checked before anything uses it: every array against the run (dtype, shape,
bounds, flags), every episode statistic against the chunk's own arrays, and an update that raises
drops its batch instead of the learner."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_rcgrasp.messages import TrajectoryChunk, decode, encode
from ms_rcgrasp.rl.chunk_checks import chunk_problem, supported_episodes
from ms_rcgrasp.rl.config import PPOConfig, TrainConfig
from ms_rcgrasp.rl.learner import Learner
from ms_rcgrasp.rl.policy import PolicyConfig

from ..chunks import zero_arrays

SMALL = PolicyConfig(obs_dim=63, action_dim=7, hidden=8, layers=2)
CONFIG = TrainConfig(policy=SMALL, policy_variant="pose63", chunk_steps=8, batch_chunks=2, ppo=PPOConfig(minibatches=1))


def _chunk(stats=(), **changes) -> TrajectoryChunk:
    """An honest chunk of two 3-step episodes that end in success (10 reward each), then 2 steps."""
    a = zero_arrays(CONFIG)
    a["episode_starts"][[0, 3, 6]] = a["terminated"][[2, 5]] = a["success"][[2, 5]] = True
    a["rewards"][:6] = [3, 3, 4, 3, 3, 4]
    a.update(changes)
    return TrajectoryChunk("w1", 0, 1, a, episode_stats=list(stats))


HONEST = [{"return": 10.0, "length": 3, "success": True}] * 2


def _wire(chunk: TrajectoryChunk) -> TrajectoryChunk:
    return decode(encode(chunk), expect="trajectory")  # what the learner really gets


@pytest.mark.parametrize("change,reason", [
    (dict(obs=np.zeros((8, 63), np.float64)), "float64"),
    (dict(rewards=np.zeros(8, np.int64)), "int64"),
    (dict(success=np.zeros(8, np.float32)), "float32, the protocol's dtype is bool"),
    (dict(actions=np.zeros((8, 6), np.float32)), "shape"),
    (dict(h0=np.zeros((3, 8), np.float32)), "shape"),
    (dict(rewards=np.full(8, 1e7, np.float32)), "beyond"),
    (dict(actions=np.full((8, 7), -1e9, np.float32)), "beyond"),
    (dict(truncated=np.ones(8, bool)), "both terminated and truncated"),
])
def test_a_chunk_the_run_cannot_learn_from_is_named(change, reason):
    assert reason in chunk_problem(_wire(_chunk(**change)), CONFIG)
    assert chunk_problem(_wire(_chunk()), CONFIG) is None


def test_forged_statistics_are_refused_and_honest_ones_booked():
    booked, refused = supported_episodes(_wire(_chunk(HONEST)), whole_episodes=True)
    assert booked == HONEST and refused == []
    forged = [{"return": 9999.5, "length": 100, "success": True}] * 40  # the attack of issue 30
    booked, refused = supported_episodes(_wire(_chunk(forged)), whole_episodes=True)
    assert booked == [] and len(refused) == 40
    wrong_return = [{"return": 12.0, "length": 3, "success": True}, HONEST[1]]
    booked, refused = supported_episodes(_wire(_chunk(wrong_return)), whole_episodes=True)
    assert booked == [HONEST[1]] and "return" in refused[0]
    claimed_success = [{"return": 0.0, "length": 2, "success": True}]
    no_success = _chunk(claimed_success, success=np.zeros(8, bool))
    assert supported_episodes(_wire(no_success), whole_episodes=True)[0] == []


def test_the_learner_books_only_what_a_chunk_supports():
    learner = Learner(CONFIG, (1,))
    forged = [{"return": 10.0, "length": 3, "success": True}] * 40
    assert learner.submit(_wire(_chunk(forged))) is None, "the arrays are fine: the chunk is learned from"
    assert learner.episodes_seen == 2 and learner.successes_seen == 2, "two of the forty are real"
    assert learner.submit(_wire(_chunk(obs=np.zeros((8, 63), np.float64)))) is not None
    assert learner.episodes_seen == 2


def test_an_update_that_raises_drops_its_batch_and_the_learner_serves_on(monkeypatch):
    learner = Learner(CONFIG, (1,))
    for _ in range(2):
        assert learner.submit(_wire(_chunk())) is None
    task_learner = learner.task_learners[1]

    def broken(batch):
        raise RuntimeError("get_mkldnn_dtype: unsupported data type")
    monkeypatch.setattr(task_learner, "update", broken)
    assert learner.step() == {} and learner.dropped["update failed"] == 2 and not learner.queues[1]
    monkeypatch.undo()
    for _ in range(2):
        learner.submit(_wire(_chunk()))
    stats = learner.step()
    assert 1 in stats and task_learner.updates == 1, "the next batch is learned from"
    assert all(torch.isfinite(p).all() for p in task_learner.policy.parameters())


@pytest.mark.parametrize("task_steps,step_limit", [((5, 4, 3), 100), ((5, 40, 3), 20), ((3, 3, 3), 7)])
def test_an_honest_collectors_statistics_are_all_supported(task_steps, step_limit):
    """Every episode a real collector reports travels with the chunk that ends it: none is refused,
    on the chained env's three streams (successes, time limits) or as one single policy."""
    from ms_rcgrasp.rl.policy import RecurrentPolicy
    from ms_rcgrasp.rl.rollout import RolloutCollector

    from .chain_env import ChainEnv

    small = PolicyConfig(obs_dim=3, action_dim=2, hidden=8, layers=1)
    for single in (False, True):
        env = ChainEnv(task_steps=task_steps, step_limit=step_limit)
        tasks = (1,) if single else env.task_sequence
        collector = RolloutCollector(env, {t: RecurrentPolicy(small) for t in tasks}, 6, "w0", single_policy=single)
        chunks = collector.collect(300)
        reported = sum(len(c.episode_stats) for c in chunks)
        assert reported > 3
        for chunk in chunks:
            booked, refused = supported_episodes(_wire(chunk), whole_episodes=single)
            assert refused == [] and len(booked) == len(chunk.episode_stats)
