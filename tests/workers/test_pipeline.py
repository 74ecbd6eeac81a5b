"""Two rollout workers and the learner over Zenoh on loopback: updates happen, workers pick up
new weights, bad messages are rejected while the learner keeps going, and a killed worker
neither stalls the learner nor keeps a restarted one from rejoining."""

from __future__ import annotations

import logging
import time

import pytest

from ms_rcgrasp.messages import encode
from ms_rcgrasp.rl.config import EnvConfig, TrainConfig
from ms_rcgrasp.rl.policy import PolicyConfig
from ms_rcgrasp.transport import ZenohConfig, open_session
from workers.launcher import start_worker, stop_processes
from workers.learner import LearnerNode, LearnerNodeConfig
from workers.topics import trajectory_key

from ..net import free_endpoint
from ..test_messages import _chunk

pytestmark = pytest.mark.slow


def _config(updates: int) -> TrainConfig:
    return TrainConfig(env=EnvConfig(env_id="RCGrasp-FaceGraspDirection-v1"), policy=PolicyConfig(hidden=32),
                       chunk_steps=16, batch_chunks=4, total_env_steps=64 * updates, max_policy_lag=2)


def _learner(config: TrainConfig, endpoint: str, run: str, tmp_path) -> LearnerNode:
    node = LearnerNodeConfig(run=run, zenoh=ZenohConfig(listen=[endpoint]), out=str(tmp_path), worker_timeout_s=3.0)
    return LearnerNode(config, node, tasks=(1,))


def _bad_payloads() -> list[bytes]:
    good = encode(_chunk())
    tampered = bytearray(good)
    tampered[-3] ^= 0xFF
    return [b"garbage", good[:50], good.replace(b'"rcgrasp_format":"3"', b'"rcgrasp_format":"7"'), bytes(tampered)]


def test_two_workers_and_a_learner_over_zenoh(tmp_path, caplog):
    caplog.set_level(logging.WARNING, logger="rcgrasp.learner")
    endpoint, run = free_endpoint(), "pipeline"
    learner = _learner(_config(updates=12), endpoint, run, tmp_path)
    workers = [start_worker(run, endpoint, f"w{i}") for i in range(2)]
    injector = open_session(ZenohConfig(connect=[endpoint]))

    def inject(task, stats):
        if stats["version"] == 2:  # the workers are streaming: throw bad messages in
            for payload in _bad_payloads():
                injector.put(trajectory_key(run), payload)

    try:
        summary = learner.run(on_update=inject, timeout_s=150)
        for w in workers:
            w.join(20)  # the learner's stop reaches them
        exit_codes = [w.exitcode for w in workers]
    finally:
        stop_processes(workers)
        injector.close()
        learner.close()
    assert summary["updates"] >= 12
    assert exit_codes == [0, 0]
    final = learner.learner.task_learners[1].version
    for worker_id in ("w0", "w1"):
        record = summary["workers"][worker_id]
        assert record["chunks"] > 0
        assert record["latest_version"][1] >= final - 1 - learner.config.max_policy_lag  # it followed the updates
    rejected = summary["rejected"]
    for reason in ("truncated message", "unsupported message format version", "checksum mismatch"):
        assert any(reason in r for r in rejected), (reason, rejected)
        assert f"rejected a trajectory message: {reason}" in caplog.text  # a log line that names the problem
    assert summary["lag/max"] <= learner.config.max_policy_lag
    assert 0.0 < summary["encode_publish_share"] < 1.0
    assert (tmp_path / "stats.jsonl").read_text().count("\n") == summary["updates"]


def _queued_chunks(node: LearnerNode) -> int:
    return node.inbox.waiting("trajectory")


def test_paused_workers_send_no_chunks_and_go_on_after_the_pause(tmp_path):
    """What the orchestrator does around a progress evaluation: the learner reads nothing then."""
    endpoint, run = free_endpoint(), "paused"
    learner = _learner(_config(updates=6), endpoint, run, tmp_path)
    workers = [start_worker(run, endpoint, "w0")]
    during: list[int] = []

    def evaluate(task, stats):
        if stats["version"] == 2:
            with learner.workers_paused("test"):
                time.sleep(1.0)  # the pause reaches the worker; what it sent before is queued
                before = _queued_chunks(learner)
                time.sleep(2.0)
                during.append(_queued_chunks(learner) - before)

    try:
        summary = learner.run(on_update=evaluate, timeout_s=150)
    finally:
        stop_processes(workers)
        learner.close()
    assert during == [0], "a paused worker sent chunks"
    assert summary["updates"] >= 6, "the worker did not go on after the pause"


def test_a_killed_worker_does_not_stop_the_learner_and_a_restarted_one_rejoins(tmp_path):
    endpoint, run = free_endpoint(), "kill"
    learner = _learner(_config(updates=1000), endpoint, run, tmp_path)
    workers = {f"w{i}": start_worker(run, endpoint, f"w{i}") for i in range(2)}
    events: dict[str, int] = {}

    def chaos(task, stats):
        version, w0 = stats["version"], learner.workers.get("w0")
        if "killed" not in events and w0 is not None and w0.chunks >= 2:  # kill only once it has contributed
            workers["w0"].kill()  # SIGKILL: no goodbye, no undeclare
            events["killed"] = version
        elif "killed" in events and "restarted" not in events and version >= events["killed"] + 3:
            events["restarted"], events["w0_chunks"] = version, w0.chunks  # w1 alone meanwhile
            workers["w0-restarted"] = start_worker(run, endpoint, "w0")
        elif "restarted" in events and w0.chunks >= events["w0_chunks"] + 3:
            events["rejoined"] = version
            learner.stop()

    try:
        summary = learner.run(on_update=chaos, timeout_s=180)
    finally:
        stop_processes(list(workers.values()))
        learner.close()
    assert {"killed", "restarted", "rejoined"} <= events.keys(), events
    assert events["restarted"] >= events["killed"] + 3  # the learner kept updating without w0
    assert summary["workers"]["w1"]["chunks"] > 0
