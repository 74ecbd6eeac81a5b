"""Recording a demo set: the progress bar, and parallel recorders that make the set one would."""

from __future__ import annotations

import pytest

from ms_rcgrasp.demos.dataset import DemoSet


@pytest.mark.slow
def test_recording_shows_a_progress_bar_over_the_requested_episodes(tmp_path, capfd):
    from ms_rcgrasp.teleop.record import record_demos

    from ..net import free_endpoint

    summary = record_demos(tmp_path / "set", episodes=2, seed=21, endpoint=free_endpoint(), session="bar")
    err = capfd.readouterr().err
    assert summary["episodes"] == 2
    assert "demos: 100%" in err and "2/2" in err and "successful=" in err


@pytest.mark.slow
def test_parallel_recorders_make_the_set_one_recorder_would(tmp_path):
    """Two client-operator pairs on consecutive seeds: the files are numbered in seed order after
    the episodes already there, and the parts' folder is gone."""
    from ms_rcgrasp.teleop.record import PARTS, record_demos

    from ..net import free_endpoint

    folder = tmp_path / "set"
    record_demos(folder, episodes=1, seed=30, endpoint=free_endpoint(), session="first")
    summary = record_demos(folder, episodes=3, seed=31, endpoint=free_endpoint(), session="par", parallel=2)
    assert summary["episodes"] == 4 and summary["successful"] == 4
    files = sorted(folder.glob("episode_*.mcap"))
    assert [f.name for f in files] == [f"episode_{i:04d}.mcap" for i in range(4)]
    assert [int(e.start["seed"]) for e in DemoSet(folder).episodes] == [30, 31, 32, 33]
    assert not (folder / PARTS).exists()
