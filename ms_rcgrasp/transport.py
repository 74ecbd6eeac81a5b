"""Opening Zenoh sessions from one small config, for every process of the project.

Peer mode on loopback is the embedded default: the teleop client listens on
`tcp/127.0.0.1:7447` and everything else connects to it, so nothing (no router, no multicast)
has to be set up. Across machines, pass `--listen tcp/0.0.0.0:7447` on one side and
`--connect tcp/HOST:7447` on the other, or point `mode="client"` at a zenohd router.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass
class ZenohConfig:
    mode: str = "peer"
    """'peer' (default) or 'client' (through a zenohd router)"""
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    multicast_scouting: bool = False
    """off by default: explicit endpoints work in sandboxes and containers where multicast does not"""

    def to_zenoh(self) -> zenoh.Config:
        if self.mode not in ("peer", "client"):
            raise ValueError(f"zenoh mode must be 'peer' or 'client', got {self.mode!r}")
        config = zenoh.Config()
        config.insert_json5("mode", json.dumps(self.mode))
        config.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        if self.connect:
            config.insert_json5("connect/endpoints", json.dumps(self.connect))
        if self.listen:
            config.insert_json5("listen/endpoints", json.dumps(self.listen))
        return config


def open_session(config: ZenohConfig) -> zenoh.Session:
    try:
        return zenoh.open(config.to_zenoh())
    except zenoh.ZError as exc:
        raise RuntimeError(f"could not open a Zenoh session ({config}): {exc}") from exc


def free_loopback_endpoint() -> str:
    """A loopback endpoint on a free port: local jobs never collide with a running client or learner."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"
