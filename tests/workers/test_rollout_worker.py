"""A rollout worker waiting for its learner: a bounded wait says why it gave up; a launched one
waits as long as its launcher lives."""

from __future__ import annotations

import os

import pytest

from ms_rcgrasp.transport import ZenohConfig
from workers.rollout import RolloutWorker, WorkerConfig, WorkerStopped

from ..net import free_endpoint


def test_a_bounded_wait_for_an_absent_learner_names_the_endpoint():
    endpoint = free_endpoint()
    worker = RolloutWorker(WorkerConfig(run="absent", zenoh=ZenohConfig(listen=[endpoint]), connect_timeout_s=0.5))
    try:
        with pytest.raises(TimeoutError, match=f"run 'absent'.*{endpoint}"):
            worker.fetch_config()
    finally:
        worker.session.close()


def test_an_unbounded_wait_ends_when_the_launcher_is_gone():
    """`start_worker`'s workers wait without a deadline (a BC warm start can outlast any fixed one)
    and stop once their launcher is no longer their parent."""
    not_our_parent = os.getppid() + 1
    worker = RolloutWorker(WorkerConfig(run="absent", zenoh=ZenohConfig(listen=[free_endpoint()]),
                                        connect_timeout_s=None, parent_pid=not_our_parent))
    try:
        with pytest.raises(WorkerStopped):
            worker.fetch_config()
    finally:
        worker.session.close()
