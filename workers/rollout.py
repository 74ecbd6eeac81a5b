"""A rollout worker: start it by hand on any machine that reaches the learner.

    python -m workers.rollout --connect tcp/HOST:7447 [--run main] [--worker-id NAME]

It asks the learner for the run's `TrainConfig` and the current weights (Zenoh queries), builds
the env from that config, and then loops: apply the newest weights (validated; a bad message is
logged and the old weights kept), step the env, publish finished chunks tagged with its id and
the acting policy version, and send a heartbeat with its timing every `heartbeat_s`. It stops on
the learner's `stop`, on SIGTERM/SIGINT, or after `max_steps`.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import threading
import time
import zlib
from dataclasses import dataclass, field

import torch
import zenoh

from ms_rcgrasp.messages import (CONTROL_KINDS, EnvOverride, Heartbeat, MessageError, Pause, SetRewardWeights,
    SetStartFrontiers, Stop, WeightsMessage, decode, encode)
from ms_rcgrasp.rl.config import TrainConfig
from ms_rcgrasp.rl.policy import RecurrentPolicy
from ms_rcgrasp.rl.reverse_curriculum import sampler_for
from ms_rcgrasp.rl.rollout import RolloutCollector, env_tasks, make_env
from ms_rcgrasp.rl.start_replay import replay_for
from ms_rcgrasp.logs import RateLimitedLog
from ms_rcgrasp.transport import DEFAULT_ENDPOINT, ZenohConfig, add_security_arguments, open_session, tls_from_arguments

from .inbox import Inbox, apply_weights
from .topics import LOCAL_SENDER, RUN_NAME, config_key, control_key, heartbeat_key, trajectory_key, weights_key

log = logging.getLogger("rcgrasp.worker")
RELIABLE = dict(congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
PAUSED_POLL_S = 0.05
"""how often a paused worker looks for the resume, s"""


def default_worker_id() -> str:
    return f"{socket.gethostname()}-{os.getpid()}"[:64].replace("/", "-")


@dataclass
class WorkerConfig:
    run: str = "main"
    worker_id: str = field(default_factory=default_worker_id)
    zenoh: ZenohConfig = field(default_factory=lambda: ZenohConfig(connect=[DEFAULT_ENDPOINT]))
    seed: int | None = None
    """env seed; None: the run's seed plus a hash of the worker id (distinct per worker)"""
    connect_timeout_s: float | None = 300.0
    """how long to wait for the learner's answer (at start, and while the orchestrator prepares
    its next phase: initial-state pools take a minute). None: as long as the launcher lives
    (`start_worker`'s workers: their learner may be in a BC warm start that took over 300 s on a
    loaded machine, and the orphan check ends them if the launcher dies)"""
    heartbeat_s: float = 2.0
    max_steps: int | None = None
    parent_pid: int | None = None
    """stop when this process is no longer our parent (the launcher's, so that workers never
    outlive a killed orchestrator); None for workers started by hand"""

    def __post_init__(self):
        if not RUN_NAME.match(self.worker_id):
            raise ValueError(f"worker id {self.worker_id!r} must be 1-64 letters, digits, '_', '.' or '-'")


class WorkerStopped(Exception):
    """Asked to stop (signal, or the launcher gone) before the learner answered."""


class PhaseMoved(Exception):
    """The learner served another run config while this worker started a phase on the one it
    fetched: a `stop` or env override sent before it listened for them may have passed it by."""


class RolloutWorker:
    def __init__(self, config: WorkerConfig):
        self.config = config
        self.session = open_session(config.zenoh)
        self.rate_log = RateLimitedLog(log)
        self.inbox = Inbox()
        self.stop_requested = threading.Event()
        self.restart_requested = threading.Event()
        self.timing = dict(encode_publish_s=0.0, total_s=0.0, env_s=0.0, policy_s=0.0)
        self.chunks_sent = 0
        self.paused_until = 0.0
        """monotonic time until which the learner asked this worker not to step (`Pause`)"""

    # ------------------------------------------------------------------ startup queries
    def _query(self, key: str, what: str, phase_config: bytes | None = None) -> bytes:
        """The learner's answer on `key`, asked again until it comes. `phase_config`: the run
        config this worker's phase was built from; while the answer waits, a learner serving
        another one raises `PhaseMoved` (the phase it is for has ended)."""
        timeout = self.config.connect_timeout_s
        deadline = float("inf") if timeout is None else time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.stop_requested.is_set() or self._orphaned():
                raise WorkerStopped(f"stopped while waiting for the {what}")
            answer = self._answer(key)
            if answer is not None:
                return answer
            if phase_config is not None and self._answer(config_key(self.config.run)) not in (None, phase_config):
                raise PhaseMoved(f"the learner's run config changed while waiting for the {what}")
            time.sleep(0.5)
        raise TimeoutError(f"no learner answered for the {what} on {key} within {self.config.connect_timeout_s:.0f} s: "
                           f"is the learner of run {self.config.run!r} running, and do the endpoints "
                           f"{self.config.zenoh.connect or self.config.zenoh.listen} reach it?")

    def _answer(self, key: str) -> bytes | None:
        for reply in self.session.get(key, timeout=2.0):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
        return None

    def fetch_config(self) -> TrainConfig:
        return TrainConfig.from_json(self._fetch_config_bytes().decode())

    def _fetch_config_bytes(self) -> bytes:
        return self._query(config_key(self.config.run), "run config")

    def _fetch_weights(self, task: int, phase_config: bytes) -> WeightsMessage:
        message = decode(self._query(weights_key(self.config.run, task), f"task {task} weights", phase_config),
                         expect="weights")
        if message.task != task:
            raise MessageError(f"asked for task {task} weights, got task {message.task}")
        return message

    # ------------------------------------------------------------------ main loop
    def run(self) -> int:
        """Collect until stopped; returns the env steps taken. A `stop` with `restart` (the
        orchestrator moving to its next phase) makes the worker fetch the new config and go on."""
        steps = 0
        while True:
            try:
                steps += self._run_phase()
            except WorkerStopped as exc:
                log.info("worker %s: %s", self.config.worker_id, exc)
                return steps
            except PhaseMoved as exc:
                log.info("worker %s: %s; starting again on the new one", self.config.worker_id, exc)
                continue
            if not self.restart_requested.is_set() or self._orphaned():
                return steps
            self.restart_requested.clear()
            self.stop_requested.clear()
            log.info("worker %s: the run moves on; fetching its new config", self.config.worker_id)

    def _run_phase(self) -> int:
        """One phase: build the env and policies from the learner's config, listen for its
        weights and controls, then collect. The config is asked for again once this worker
        listens: a learner that serves another one by then has ended the phase (its `stop` may
        have come before the subscription), and the worker starts over on the new config."""
        served = self._fetch_config_bytes()
        run_config = TrainConfig.from_json(served.decode())
        torch.set_num_threads(run_config.torch_threads)
        env = make_env(run_config.env)
        seed = self.config.seed if self.config.seed is not None else run_config.seed + zlib.crc32(self.config.worker_id.encode()) % 100_000
        tasks = env_tasks(env, run_config.single_policy)
        policies = {task: RecurrentPolicy(run_config.policy_for(task)) for task in tasks}
        collector = RolloutCollector(env, policies, run_config.chunk_steps, self.config.worker_id, seed=seed,
                                     single_policy=run_config.single_policy,
                                     start_sampler=sampler_for(run_config, tasks, seed),
                                     start_replay=replay_for(run_config, env, seed))
        run, me = self.config.run, self.certificate
        publisher = self.session.declare_publisher(trajectory_key(run, me, self.config.worker_id), **RELIABLE)
        heartbeat = self.session.declare_publisher(heartbeat_key(run, me, self.config.worker_id), **RELIABLE)
        subs = [self.session.declare_subscriber(weights_key(run), self.inbox.on_weights),
                self.session.declare_subscriber(control_key(run), self.inbox.on_control)]
        try:
            for task in collector.tasks:
                weights = self._fetch_weights(task, served)
                collector.set_weights(task, weights.policy_version, weights.arrays)
            if self._fetch_config_bytes() != served:
                raise PhaseMoved("the learner's run config changed while this worker started")
            log.info("worker %s: %s, tasks %s, versions %s", self.config.worker_id, run_config.env.env_id,
                     collector.tasks, collector.versions)
            self._collect(env, collector, publisher, heartbeat)
        finally:
            for entity in (*subs, publisher, heartbeat):
                entity.undeclare()
            self.inbox.clear()
            env.close()
        log.info("worker %s: %d env steps, %d chunks, phase over", self.config.worker_id, collector.env_steps,
                 self.chunks_sent)
        return collector.env_steps

    def _collect(self, env, collector: RolloutCollector, publisher, heartbeat) -> None:
        """Step, publish chunks and beat until stopped (or `max_steps`), following the controls."""
        self.timing = dict(encode_publish_s=0.0, total_s=0.0, env_s=0.0, policy_s=0.0)
        self.chunks_sent, self.paused_until = 0, 0.0  # a pause ends with its phase
        start = last_beat = time.monotonic()
        while not self.stop_requested.is_set():
            self._apply_controls(env, collector)
            apply_weights(collector, self.inbox.take_weights(), self.rate_log)
            if time.monotonic() < self.paused_until:
                time.sleep(PAUSED_POLL_S)
                chunks = []
            else:
                collector.step()
                chunks = collector.take_chunks()
            if chunks:
                t0 = time.perf_counter()
                for chunk in chunks:
                    publisher.put(encode(chunk))
                self.timing["encode_publish_s"] += time.perf_counter() - t0
                self.chunks_sent += len(chunks)
            now = time.monotonic()
            if now - last_beat >= self.config.heartbeat_s or (chunks and self.chunks_sent == len(chunks)):
                self._beat(heartbeat, collector, now - start)
                last_beat = now
                if self._orphaned():
                    break
            if self.config.max_steps is not None and collector.env_steps >= self.config.max_steps:
                break
        self._beat(heartbeat, collector, time.monotonic() - start)

    @property
    def certificate(self) -> str:
        """The certificate chunk of this worker's keys: its TLS certificate's name (access control
        lets it put only there), or `local` on a plain loopback session."""
        tls = self.config.zenoh.tls
        if tls is None:
            return LOCAL_SENDER
        from ms_rcgrasp import certs

        return certs.identity(tls.folder, tls.role, tls.name).name

    def _orphaned(self) -> bool:
        if self.config.parent_pid is None or os.getppid() == self.config.parent_pid:
            return False
        log.warning("worker %s: its launcher (pid %d) is gone: stopping", self.config.worker_id, self.config.parent_pid)
        return True

    def _beat(self, publisher, collector: RolloutCollector, elapsed: float) -> None:
        self.timing.update(total_s=elapsed, env_s=collector.timing.env_s, policy_s=collector.timing.policy_s)
        publisher.put(encode(Heartbeat(self.config.worker_id, collector.env_steps,
                                       {str(t): v for t, v in collector.versions.items()}, dict(self.timing))))

    # ------------------------------------------------------------------ the controls, between steps
    def _apply_controls(self, env, collector: RolloutCollector) -> None:
        for payload in self.inbox.take_controls():
            try:
                message = decode(payload, expect=CONTROL_KINDS)
            except MessageError as exc:
                self.rate_log.warning("control", "ignored a control message: %s", exc)
                continue
            if isinstance(message, Stop):
                log.info("worker %s: the learner says stop (%s)", self.config.worker_id, message.reason)
                if message.restart:
                    self.restart_requested.set()
                self.stop_requested.set()
            elif isinstance(message, Pause):
                self.paused_until = time.monotonic() + message.seconds
            elif isinstance(message, SetStartFrontiers):
                self._set_start_frontiers(collector, message)
            else:
                self._override_env(env, message)

    def _override_env(self, env, message: EnvOverride) -> None:
        """Apply a reward-weight or tolerance change; a bad name or value changes nothing."""
        try:
            if isinstance(message, SetRewardWeights):
                new = env.get_wrapper_attr("set_reward_weights")(message.task, **message.weights)
                log.info("worker %s: task %d reward weights now %s", self.config.worker_id, message.task, new)
            else:
                new = env.get_wrapper_attr("set_thresholds")(**message.thresholds)
                log.info("worker %s: grasp thresholds now %s", self.config.worker_id, new)
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            self.rate_log.warning(message.kind, "ignored %s: %s", message, exc)

    def _set_start_frontiers(self, collector: RolloutCollector, message: SetStartFrontiers) -> None:
        sampler = collector.start_sampler
        if sampler is None or sampler.task != message.task:
            return  # another phase's task, or this worker's env has no curriculum
        try:
            sampler.update(message.frontiers, message.solved)
        except (TypeError, ValueError) as exc:
            self.rate_log.warning("start frontiers", "ignored set_start_frontiers: %s", exc)

    def close(self) -> None:
        self.session.close()


def run_worker(config: WorkerConfig) -> int:
    """Process entry point (the launcher spawns this): SIGTERM/SIGINT stop the loop cleanly."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    worker = RolloutWorker(config)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: worker.stop_requested.set())
    try:
        return worker.run()
    finally:
        worker.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m workers.rollout", description=__doc__.split("\n\n")[0])
    parser.add_argument("--connect", action="append", help=f"learner's Zenoh endpoint (default {DEFAULT_ENDPOINT})")
    parser.add_argument("--listen", action="append", default=[], help="Zenoh endpoint to listen on")
    parser.add_argument("--mode", default="peer", choices=("peer", "client"))
    parser.add_argument("--run", default="main")
    parser.add_argument("--worker-id", default=default_worker_id())
    parser.add_argument("--seed", type=int)
    parser.add_argument("--max-steps", type=int)
    parser.add_argument("--connect-timeout", type=float, default=300.0)
    add_security_arguments(parser)
    args = parser.parse_args(argv)
    zconfig = ZenohConfig(mode=args.mode, connect=args.connect or [DEFAULT_ENDPOINT], listen=args.listen,
                          tls=tls_from_arguments(args, "worker"), insecure=args.insecure)
    try:
        run_worker(WorkerConfig(run=args.run, worker_id=args.worker_id, zenoh=zconfig, seed=args.seed,
                                max_steps=args.max_steps, connect_timeout_s=args.connect_timeout))
    except ValueError as exc:  # a refused endpoint, a missing certificate, a run config this worker refuses
        raise SystemExit(f"workers.rollout: {exc}") from None
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
