"""MCAP recordings: schema-checked frames, round trips, truncated and foreign files."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader

from ms_rcgrasp.demos.episodes import (
    TOPICS,
    EpisodeRecorder,
    RecordingError,
    TruncatedRecordingError,
    read_episode,
)


def _frame(step: int, task: int = 0) -> dict:
    return dict(step=step, task_index=task, pose_state=[0.01 * step] * 63, action=[0.1] * 7, reward=0.5,
                reward_terms={"task1/step": 0.0}, target_position=[0.4, 0, 0.2], target_orientation=[1, 0, 0, 0],
                gripper_command=0.0, success=False, fail=False)


def _record(path, steps: int, close: bool = True, chunk_size: int = 64 * 1024) -> EpisodeRecorder:
    rec = EpisodeRecorder(path, 0.05, {"seed": 3, "env": "RCGrasp-Grasp-v1", "operator": "test"}, chunk_size=chunk_size)
    for i in range(steps):
        rec.write_step(_frame(i, task=min(i // 10, 2)), qpos=[0.0] * 8, qvel=[0.0] * 8, joint_names=[f"j{k}" for k in range(8)],
                       tcp_pose=([0.3, 0, 0.2], [1, 0, 0, 0]), cup_pose=([0.5, 0, 0], [1, 0, 0, 0]))
        if i % 10 == 0:
            rec.write_pointcloud(i, np.full((5, 3), 0.1 * i))
    if close:
        rec.close(success=True, status="success")
    return rec


def test_round_trip_with_foxglove_schemas(tmp_path):
    _record(tmp_path / "e.mcap", 25)
    episode = read_episode(tmp_path / "e.mcap")
    assert len(episode.steps) == 25 and episode.success and episode.start["seed"] == 3
    np.testing.assert_allclose(episode.array("pose_state")[3], [0.03] * 63)
    assert list(episode.array("task_index")) == [0] * 10 + [1] * 10 + [2] * 5
    assert sorted(episode.pointclouds) == [0, 10, 20]
    np.testing.assert_allclose(episode.pointclouds[20], np.full((5, 3), 2.0), rtol=1e-6)
    with open(tmp_path / "e.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert schemas == TOPICS
    assert schemas["/rcgrasp/tcp"] == "foxglove.PoseInFrame"
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert all(n == 25 for topic, n in counts.items() if topic != "/rcgrasp/pointcloud")


def test_frames_are_validated_against_the_schema(tmp_path):
    rec = EpisodeRecorder(tmp_path / "e.mcap", 0.05, {"seed": 0})
    bad = _frame(0)
    del bad["action"]
    with pytest.raises(RecordingError, match="missing"):
        rec.write_step(bad, qpos=[], qvel=[], joint_names=[], tcp_pose=([0] * 3, [1, 0, 0, 0]), cup_pose=([0] * 3, [1, 0, 0, 0]))
    nan = _frame(0)
    nan["pose_state"] = [float("nan")] * 63
    with pytest.raises(RecordingError, match="pose_state"):
        rec.write_step(nan, qpos=[], qvel=[], joint_names=[], tcp_pose=([0] * 3, [1, 0, 0, 0]), cup_pose=([0] * 3, [1, 0, 0, 0]))
    rec.discard()
    assert not (tmp_path / "e.mcap").exists()


def test_truncated_file_names_itself_and_reads_up_to_its_last_complete_chunk(tmp_path):
    path = tmp_path / "t.mcap"
    _record(path, 200, chunk_size=4096)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])  # what a killed client leaves behind
    with pytest.raises(TruncatedRecordingError, match="truncated recording"):
        read_episode(path)
    partial = read_episode(path, allow_truncated=True)
    assert partial.truncated and 0 < len(partial.steps) < 200
    assert [s["step"] for s in partial.steps] == list(range(len(partial.steps)))


def test_unfinished_file_is_truncated(tmp_path):
    rec = _record(tmp_path / "u.mcap", 5, close=False)
    rec._file.flush()
    with pytest.raises(TruncatedRecordingError):
        read_episode(tmp_path / "u.mcap")


def test_foreign_files_are_named(tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"PK\x03\x04 not an mcap")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_episode(tmp_path / "x.mcap")


def test_a_recording_says_its_format_and_a_format_1_file_is_re_paired(tmp_path, monkeypatch):
    """Format 1 stored each action with the state after it; read, each action gets the state before."""
    from ms_rcgrasp.demos import episodes as recording

    _record(tmp_path / "new.mcap", 5)
    new = read_episode(tmp_path / "new.mcap")
    assert new.start["format"] == recording.RECORDING_FORMAT == 2 and not new.realigned
    monkeypatch.setattr(recording, "RECORDING_FORMAT", 1)
    _record(tmp_path / "old.mcap", 5)
    old = read_episode(tmp_path / "old.mcap")
    assert old.realigned and len(old.steps) == 4
    assert [s["step"] for s in old.steps] == [1, 2, 3, 4]
    np.testing.assert_allclose(old.array("pose_state")[:, 0], [0.0, 0.01, 0.02, 0.03])  # step k's state: k - 1's
