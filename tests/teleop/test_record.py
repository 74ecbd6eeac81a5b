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
    the episodes already there, and the parts' folder is gone; both pairs follow the recording's
    point-cloud setting (here none)."""
    from ms_rcgrasp.teleop.record import PARTS, record_demos

    from ..net import free_endpoint

    folder = tmp_path / "set"
    record_demos(folder, episodes=1, seed=30, endpoint=free_endpoint(), session="first")
    summary = record_demos(folder, episodes=3, seed=31, endpoint=free_endpoint(), session="par", parallel=2,
                           pointcloud_every=0)
    assert summary["episodes"] == 4 and summary["successful"] == 4
    files = sorted(folder.glob("episode_*.mcap"))
    assert [f.name for f in files] == [f"episode_{i:04d}.mcap" for i in range(4)]
    episodes = DemoSet(folder).episodes
    assert [int(e.start["seed"]) for e in episodes] == [30, 31, 32, 33]
    assert episodes[0].pointclouds and not any(e.pointclouds or e.estimates for e in episodes[1:])
    assert not (folder / PARTS).exists()


@pytest.mark.slow
def test_a_recording_over_the_test_mugs_names_each_episodes_shape(tmp_path, monkeypatch):
    """`record_demos(cup="test")`: each episode's mug is the one its seed draws, named in its file's
    metadata with that mug's grasp; the scripted operator grasps held-out shapes too."""
    from ms_rcgrasp.objects.catalog import resolve_cups
    from ms_rcgrasp.objects.cup import load_cup_spec
    from ms_rcgrasp.teleop.record import record_demos

    from ..net import free_endpoint

    monkeypatch.setenv("MS_RCGRASP_CACHE", str(tmp_path / "cache"))
    summary = record_demos(tmp_path / "set", episodes=2, seed=40, endpoint=free_endpoint(), session="mugs", cup="test")
    specs = {load_cup_spec(folder).name: load_cup_spec(folder) for folder in resolve_cups("test")}
    episodes = DemoSet(tmp_path / "set").episodes
    assert summary["episodes"] == 2 and summary["successful"] >= 1
    for episode in episodes:
        spec = specs[episode.start["cup"]]
        assert episode.start["grasp"] == spec.grasp_record()
    shapes = [e.start["cup"] for e in DemoSet(tmp_path / "set").successful()]
    starts = DemoSet(tmp_path / "set").start_states(0)  # the reverse curriculum's starts name their mugs
    assert starts.cups == (tuple(shapes) if len(set(shapes)) > 1 else None)
