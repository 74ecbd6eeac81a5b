"""What a peer can send and what it cannot do with it: bad weights, version jumps, fake or
malformed episode stats, floods and env ids that import modules are refused and counted, and
the receiver goes on."""

from __future__ import annotations

import logging
from types import SimpleNamespace

import numpy as np
import pytest

from ms_rcgrasp.messages import Stop, TrajectoryChunk, WeightsMessage, encode
from ms_rcgrasp.rl.config import EnvConfig, PPOConfig, TrainConfig
from ms_rcgrasp.rl.learner import Learner, episode_problem
from ms_rcgrasp.rl.policy import PolicyConfig, RecurrentPolicy
from ms_rcgrasp.rl.rollout import RolloutCollector, check_env_id, make_env
from ms_rcgrasp.transport import ZenohConfig
from workers.inbox import MAX_PENDING_CONTROLS, MAX_VERSION_STEP, apply_weights
from workers.rollout import RolloutWorker, WorkerConfig

SMALL = PolicyConfig(hidden=8, layers=1)


@pytest.fixture
def worker_and_collector():
    env = make_env(EnvConfig(env_id="RCGrasp-FaceGraspDirection-v1", kwargs={"step_limit": 5}))
    collector = RolloutCollector(env, {1: RecurrentPolicy(SMALL)}, chunk_steps=4, worker_id="w")
    worker = RolloutWorker(WorkerConfig(worker_id="w", zenoh=ZenohConfig(connect=[])))
    yield worker, collector
    worker.close()
    env.close()


def _weights(version: int, arrays: dict) -> bytes:
    return encode(WeightsMessage(policy_version=version, task=1, arrays=arrays))


def _offer(worker, payload: bytes, collector) -> None:
    apply_weights(collector, {"rcgrasp/run/weights/1": payload}, worker.rate_log)


def test_weights_that_do_not_fit_or_hold_nan_are_refused_before_they_reach_the_step_loop(worker_and_collector, caplog):
    worker, collector = worker_and_collector
    good = RecurrentPolicy(SMALL).arrays()
    with caplog.at_level(logging.WARNING):
        wrong = dict(good, log_std=np.zeros(3, np.float32))
        _offer(worker, _weights(1, wrong), collector)
        assert "shape" in caplog.text
        nan = dict(good, log_std=np.full(7, np.nan, np.float32))
        _offer(worker, encode(WeightsMessage(policy_version=1, task=1, arrays=nan)), collector)
    assert collector.versions[1] == 0 and not collector._pending_weights
    collector.collect(6)  # acting goes on with the old weights, mid-chunk included
    _offer(worker, _weights(1, good), collector)
    assert collector.versions[1] == 1 or collector._pending_weights[1][0] == 1


def test_a_version_far_ahead_cannot_pin_the_worker(worker_and_collector, caplog):
    worker, collector = worker_and_collector
    arrays = RecurrentPolicy(SMALL).arrays()
    with caplog.at_level(logging.WARNING):
        _offer(worker, _weights(10**9, arrays), collector)
    assert "jumps" in caplog.text and collector.versions[1] == 0
    _offer(worker, _weights(MAX_VERSION_STEP, arrays), collector)  # the learner's real next versions still apply
    assert collector.versions[1] == MAX_VERSION_STEP


def test_a_control_flood_is_bounded(worker_and_collector):
    worker, _ = worker_and_collector
    sample = SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: encode(Stop())))
    for _ in range(MAX_PENDING_CONTROLS + 50):
        worker.inbox.on_control(sample)
    assert len(worker.inbox.controls) == MAX_PENDING_CONTROLS and worker.inbox.dropped_controls == 50
    assert len(worker.inbox.take_controls()) == MAX_PENDING_CONTROLS and worker.inbox.take_controls() == []


@pytest.mark.parametrize("episode,field", [
    ({"return": 1.0, "length": "long", "success": True}, "length"),
    ({"return": float("nan"), "length": 5}, "return"),
    ({"return": 1.0, "length": 10**9}, "length"),
    ({"return": 1.0, "length": 5, "success": "yes"}, "success"),
    ({"return": 1.0, "length": 5, "tasks_completed": 9}, "tasks_completed"),
    ("episode", "not a map"),
])
def test_malformed_episode_stats_are_refused_by_field(episode, field):
    assert episode_problem(episode) == field
    learner = Learner(TrainConfig(policy=SMALL, policy_variant="pose63"), (1,))
    learner.record_episodes([episode, {"return": 2.0, "length": 7, "success": True}])
    assert learner.rejected_episodes[field] == 1 and learner.episodes_seen == 1
    assert learner.summary()["episode/length"] == 7.0  # the good one booked, nothing crashed


def _chunk(config: TrainConfig, task: int, obs_dim: int, stats: list[dict]) -> TrajectoryChunk:
    t, p = config.chunk_steps, config.policy
    arrays = {name: np.zeros(t, np.float32) for name in ("logprobs", "values", "rewards", "next_task_rewards",
                                                           "truncation_values")}
    arrays.update({name: np.zeros(t, bool) for name in ("episode_starts", "terminated", "truncated", "success")},
                  obs=np.zeros((t, obs_dim), np.float32), actions=np.zeros((t, p.action_dim), np.float32),
                  h0=np.zeros((p.layers, p.hidden), np.float32), c0=np.zeros((p.layers, p.hidden), np.float32),
                  last_value=np.zeros(1, np.float32))
    return TrajectoryChunk("rogue", 0, task, arrays, episode_stats=stats)


def test_a_chunk_that_is_not_this_runs_books_no_episodes():
    """Fake successes on a foreign chunk would drive the stage machine's switches."""
    config = TrainConfig(policy=SMALL, policy_variant="pose63", chunk_steps=8)
    learner = Learner(config, (1,))
    fake = [{"return": 10.0, "length": 3, "success": True}] * 50
    assert learner.submit(_chunk(config, 2, 63, fake)) is not None  # a task this run does not train
    assert learner.submit(_chunk(config, 1, 60, fake)) is not None  # the wrong observation width
    assert learner.episodes_seen == 0
    real = _chunk(config, 1, 63, fake[:2])  # two 3-step episodes that end in success, 10 reward each
    a = real.arrays
    a["episode_starts"][[0, 3]] = a["terminated"][[2, 5]] = a["success"][[2, 5]] = True
    a["rewards"][:6] = [3, 3, 4, 3, 3, 4]
    assert learner.submit(real) is None and learner.episodes_seen == 2


@pytest.mark.parametrize("env_id", ["os:system", "builtins:eval", "NoSuchEnv-v9"])
def test_an_env_id_from_a_config_must_be_registered_and_never_names_a_module(env_id):
    with pytest.raises(ValueError, match="not a registered environment"):
        check_env_id(env_id)
    with pytest.raises(ValueError, match="not a registered environment"):
        make_env(EnvConfig(env_id=env_id))


def test_the_learners_inbox_is_bounded_in_bytes():
    from workers.learner import LearnerNode, LearnerNodeConfig

    from ..net import free_endpoint

    node = LearnerNode(TrainConfig(policy=SMALL, policy_variant="pose63"),
                       LearnerNodeConfig(run="inbox", zenoh=ZenohConfig(listen=[free_endpoint()]), inbox_bytes=1000),
                       tasks=(1,))
    try:
        big = SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: b"x" * 600), key_expr="rcgrasp/inbox/trajectory/local/w")
        node._enqueue("trajectory", big)
        node._enqueue("trajectory", big)  # 1200 bytes would wait: refused, counted
        assert node.inbox.qsize() == 1 and node.rejected["inbox full"] == 1
        node.inbox.get(timeout=0.1)
        node._enqueue("trajectory", big)  # room again once the main loop took the first
        assert node.inbox.qsize() == 1 and node.rejected["inbox full"] == 1
    finally:
        node.close()


def test_a_chunk_whose_worker_id_is_not_its_keys_is_rejected():
    """With TLS the key's certificate chunk is the sender's own (access control), and its worker
    chunk must be the id the message claims: a rogue cannot pose as another worker."""
    from workers.learner import LearnerNode, LearnerNodeConfig

    from ..net import free_endpoint

    config = TrainConfig(policy=SMALL, policy_variant="pose63", chunk_steps=8)
    node = LearnerNode(config, LearnerNodeConfig(run="ids", zenoh=ZenohConfig(listen=[free_endpoint()])), tasks=(1,))
    try:
        payload = encode(_chunk(config, 1, 63, []))  # claims worker "rogue"
        node._handle("trajectory", "rcgrasp/ids/trajectory/a/w1", payload)
        assert node.rejected["worker id not its key's"] == 1 and not node.workers
        node._handle("trajectory", "rcgrasp/ids/trajectory/a/rogue", payload)
        assert list(node.workers) == ["a/rogue"] and node.learner.queues[1][0][1] == "a"
    finally:
        node.close()


def test_one_sender_fills_at_most_its_share_of_a_batch_while_others_wait():
    config = TrainConfig(policy=SMALL, policy_variant="pose63", chunk_steps=8, batch_chunks=4,
                         ppo=PPOConfig(minibatches=1, epochs=1))
    learner = Learner(config, (1,))
    for _ in range(6):
        assert learner.submit(_chunk(config, 1, 63, []), source="rogue") is None
    assert learner._take_batch(1) is not None, "a sender alone fills its batch (nothing else to wait for)"
    for _ in range(3):
        learner.submit(_chunk(config, 1, 63, []), source="rogue")
    learner.submit(_chunk(config, 1, 63, []), source="honest")
    assert learner._take_batch(1) is None, "2 of 4 at most from the rogue: the batch waits for the honest worker"
    learner.submit(_chunk(config, 1, 63, []), source="honest")
    batch = learner._take_batch(1)
    assert batch is not None and len(batch) == 4 and [s for _, s in learner.queues[1]] == ["rogue"] * 3
