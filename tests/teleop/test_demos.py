"""Demo sets: the scripted operator's demonstrations, truncated files in a set, the exports."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from ms_rcgrasp.teleop.demos import DemoSet, export_maniskill


@pytest.fixture
def recorded(recorded_demos):
    return recorded_demos


@pytest.mark.slow
def test_scripted_operator_succeeds_with_human_length_demos(recorded):
    folder, summary = recorded
    assert summary["episodes"] == 3 and summary["successful"] >= 2
    demos = DemoSet(folder)
    lengths = [len(e.steps) for e in demos.successful()]
    assert min(lengths) >= 200, "the paper's demonstrations took 200 steps or more"
    assert all(e.start["operator"] == "scripted" for e in demos.episodes)


@pytest.mark.slow
def test_a_truncated_file_is_skipped_and_the_complete_episodes_still_load(recorded, tmp_path):
    folder, _ = recorded
    for path in sorted(folder.glob("episode_*.mcap")):
        (tmp_path / path.name).write_bytes(path.read_bytes())
    victim = sorted(tmp_path.glob("episode_*.mcap"))[-1]
    data = victim.read_bytes()
    victim.write_bytes(data[: len(data) // 2])
    demos = DemoSet(tmp_path)
    assert len(demos.episodes) == 2 and victim.name in demos.skipped
    assert "truncated" in demos.skipped[victim.name]
    segments = demos.segments(0)
    assert segments.episode_starts.sum() == len(demos.successful())


@pytest.mark.slow
def test_export_writes_maniskill_trajectories_that_replay_to_the_same_outcome(recorded, tmp_path):
    folder, _ = recorded
    h5 = export_maniskill(folder, tmp_path / "ms")
    meta = json.loads(h5.with_suffix(".json").read_text())
    demos = DemoSet(folder)
    assert meta["env_info"]["env_id"] == "RCGrasp-Grasp-v1" and len(meta["episodes"]) == len(demos.episodes)
    with h5py.File(h5) as f:
        for i, episode in enumerate(demos.episodes):
            traj = f[f"traj_{i}"]
            np.testing.assert_allclose(traj["actions"][:], episode.array("action"), atol=1e-6)
            assert bool(traj["success"][-1]) == episode.success
            assert meta["episodes"][i]["episode_seed"] == episode.start["seed"]
