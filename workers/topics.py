"""Zenoh key expressions of one training run: `rcgrasp/<run>/<topic>` (docs/protocol.md)."""

from __future__ import annotations

import re

RUN_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def check_run(run: str) -> str:
    """Run names become key-expression chunks: no wildcards, separators or spaces."""
    if not RUN_NAME.match(run):
        raise ValueError(f"run name {run!r} must be 1-64 letters, digits, '_', '.' or '-'")
    return run


LOCAL_SENDER = "local"
"""the certificate chunk of a sender's keys without TLS (loopback peers are trusted as one)"""


def trajectory_key(run: str, certificate: str = "*", worker_id: str = "*") -> str:
    """`rcgrasp/<run>/trajectory/<certificate>/<worker>`: with TLS, access control lets a worker
    certificate put only under its own name, so the key says who sent a chunk (`sender`)."""
    return f"rcgrasp/{check_run(run)}/trajectory/{_chunk(certificate)}/{_chunk(worker_id)}"


def weights_key(run: str, task: int | str = "*") -> str:
    return f"rcgrasp/{check_run(run)}/weights/{task}"


def config_key(run: str) -> str:
    return f"rcgrasp/{check_run(run)}/config"


def heartbeat_key(run: str, certificate: str = "*", worker_id: str = "*") -> str:
    return f"rcgrasp/{check_run(run)}/heartbeat/{_chunk(certificate)}/{_chunk(worker_id)}"


def sender(key: str) -> tuple[str, str]:
    """(certificate, worker id) of a trajectory or heartbeat key."""
    *_, certificate, worker_id = str(key).split("/")
    return certificate, worker_id


def _chunk(name: str) -> str:
    """A name as one key chunk: a wildcard, or a name without separators or wildcards."""
    if name != "*" and not RUN_NAME.match(name):
        raise ValueError(f"{name!r} must be 1-64 letters, digits, '_', '.' or '-' to name a key chunk")
    return name


def stats_key(run: str) -> str:
    return f"rcgrasp/{check_run(run)}/stats"


def control_key(run: str) -> str:
    return f"rcgrasp/{check_run(run)}/control"
