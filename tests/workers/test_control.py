"""Control messages reach the env: reward-weight and threshold changes apply on a worker's env,
bad ones are ignored with a log line, and late joiners get the changes with the run config."""

from __future__ import annotations

import logging
from dataclasses import replace
from types import SimpleNamespace

import numpy as np

from ms_rcgrasp.messages import SetRewardWeights, SetStartFrontiers, SetThresholds, Stop, encode
from ms_rcgrasp.rl.config import EnvConfig, TrainConfig
from ms_rcgrasp.demos.starts import DemoStarts
from ms_rcgrasp.rl.config import ReverseCurriculumConfig
from ms_rcgrasp.rl.reverse_curriculum import StartSampler
from ms_rcgrasp.rl.rollout import make_env
from ms_rcgrasp.transport import ZenohConfig
from workers.learner import LearnerNode, LearnerNodeConfig
from workers.rollout import RolloutWorker, WorkerConfig

from ..net import free_endpoint

NO_CURRICULUM = SimpleNamespace(start_sampler=None)
"""the collector's part `_apply_controls` reads (a worker without a reverse curriculum)"""


def test_reward_weight_commands_apply_to_the_workers_env(caplog):
    worker = RolloutWorker(WorkerConfig(worker_id="w", zenoh=ZenohConfig(connect=[])))
    env = make_env(EnvConfig(env_id="RCGrasp-ApproachGraspPoint-v1"))
    try:
        worker.inbox.controls = [encode(SetRewardWeights(2, {"collision_target": -2.0}))]
        worker._apply_controls(env, NO_CURRICULUM)
        assert env.unwrapped.get_reward_weights()[2]["collision_target"] == -2.0
        with caplog.at_level(logging.WARNING):
            worker.inbox.controls = [encode(SetRewardWeights(2, {"no_such_term": 1.0}))]
            worker._apply_controls(env, NO_CURRICULUM)
        assert "no_such_term" in caplog.text and not worker.stop_requested.is_set()
        worker.inbox.controls = [encode(Stop("test"))]
        worker._apply_controls(env, NO_CURRICULUM)
        assert worker.stop_requested.is_set()
    finally:
        env.close()
        worker.close()


def _served_after(config: TrainConfig, message, changed: TrainConfig) -> TrainConfig:
    """What a worker joining after `node.override_env(message, changed)` fetches from the node."""
    endpoint = free_endpoint()
    node = LearnerNode(config, LearnerNodeConfig(run="ctl", zenoh=ZenohConfig(listen=[endpoint])), tasks=(2,))
    worker = RolloutWorker(WorkerConfig(worker_id="late", run="ctl", zenoh=ZenohConfig(connect=[endpoint])))
    try:
        node.override_env(message, changed)
        return worker.fetch_config()
    finally:
        worker.close()
        node.close()


def _with_env_kwargs(config: TrainConfig, **kwargs) -> TrainConfig:
    return replace(config, env=EnvConfig(env_id=config.env.env_id, kwargs={**config.env.kwargs, **kwargs}))


def test_late_workers_get_changed_reward_weights_with_the_config():
    """The node serves the config its owner computed with the change (it edits none itself)."""
    config = TrainConfig(env=EnvConfig(env_id="RCGrasp-ApproachGraspPoint-v1"))
    served = _served_after(config, SetRewardWeights(2, {"step": -0.1}),
                           _with_env_kwargs(config, reward_weights={"2": {"step": -0.1}}))
    assert config.env.kwargs == {}, "the caller's config is not edited"
    env = make_env(served.env)
    try:
        assert env.unwrapped.get_reward_weights()[2]["step"] == -0.1
    finally:
        env.close()


def test_threshold_commands_apply_to_the_workers_env_and_bad_ones_change_nothing(caplog):
    worker = RolloutWorker(WorkerConfig(worker_id="w", zenoh=ZenohConfig(connect=[])))
    env = make_env(EnvConfig(env_id="RCGrasp-ApproachGraspPoint-v1"))
    try:
        worker.inbox.controls = [encode(SetThresholds({"grasp_distance": 0.006}))]
        worker._apply_controls(env, NO_CURRICULUM)
        assert env.unwrapped.thresholds.grasp_distance == 0.006
        with caplog.at_level(logging.WARNING):
            worker.inbox.controls = [encode(SetThresholds({"grasp_distance": 0.003, "nope": 1.0})),
                                      encode(SetThresholds({"grasp_distance": -1.0}))]
            worker._apply_controls(env, NO_CURRICULUM)
        assert "nope" in caplog.text  # (the second warning of a kind within a second is rate-limited)
        assert env.unwrapped.thresholds.grasp_distance == 0.006 and not worker.stop_requested.is_set()
    finally:
        env.close()
        worker.close()


def test_late_workers_get_changed_thresholds_with_the_config():
    config = TrainConfig(env=EnvConfig(env_id="RCGrasp-ApproachGraspPoint-v1", kwargs={"thresholds": {"too_far": 0.5}}))
    served = _served_after(config, SetThresholds({"grasp_distance": 0.006}),
                           _with_env_kwargs(config, thresholds={"too_far": 0.5, "grasp_distance": 0.006}))
    env = make_env(served.env)
    try:
        assert env.unwrapped.thresholds.grasp_distance == 0.006 and env.unwrapped.thresholds.too_far == 0.5
    finally:
        env.close()


def test_start_frontier_commands_reach_the_workers_sampler_and_bad_ones_are_ignored(caplog):
    cup = np.tile(np.array([0.0, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0], np.float32), (10, 1))
    starts = DemoStarts((np.zeros((10, 8), np.float32),), (cup,))
    collector = SimpleNamespace(start_sampler=StartSampler(1, starts, ReverseCurriculumConfig(tasks=(1,)), seed=0))
    worker = RolloutWorker(WorkerConfig(worker_id="w", zenoh=ZenohConfig(connect=[])))
    try:
        worker.inbox.controls = [encode(SetStartFrontiers(1, [4], [False]))]
        worker._apply_controls(None, collector)
        assert collector.start_sampler.frontiers == [4]
        with caplog.at_level(logging.WARNING):
            worker.inbox.controls = [encode(SetStartFrontiers(1, [40], [False]))]
            worker._apply_controls(None, collector)
        assert "outside" in caplog.text and collector.start_sampler.frontiers == [4]
        worker.inbox.controls = [encode(SetStartFrontiers(2, [1], [True]))]
        worker._apply_controls(None, collector)  # another task's curriculum: not this worker's
        assert collector.start_sampler.frontiers == [4]
    finally:
        worker.close()
