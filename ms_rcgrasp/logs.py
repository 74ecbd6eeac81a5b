"""Logging shared by every long-running process (teleop client, rollout workers, learner).

Bad input arrives at message rate; one line per reason every few seconds, with a count of what was
held back, says what is wrong without flooding the log.
"""

from __future__ import annotations

import logging
import time

import numpy as np


class RateLimitedLog:
    """One log line per reason at most every `interval` seconds, with a count of what was held back."""

    def __init__(self, logger: logging.Logger, interval: float = 2.0):
        self.logger = logger
        self.interval = interval
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def warning(self, reason: str, message: str, *args) -> None:
        self.counts[reason] = self.counts.get(reason, 0) + 1
        now = time.monotonic()
        if now - self._last.get(reason, -np.inf) < self.interval:
            self._held[reason] = self._held.get(reason, 0) + 1
            return
        held = self._held.pop(reason, 0)
        suffix = f" (+{held} more since last report)" if held else ""
        self.logger.warning(message + suffix, *args)
        self._last[reason] = now
