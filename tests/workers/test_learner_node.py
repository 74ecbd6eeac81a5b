"""The learner node on its own: it does not wait for ever once the workers it started are gone,
and a stall shows in its log."""

from __future__ import annotations

import logging
import multiprocessing as mp
import sys

import pytest

from ms_rcgrasp.rl.config import TrainConfig
from ms_rcgrasp.transport import ZenohConfig
from workers.learner import LearnerNode, LearnerNodeConfig

from ..net import free_endpoint


def test_the_learner_stops_waiting_once_every_local_worker_has_exited():
    worker = mp.get_context("spawn").Process(target=sys.exit, args=(3,))  # a worker that died at start
    worker.start()
    worker.join()
    node = LearnerNode(TrainConfig(total_env_steps=10_000),
                       LearnerNodeConfig(run="gone", zenoh=ZenohConfig(listen=[free_endpoint()])))
    try:
        with pytest.raises(RuntimeError, match=r"all 1 local rollout workers exited \(exit codes \[3\]\).*10000 env steps"):
            node.run(timeout_s=30, local_workers=[worker])  # without the check: returns after 30 s, no error
    finally:
        node.close()


def test_a_learner_fed_no_chunks_says_so_in_its_log(caplog):
    """A stalled run (every worker stuck, none gone) names what it heard, instead of a silent wait."""
    node = LearnerNode(TrainConfig(total_env_steps=10_000), LearnerNodeConfig(
        run="starved", zenoh=ZenohConfig(listen=[free_endpoint()]), starved_warning_s=0.5))
    try:
        with caplog.at_level(logging.WARNING, logger="rcgrasp.learner"):
            node.run(timeout_s=1.5)
    finally:
        node.close()
    warnings = [r.getMessage() for r in caplog.records if "no trajectory chunk" in r.getMessage()]
    assert warnings and "10000 env steps still to learn; workers heard: none" in warnings[0]
    assert len(warnings) <= 2  # once per `starved_warning_s`, not at every poll
