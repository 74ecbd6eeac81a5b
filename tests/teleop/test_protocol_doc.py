"""The example publisher in docs/teleop-protocol.md is short and really drives the client."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ms_rcgrasp.demos.episodes import read_episode

DOC = Path(__file__).resolve().parents[2] / "docs" / "teleop-protocol.md"


def _example() -> str:
    return re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)


def test_example_is_at_most_25_lines():
    assert len(_example().strip().splitlines()) <= 25


@pytest.mark.slow
def test_example_publisher_drives_the_client(teleop):
    client, endpoint = teleop(episodes=1, session="default")
    code = _example().replace("tcp/127.0.0.1:7447", endpoint)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        finished = client.run()
    finally:
        proc.kill()
        proc.wait(timeout=10)
    assert len(finished) == 1
    episode = read_episode(finished[0]["path"])
    drift = np.linalg.norm(np.subtract(episode.steps[5]["target_position"], episode.steps[-1]["target_position"]))
    assert len(episode.steps) > 10 and drift < 0.05, "the example's target (pre-grasp point) stays put"
    tcp = np.array([s["pose_state"][49:52] for s in episode.steps])  # the TCP frame of the pose state
    goal = np.asarray(episode.steps[-1]["target_position"])
    assert np.linalg.norm(tcp[-1] - goal) < 0.5 * np.linalg.norm(tcp[0] - goal), "the hand moved toward it"
