"""Zenoh key expressions of one training run: `rcgrasp/<run>/<topic>` (docs/protocol.md)."""

from __future__ import annotations

import re

RUN_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def check_run(run: str) -> str:
    """Run names become key-expression chunks: no wildcards, separators or spaces."""
    if not RUN_NAME.match(run):
        raise ValueError(f"run name {run!r} must be 1-64 letters, digits, '_', '.' or '-'")
    return run


def trajectory_key(run: str) -> str:
    return f"rcgrasp/{check_run(run)}/trajectory"


def weights_key(run: str, task: int | str = "*") -> str:
    return f"rcgrasp/{check_run(run)}/weights/{task}"


def config_key(run: str) -> str:
    return f"rcgrasp/{check_run(run)}/config"


def heartbeat_key(run: str, worker_id: str = "*") -> str:
    return f"rcgrasp/{check_run(run)}/heartbeat/{worker_id}"


def stats_key(run: str) -> str:
    return f"rcgrasp/{check_run(run)}/stats"


def control_key(run: str) -> str:
    return f"rcgrasp/{check_run(run)}/control"
