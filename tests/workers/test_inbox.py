"""What waits between Zenoh's threads and a node's main loop: bounded, newest weights per key."""

from __future__ import annotations

import queue
from types import SimpleNamespace

import pytest

from workers.inbox import Inbox, MessageQueue


def _sample(key: str, payload: bytes) -> SimpleNamespace:
    return SimpleNamespace(key_expr=key, payload=SimpleNamespace(to_bytes=lambda: payload))


def test_a_message_queue_is_bounded_by_count_and_bytes_and_keeps_order():
    q = MessageQueue(size=2, max_bytes=100)
    assert q.put("trajectory", "k", b"a" * 10) and q.put("heartbeat", "k", b"b")
    assert not q.put("trajectory", "k", b"c"), "a third message is over the count"
    assert q.waiting("trajectory") == 1 and q.waiting("heartbeat") == 1
    assert q.get(timeout=0.1) == ("trajectory", "k", b"a" * 10) and q.bytes == 1
    assert not q.put("trajectory", "k", b"d" * 100), "100 more bytes would pass the byte budget"
    assert q.get(timeout=0.1)[2] == b"b" and q.empty()
    with pytest.raises(queue.Empty):
        q.get(timeout=0.01)


def test_the_workers_inbox_keeps_the_newest_weights_per_key_and_forgets_a_phase():
    inbox = Inbox()
    inbox.on_weights(_sample("rcgrasp/main/weights/1", b"v1"))
    inbox.on_weights(_sample("rcgrasp/main/weights/1", b"v2"))
    inbox.on_weights(_sample("rcgrasp/main/weights/2", b"w1"))
    assert inbox.take_weights() == {"rcgrasp/main/weights/1": b"v2", "rcgrasp/main/weights/2": b"w1"}
    assert inbox.take_weights() == {}
    inbox.on_control(_sample("rcgrasp/main/control", b"stop"))
    inbox.on_weights(_sample("rcgrasp/main/weights/1", b"v3"))
    inbox.clear()
    assert inbox.take_controls() == [] and inbox.take_weights() == {}
