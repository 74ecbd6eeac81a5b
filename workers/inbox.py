"""What reaches a node from Zenoh's threads waits here, bounded, until its main loop takes it: a
callback only enqueues bytes, never touching the env, the policies or the learner. A rollout
worker keeps the newest weights and the controls (`Inbox`), the learner node every chunk and
heartbeat up to a count and a byte budget (`MessageQueue`)."""

from __future__ import annotations

import queue
import threading

import zenoh

from ms_rcgrasp.logs import RateLimitedLog
from ms_rcgrasp.messages import MessageError, decode
from ms_rcgrasp.rl.rollout import RolloutCollector

MAX_VERSION_STEP = 64
"""how far one weights message may move a task's policy version ahead: the learner adds 1 per
update, so a version far ahead is a peer that would otherwise pin the worker to its weights (every
real update after it would look older)"""
MAX_PENDING_CONTROLS = 256
"""control messages waiting for the main loop; a flood beyond it is dropped and counted"""


class Inbox:
    """The newest weights payload per key and the control payloads in arrival order."""

    def __init__(self):
        self._lock = threading.Lock()
        self.weights: dict[str, bytes] = {}
        self.controls: list[bytes] = []
        self.dropped_controls = 0
        """control messages refused because `MAX_PENDING_CONTROLS` were already waiting"""

    def on_weights(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.weights[str(sample.key_expr)] = sample.payload.to_bytes()

    def on_control(self, sample: zenoh.Sample) -> None:
        with self._lock:
            if len(self.controls) < MAX_PENDING_CONTROLS:
                self.controls.append(sample.payload.to_bytes())
            else:
                self.dropped_controls += 1

    def take_weights(self) -> dict[str, bytes]:
        with self._lock:
            pending, self.weights = self.weights, {}
        return pending

    def take_controls(self) -> list[bytes]:
        with self._lock:
            pending, self.controls = self.controls, []
        return pending

    def clear(self) -> None:
        """Forget what waits: nothing of one phase reaches the next."""
        with self._lock:
            self.weights, self.controls = {}, []


class MessageQueue:
    """(kind, key, payload) in arrival order, at most `size` of them and `max_bytes` of payload:
    a message may be 256 MiB, so a count alone bounds nothing."""

    def __init__(self, size: int, max_bytes: int):
        self._queue: queue.Queue[tuple[str, str, bytes]] = queue.Queue(maxsize=size)
        self._lock = threading.Lock()
        self.max_bytes, self.bytes = max_bytes, 0

    def put(self, kind: str, key: str, payload: bytes) -> bool:
        """Enqueue; False (nothing kept) when the count or the bytes would overflow."""
        with self._lock:
            if self.bytes + len(payload) > self.max_bytes:
                return False
            try:
                self._queue.put_nowait((kind, key, payload))
            except queue.Full:
                return False
            self.bytes += len(payload)
        return True

    def get(self, timeout: float) -> tuple[str, str, bytes]:
        """The oldest message; `queue.Empty` after `timeout` s without one."""
        kind, key, payload = self._queue.get(timeout=timeout)
        with self._lock:
            self.bytes -= len(payload)
        return kind, key, payload

    def qsize(self) -> int:
        return self._queue.qsize()

    def waiting(self, kind: str) -> int:
        """How many messages of `kind` wait (the pipeline tests watch a pause with it)."""
        with self._queue.mutex:
            return sum(k == kind for k, _, _ in self._queue.queue)

    def empty(self) -> bool:
        return self._queue.empty()


def apply_weights(collector: RolloutCollector, pending: dict[str, bytes], rate_log: RateLimitedLog) -> None:
    """Hand the collector each newer, valid weights message; a bad one is logged and the acting
    weights kept."""
    for key, payload in pending.items():
        try:
            message = decode(payload, expect="weights")
            current = collector.versions.get(message.task, -1)
            if message.policy_version <= current:
                continue  # older than what acts now: the learner has moved on
            if message.policy_version - current > MAX_VERSION_STEP:
                raise ValueError(f"policy version {message.policy_version} jumps more than {MAX_VERSION_STEP} "
                                 f"past the current {current} (the learner adds 1 per update)")
            collector.set_weights(message.task, message.policy_version, message.arrays)
        except (MessageError, ValueError) as exc:
            rate_log.warning("weights", "ignored weights on %s (keeping the current ones): %s", key, exc)
