"""The learner node: the central `Learner` behind Zenoh.

It answers config and weights queries (so a worker started by hand anywhere needs only the
endpoint and the run name), takes trajectory chunks and heartbeats from any number of workers,
publishes weights after every update (reliable, blocking: large samples are never dropped) and
stats, and sends `stop` when the run's env-step budget is learned from. Zenoh callbacks only
enqueue bytes; decoding and validation happen in the main loop, where a bad message is logged
with its reason and counted, and never stops the learner. Workers come and go: one not heard
from for `worker_timeout_s` is reported gone, and nothing waits for it.
"""

from __future__ import annotations

import argparse
import json
import logging
import queue
import time
from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass, field
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Callable, Iterator, Sequence

import zenoh

from ms_rcgrasp.logs import RateLimitedLog
from ms_rcgrasp.messages import (MAX_PAUSE_S, Control, EnvOverride, Heartbeat, MessageError, Pause, SetRewardWeights,
    SetStartFrontiers, Stats, Stop, TrajectoryChunk, decode, encode)
from ms_rcgrasp.rl.config import TrainConfig
from ms_rcgrasp.rl.learner import Learner
from ms_rcgrasp.transport import DEFAULT_ENDPOINT, ZenohConfig, add_security_arguments, open_session, tls_from_arguments

from .inbox import MessageQueue
from .topics import LOCAL_SENDER, config_key, control_key, heartbeat_key, sender, stats_key, trajectory_key, weights_key

log = logging.getLogger("rcgrasp.learner")
RELIABLE = dict(congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
STATS_FILE = "stats.jsonl"
"""one JSON line per update in `LearnerNodeConfig.out` (the orchestrator cuts it back at a resume)"""


@dataclass
class LearnerNodeConfig:
    run: str = "main"
    zenoh: ZenohConfig = field(default_factory=lambda: ZenohConfig(listen=[DEFAULT_ENDPOINT]))
    out: str | None = None
    """folder for `stats.jsonl` (one line per update) and `summary.json`; None: write nothing"""
    worker_timeout_s: float = 10.0
    starved_warning_s: float = 120.0
    """no trajectory chunk for this long while learning (workers paused aside): a warning saying
    which workers were heard, so a run that stalls says so in its log"""
    log_updates: bool = True
    """one INFO line per update (the orchestrator turns it off: its progress bar shows the same)"""
    inbox_size: int = 2000
    """received messages waiting for the main loop; beyond it new ones are dropped (and counted)"""
    inbox_bytes: int = 512 * 1024 * 1024
    """... and at most this many bytes of them (a message may be 256 MiB: a count alone bounds nothing)"""


@dataclass
class WorkerRecord:
    first_seen: float
    last_seen: float
    chunks: int = 0
    latest_version: dict[int, int] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)
    alive: bool = True


class LearnerNode:
    def __init__(self, config: TrainConfig, node: LearnerNodeConfig = LearnerNodeConfig(),
                 learner: Learner | None = None, tasks: tuple[int, ...] | None = None,
                 session: zenoh.Session | None = None):
        """`session`: an open session to declare on (the orchestrator keeps one across its phases,
        so the endpoint workers connect to stays up); by default the node opens its own."""
        self.config, self.node = config, node
        self.served_config = config
        """what a joining worker fetches: `config`, then what `override_env` hands over"""
        if learner is None:
            from ms_rcgrasp.rl.rollout import env_tasks, make_env

            if tasks is None:  # ask the env which tasks it chains (one policy each)
                env = make_env(config.env)
                tasks = env_tasks(env, config.single_policy)
                env.close()
            learner = Learner(config, tasks)
        self.learner = learner
        self.workers: dict[str, WorkerRecord] = {}
        self.rejected: Counter[str] = Counter()
        self.inbox = MessageQueue(node.inbox_size, node.inbox_bytes)
        self.rate_log = RateLimitedLog(log)
        self.history: list[dict] = []
        self._weights_payload: dict[int, bytes] = {}
        self._stop = False
        self._last_chunk = self._last_starved_warning = time.monotonic()
        self._own_session = session is None
        self.session = open_session(node.zenoh) if session is None else session
        self._declare()

    # ------------------------------------------------------------------ zenoh
    def _declare(self) -> None:
        run, s = self.node.run, self.session
        self._weights_pubs = {task: s.declare_publisher(weights_key(run, task), **RELIABLE) for task in self.learner.tasks}
        self._stats_pub = s.declare_publisher(stats_key(run), **RELIABLE)
        self._control_pub = s.declare_publisher(control_key(run), **RELIABLE)
        self._declared = [
            s.declare_subscriber(trajectory_key(run), lambda sample: self._enqueue("trajectory", sample)),
            s.declare_subscriber(heartbeat_key(run), lambda sample: self._enqueue("heartbeat", sample)),
            s.declare_queryable(config_key(run), self._answer_config),
            *(s.declare_queryable(weights_key(run, task), self._weights_answer(task)) for task in self.learner.tasks),
        ]

    def _enqueue(self, kind: str, sample: zenoh.Sample) -> None:
        if not self.inbox.put(kind, str(sample.key_expr), sample.payload.to_bytes()):
            self.rejected["inbox full"] += 1

    def _answer_config(self, query: zenoh.Query) -> None:
        query.reply(config_key(self.node.run), self.served_config.to_json().encode())

    def _weights_answer(self, task: int) -> Callable[[zenoh.Query], None]:
        def answer(query: zenoh.Query) -> None:
            payload = self._weights_payload.get(task)
            if payload is not None:
                query.reply(weights_key(self.node.run, task), payload)
        return answer

    def publish_weights(self, task: int) -> None:
        payload = encode(self.learner.task_learners[task].weights())
        self._weights_payload[task] = payload
        self._weights_pubs[task].put(payload)

    def send_control(self, message: Control) -> None:
        self._control_pub.put(encode(message))

    @contextmanager
    def workers_paused(self, reason: str, seconds: float = MAX_PAUSE_S) -> Iterator[None]:
        """Workers stop stepping inside the block (at most `seconds`): for work of the learner's
        own, such as an evaluation, during which it reads no chunks."""
        self.send_control(Pause(seconds, reason))
        try:
            yield
        finally:
            self.send_control(Pause(0.0, reason))
            self._last_chunk = time.monotonic()  # the silence of a pause is no stall

    def override_env(self, message: EnvOverride, served: TrainConfig) -> None:
        """Change every worker's env now (`message`: the orchestrator's schedules) and serve
        `served`, the run config with the change already in it, to workers that join later. The
        node computes neither: the change's owner (the orchestrator's run state) made both."""
        self.served_config = served
        self.send_control(message)

    # ------------------------------------------------------------------ main loop
    def run(self, on_update: Callable[[int, dict], None] | None = None, timeout_s: float | None = None,
            restart_workers: bool = False, local_workers: Sequence[BaseProcess] = ()) -> dict:
        """Learn until the budget is used (or `stop()`, or `timeout_s`); returns the summary.
        `restart_workers`: the final `stop` tells workers to fetch the next phase's config.
        `local_workers`: the worker processes this machine started; if every one of them has
        exited and no other worker is alive, nothing can feed the learner any more and `run`
        raises instead of waiting for ever (a worker that cannot build its env or parse the run
        config exits at start)."""
        for task, task_learner in self.learner.task_learners.items():
            stats = task_learner.warm_start()
            if stats:
                log.info("task %d BC warm start: %s", task, stats)
            self.publish_weights(task)
        listen, connect = self.node.zenoh.endpoints()
        log.info("learner for run %r on %s: tasks %s, waiting for workers", self.node.run, listen or connect,
                 self.learner.tasks)
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        self._last_chunk = time.monotonic()
        while not (self.learner.done or self._stop or (deadline and time.monotonic() > deadline)):
            try:
                kind, key, payload = self.inbox.get(timeout=0.2)
            except queue.Empty:
                self._check_workers()
                self._check_local_workers(local_workers)
                self._check_starved(local_workers)
                continue
            self._handle(kind, key, payload)
            for task, stats in self.learner.step().items():
                self._after_update(task, stats, on_update)
            if self.inbox.empty():  # after a long update, read the backlog first: the "silent" worker's messages may be in it
                self._check_workers()
        self.send_control(Stop("budget learned" if self.learner.done else "learner stopped", restart_workers))
        return self._summary()

    def stop(self) -> None:
        self._stop = True

    def _handle(self, kind: str, key: str, payload: bytes) -> None:
        try:
            message = decode(payload, expect=kind)
        except MessageError as exc:
            self.rejected[str(exc).split(":")[0]] += 1
            self.rate_log.warning(str(exc).split(":")[0], "rejected a %s message: %s", kind, exc)
            return
        certificate, worker_id = sender(key)
        if message.worker_id != worker_id:  # with TLS the key's certificate chunk is the sender's own
            self.rejected["worker id not its key's"] += 1
            self.rate_log.warning("forged id", "rejected a %s message claiming worker %r on %s", kind,
                                  message.worker_id, key)
            return
        name = worker_id if certificate == LOCAL_SENDER else f"{certificate}/{worker_id}"
        if isinstance(message, Heartbeat):
            self._heard(name).timing = dict(message.timing)
        elif isinstance(message, TrajectoryChunk):
            record = self._heard(name)
            problem = self.learner.submit(message, source=certificate)
            if problem is None:
                record.chunks += 1
                self._last_chunk = time.monotonic()
                record.latest_version[message.task] = message.policy_version
            else:
                self.rate_log.warning(problem.split(":")[0], "dropped a chunk from %s: %s", message.worker_id, problem)

    def _heard(self, worker_id: str) -> WorkerRecord:
        now = time.monotonic()
        record = self.workers.get(worker_id)
        if record is None or not record.alive:
            log.info("worker %s %s", worker_id, "joined" if record is None else "is back")
            record = record or WorkerRecord(first_seen=now, last_seen=now)
            record.alive = True
            self.workers[worker_id] = record
        record.last_seen = now
        return record

    def _check_local_workers(self, processes: Sequence[BaseProcess]) -> None:
        if not processes or any(p.exitcode is None for p in processes):
            return
        if any(record.alive for record in self.workers.values()):
            return  # remote workers (or local ones not yet counted gone) still feed the learner
        codes = [p.exitcode for p in processes]
        raise RuntimeError(f"all {len(processes)} local rollout workers exited (exit codes {codes}) and no other "
                           f"worker is alive, with {self._steps_left()} env steps still to learn: "
                           "see the workers' errors above")

    def _steps_left(self) -> int:
        return self.learner.config.total_env_steps - self.learner.env_steps

    def _check_starved(self, processes: Sequence[BaseProcess]) -> None:
        now = time.monotonic()
        silent = now - self._last_chunk
        if silent < self.node.starved_warning_s or now - self._last_starved_warning < self.node.starved_warning_s:
            return
        self._last_starved_warning = now
        heard = ", ".join(f"{w} ({'alive' if r.alive else 'silent'}, {r.chunks} chunks)"
                          for w, r in self.workers.items())
        log.warning("no trajectory chunk for %.0f s with %d env steps still to learn; workers heard: %s; local "
                    "worker processes running: %d of %d", silent, self._steps_left(), heard or "none",
                    sum(p.exitcode is None for p in processes), len(processes))

    def _check_workers(self) -> None:
        now = time.monotonic()
        for worker_id, record in self.workers.items():
            if record.alive and now - record.last_seen > self.node.worker_timeout_s:
                record.alive = False
                log.warning("worker %s silent for %.0f s: counted as gone (nothing waits for it)", worker_id,
                            now - record.last_seen)

    def _after_update(self, task: int, stats: dict, on_update) -> None:
        self.publish_weights(task)
        curriculum = self.learner.task_learners[task].curriculum
        if curriculum is not None:  # every update: a worker that joined late catches up at the next one
            self.send_control(SetStartFrontiers(task, list(curriculum.frontiers), list(curriculum.solved)))
        stats = {"task": task, "version": self.learner.task_learners[task].version,
                 "workers_alive": sum(r.alive for r in self.workers.values()), **stats,
                 "encode_publish_share": self.encode_publish_share()}
        self.history.append(stats)
        self._stats_pub.put(encode(Stats("learner", stats)))
        if self.node.out:
            with open(Path(self.node.out) / STATS_FILE, "a") as f:
                f.write(json.dumps(stats) + "\n")
        (log.info if self.node.log_updates else log.debug)(
            "task %d v%d: %d env steps (%.0f/s), return %.2f, success %.2f, lag %.2f, workers %d", task,
            stats["version"], stats["env_steps"], stats["time/env_steps_per_s"], stats.get("episode/return", float("nan")),
            stats.get("episode/success_rate", float("nan")), stats["lag/mean"], stats["workers_alive"])
        if on_update:
            on_update(task, stats)

    def encode_publish_share(self) -> float:
        """Share of the workers' time spent encoding and publishing chunks (from their heartbeats)."""
        spent = sum(r.timing.get("encode_publish_s", 0.0) for r in self.workers.values())
        total = sum(r.timing.get("total_s", 0.0) for r in self.workers.values())
        return spent / total if total > 0 else 0.0

    def _summary(self) -> dict:
        summary = {**self.learner.summary(), "updates": len(self.history), "rejected": dict(self.rejected),
                   "dropped": dict(self.learner.dropped), "rejected_episodes": dict(self.learner.rejected_episodes),
                   "encode_publish_share": self.encode_publish_share(),
                   "workers": {w: dict(chunks=r.chunks, latest_version=r.latest_version, alive=r.alive)
                               for w, r in self.workers.items()}}
        if self.node.out:
            (Path(self.node.out) / "summary.json").write_text(json.dumps(summary, indent=1))
        return summary

    def close(self) -> None:
        for entity in (*self._declared, *self._weights_pubs.values(), self._stats_pub, self._control_pub):
            entity.undeclare()
        if self._own_session:
            self.session.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m workers.learner", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", help="a TrainConfig JSON file (default: the built-in defaults)")
    parser.add_argument("--run", default="main", help="run name: the Zenoh key prefix rcgrasp/<run>/")
    parser.add_argument("--listen", action="append", help=f"Zenoh endpoint to listen on (default {DEFAULT_ENDPOINT})")
    parser.add_argument("--connect", action="append", default=[], help="Zenoh endpoint to connect to")
    parser.add_argument("--out", help="folder for stats.jsonl and summary.json")
    add_security_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    config = TrainConfig.load(args.config) if args.config else TrainConfig()
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
    zconfig = ZenohConfig(listen=args.listen or ([] if args.connect else [DEFAULT_ENDPOINT]), connect=args.connect,
                          tls=tls_from_arguments(args, "learner"), insecure=args.insecure)
    try:
        node = LearnerNode(config, LearnerNodeConfig(run=args.run, zenoh=zconfig, out=args.out))
    except ValueError as exc:
        raise SystemExit(f"workers.learner: {exc}") from None
    try:
        summary = node.run()
    finally:
        node.close()
    print(json.dumps({k: v for k, v in summary.items() if not isinstance(v, dict)}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
