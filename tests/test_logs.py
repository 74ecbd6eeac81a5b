"""One log line per reason per interval, with the count of what was held back."""

from __future__ import annotations

import logging

from ms_rcgrasp.logs import RateLimitedLog


def test_rate_limited_log_reports_once_per_interval(caplog):
    log = RateLimitedLog(logging.getLogger("rl"), interval=60.0)
    with caplog.at_level("WARNING"):
        for _ in range(5):
            log.warning("r", "bad %s", 1)
    assert len(caplog.records) == 1 and log.counts["r"] == 5
