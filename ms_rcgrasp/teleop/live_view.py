"""A teleop session live in Foxglove: a foxglove-sdk WebSocket server publishing, while recording,
every message the MCAP file gets, on the same topics with the same JSON schemas.

So a second person can watch the session in Foxglove (open connection, `ws://127.0.0.1:PORT`)
with the layout they use for the recordings. The server binds to loopback only: the stream is
unauthenticated, so reach it from another machine through an SSH tunnel
(`ssh -L 8765:127.0.0.1:8765 robot-pc`).
"""

from __future__ import annotations

import json
import time

import foxglove

from ..transport import is_loopback_host
from ..demos.episodes import SCHEMAS, TOPICS


class LiveView:
    def __init__(self, port: int = 8765, host: str = "127.0.0.1"):
        if not is_loopback_host(host):
            raise ValueError(f"the live view streams unauthenticated; it binds to loopback only, not {host!r} "
                             "(use an SSH tunnel to watch from another machine)")
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name="rcgrasp teleop", host=host, port=port, context=self.context)
        schemas = {name: foxglove.Schema(name=name, encoding="jsonschema", data=json.dumps(s).encode())
                   for name, s in SCHEMAS.items()}
        self.channels = {topic: foxglove.Channel(topic, schema=schemas[schema], message_encoding="json",
                                                 context=self.context) for topic, schema in TOPICS.items()}

    @property
    def port(self) -> int:
        return self.server.port

    def log(self, topic: str, data: bytes) -> None:
        """One message as the recording wrote it, stamped now (the viewer follows wall-clock time)."""
        self.channels[topic].log(data, log_time=time.time_ns())

    def close(self) -> None:
        self.server.stop()
