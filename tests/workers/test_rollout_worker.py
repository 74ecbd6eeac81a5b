"""A rollout worker waiting for its learner: a bounded wait says why it gave up; a launched one
waits as long as its launcher lives; one whose phase ended while it started begins again."""

from __future__ import annotations

import os

import pytest

from ms_rcgrasp.transport import ZenohConfig, open_session
from workers.rollout import PhaseMoved, RolloutWorker, WorkerConfig, WorkerStopped
from workers.topics import config_key, weights_key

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


@pytest.fixture
def learner_serving(request):
    """A stand-in learner on a fresh endpoint that answers the run config with `served[0]` (a
    list, so a test can change it) and never serves weights; yields (worker, served)."""
    endpoint, served = free_endpoint(), [b"phase A"]
    learner = open_session(ZenohConfig(listen=[endpoint]))
    queryable = learner.declare_queryable(config_key("moving"),
                                          lambda query: query.reply(config_key("moving"), served[0]))
    worker = RolloutWorker(WorkerConfig(run="moving", zenoh=ZenohConfig(connect=[endpoint]), connect_timeout_s=3.0))
    try:
        yield worker, served
    finally:
        worker.session.close()
        queryable.undeclare()
        learner.close()


def test_a_worker_waiting_for_weights_starts_over_once_the_learner_serves_another_config(learner_serving):
    """The phase the worker fetched its config for has ended (its `stop` may have passed the
    worker by before it listened): waiting on for that phase's weights would wait for ever."""
    worker, served = learner_serving
    assert worker._fetch_config_bytes() == b"phase A"
    served[0] = b"phase B"
    with pytest.raises(PhaseMoved, match="task 1 weights"):
        worker._query(weights_key("moving", 1), "task 1 weights", phase_config=b"phase A")


def test_a_worker_waits_for_weights_while_its_phase_config_is_still_served(learner_serving):
    """A learner in its start evaluation serves the config but no weights yet: the wait goes on."""
    worker, _ = learner_serving
    with pytest.raises(TimeoutError, match="task 1 weights"):
        worker._query(weights_key("moving", 1), "task 1 weights", phase_config=b"phase A")


def test_a_phase_that_moved_on_is_started_again_without_a_restart_request(monkeypatch):
    worker = RolloutWorker(WorkerConfig(run="absent", zenoh=ZenohConfig(listen=[free_endpoint()])))
    outcomes = iter([PhaseMoved("the learner's run config changed"), 7])

    def run_phase() -> int:
        outcome = next(outcomes)
        if isinstance(outcome, Exception):
            raise outcome
        return outcome

    monkeypatch.setattr(worker, "_run_phase", run_phase)
    try:
        assert worker.run() == 7  # started over once, then the phase ended with no restart asked
    finally:
        worker.session.close()
