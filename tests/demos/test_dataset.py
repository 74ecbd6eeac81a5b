"""Demo sets: the scripted operator's demonstrations, truncated files in a set, the exports."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from ms_rcgrasp.objects.cup import load_cup_spec
from ms_rcgrasp.demos.dataset import DemoSet, TaskSegments, in_target_frame
from ms_rcgrasp.demos.export import export_maniskill
from ms_rcgrasp.demos.episodes import EpisodeRecorder


@pytest.fixture
def recorded(recorded_demos):
    return recorded_demos


@pytest.mark.slow
def test_scripted_operator_succeeds_with_human_length_demos(recorded):
    folder, summary = recorded
    assert summary["episodes"] == 3 and summary["successful"] >= 2
    demos = DemoSet(folder)
    lengths = [len(e.steps) for e in demos.successful()]
    assert np.mean(lengths) >= 200, "the paper's demonstrations took 200 steps or more"
    assert all(e.start["operator"] == "scripted" for e in demos.episodes)


@pytest.mark.slow
def test_demos_carry_their_grasp_and_a_set_for_another_grasp_is_refused(recorded):
    demos = DemoSet(recorded[0])
    grasp = load_cup_spec().grasp_record()
    demos.require_grasp(grasp)
    horizontal = {**grasp, "approach_direction": [-1.0, 0.0, 0.0]}
    with pytest.raises(ValueError, match="3 of 3 episodes were recorded for another grasp"):
        demos.require_grasp(horizontal)


def _record(path, **start) -> None:
    """A one-step recording whose start metadata is `start` (the grasp, the cup's name)."""
    recorder = EpisodeRecorder(path, 0.05, {"seed": 0, "env": "RCGrasp-Grasp-v1", **start})
    recorder.write_step(dict(step=0, task_index=0, pose_state=[0.0] * 63, action=[0.0] * 7, reward=0.0, reward_terms={},
                             target_position=[0.4, 0, 0.2], target_orientation=[1, 0, 0, 0], gripper_command=0.0,
                             success=False, fail=False),
                        qpos=[0.0] * 8, qvel=[0.0] * 8, joint_names=[f"j{k}" for k in range(8)],
                        tcp_pose=([0.3, 0, 0.2], [1, 0, 0, 0]), cup_pose=([0.5, 0, 0], [1, 0, 0, 0]))
    recorder.close(success=True, status="success")


def test_each_episode_is_checked_against_its_own_cups_grasp(tmp_path):
    """A set recorded over several mugs trains on their cups: each episode must carry its own
    mug's grasp, and a set for another cup than the training env's is refused by name."""
    from ms_rcgrasp.objects.catalog import resolve_cups
    from ms_rcgrasp.objects.mug_family import family

    mug = family("test")[0].name
    mug_spec = load_cup_spec(resolve_cups(mug)[0])
    _record(tmp_path / "episode_0000.mcap", grasp=mug_spec.grasp_record(), cup=mug)
    DemoSet(tmp_path).require_grasp(cup=mug)
    with pytest.raises(ValueError, match=f"outside cup='default' .*on '{mug}'"):
        DemoSet(tmp_path).require_grasp()
    _record(tmp_path / "episode_0001.mcap", grasp=load_cup_spec().grasp_record(), cup=mug)  # the wrong mug's grasp
    with pytest.raises(ValueError, match="1 of 2 episodes were recorded for another grasp"):
        DemoSet(tmp_path).require_grasp(cup=mug)


def test_a_recording_without_its_grasp_is_refused(tmp_path):
    """Sets recorded before recordings stored the grasp were made for the old horizontal grasp."""
    _record(tmp_path / "episode_0000.mcap")
    with pytest.raises(ValueError, match="before recordings stored it"):
        DemoSet(tmp_path).require_grasp(load_cup_spec().grasp_record())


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


def test_start_states_are_the_recorded_joint_positions_of_each_tasks_frames(recorded):
    """The reverse curriculum's starts: one segment per successful episode, qpos as recorded, the
    cup where the pose state put it (moved from the robot base frame to the world)."""
    demos = DemoSet(recorded[0])
    starts = demos.start_states(0)
    segments = demos.segments(0)
    assert len(starts.qpos) == len(demos.successful()) and sum(starts.lengths) == len(segments.obs)
    episode = demos.successful()[0]
    first = np.flatnonzero(episode.array("task_index") == 0)[0]
    np.testing.assert_allclose(starts.qpos[0][0], episode.steps[first]["qpos"], atol=1e-6)
    np.testing.assert_allclose(starts.cup_pose[0][0, 3:], segments.obs[0, 59:63], atol=1e-6)
    np.testing.assert_allclose(starts.cup_pose[0][0, :3] - segments.obs[0, 56:59], [-0.615, 0.0, 0.0], atol=1e-6)


def test_sped_up_segments_keep_every_kth_frame_and_move_as_far_per_step():
    """Two episodes, the first in two segments (its label returned): blocks never cross a segment."""
    obs = np.arange(9, dtype=np.float32)[:, None].repeat(63, 1)
    actions = np.full((9, 7), 0.3, dtype=np.float32)
    starts = np.array([1, 0, 0, 1, 0, 1, 0, 0, 0], dtype=bool)
    segments = TaskSegments(1, obs, actions, starts, lengths=[5, 4])
    fast = segments.sped_up(2)
    assert fast.obs[:, 0].tolist() == [0, 2, 3, 5, 7]
    assert fast.episode_starts.tolist() == [True, False, True, True, False]
    assert fast.lengths == [3, 2] and sum(fast.lengths) == len(fast.obs)
    assert np.allclose(fast.actions[:, 0], [0.6, 0.3, 0.6, 0.6, 0.6])  # a segment's odd last frame stands alone
    assert np.allclose(TaskSegments(1, obs, actions * 3, starts, [5, 4]).sped_up(2).actions.max(), 1.0)  # clipped
    assert segments.sped_up(1) is segments
    with pytest.raises(ValueError, match="whole factor"):
        segments.sped_up(0)


@pytest.mark.slow
def test_demo_states_with_the_grasp_frame_compose_each_episodes_recorded_grasp(recorded):
    """The same composition as the envs' `target_frame="grasp"`, checked against ManiSkill's own
    pose product; the arm's and the hand's columns stay as recorded."""
    import torch
    from mani_skill.utils.structs.pose import Pose

    from ms_rcgrasp.objects.cup import grasp_pose_world
    from ms_rcgrasp.tasks.pose_state import frame_slice

    demos = DemoSet(recorded[0])
    plain, grasp = demos.segments(1), demos.segments(1, target_frame="grasp")
    np.testing.assert_array_equal(grasp.obs[:, :56], plain.obs[:, :56])
    target = frame_slice("target")
    cup = torch.as_tensor(plain.obs[:, target])
    expected = grasp_pose_world(Pose.create_from_pq(cup[:, :3], cup[:, 3:]), load_cup_spec())
    np.testing.assert_allclose(grasp.obs[:, target][:, :3], expected.p.numpy(), atol=1e-5)
    np.testing.assert_allclose(np.abs((grasp.obs[:, target][:, 3:] * expected.q.numpy()).sum(1)), 1.0, atol=1e-5)
    assert demos.whole_episodes("grasp").obs.shape == demos.whole_episodes().obs.shape
    with pytest.raises(ValueError, match="target_frame must be one of"):
        in_target_frame(plain.obs, demos.episodes[0], "handle")
