"""The teleop client over real Zenoh on loopback: one episode to MCAP, bad input, the split."""

from __future__ import annotations

import base64
import json
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from ms_rcgrasp.agents.rcgrasp_arm import ARM_VELOCITY_LIMITS, RCGraspArm
from ms_rcgrasp.demos.dataset import DemoSet
from ms_rcgrasp.demos.episodes import TOPICS, read_episode

from .conftest import TestOperator


def test_a_test_publisher_drives_one_episode_into_an_mcap_file(teleop):
    client, endpoint = teleop(episodes=1)
    with TestOperator("test", endpoint) as operator:
        finished = client.run()
    assert len(finished) == 1 and finished[0]["success"], finished
    episode = read_episode(finished[0]["path"])
    assert len(episode.steps) == finished[0]["steps"] == episode.end["length"]
    labels = episode.array("task_index")
    assert labels[0] == 0 and labels[-1] == 2 and np.all(np.diff(labels) >= 0), "labels run 0 -> 1 -> 2"
    completion = episode.end["task_completion_step"]
    assert int((labels == 0).sum()) == completion[0] and int((labels <= 1).sum()) == completion[1]
    with open(finished[0]["path"], "rb") as f:
        summary = make_reader(f).get_summary()
    assert {c.topic for c in summary.channels.values()} == set(TOPICS)
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    every = client.config.pointcloud_every
    captures = len(range(0, len(episode.steps), every))
    assert counts.pop("/rcgrasp/pointcloud") == counts.pop("/rcgrasp/cup_estimate") == captures
    assert all(n == len(episode.steps) for n in counts.values())
    # each capture's pose estimate is recorded; the confident ones agree with the simulator's cup
    assert sorted(episode.estimates) == sorted(episode.pointclouds)
    first = episode.estimates[0]
    assert first["ok"], first
    position = [first["pose"]["position"][k] for k in "xyz"]
    assert np.linalg.norm(np.subtract(position, episode.steps[0]["pose_state"][56:59])) < 0.01
    # ... and went to the operator with the state, the downsampled cloud with each new one
    clouds = [m for m in operator.perception if "cloud" in m]
    assert clouds and all(m["ok"] == (m["position"] is not None) for m in operator.perception)
    seen = np.frombuffer(base64.b64decode(clouds[0]["cloud"]), "<f4").reshape(-1, 3)
    assert 0 < len(seen) <= client.config.state_cloud_max_points
    cloud = episode.pointclouds[0]
    cup = np.asarray(episode.steps[0]["pose_state"][56:59])  # the cup, in the robot base frame
    base = np.array([-0.615, 0.0, 0.0])
    near_cup = np.linalg.norm(cloud[:, :2] - (cup + base)[:2], axis=1) < 0.06
    assert cloud.shape[1] == 3 and near_cup.sum() > 20, "the cup shows in the recorded cloud"
    # each step pairs its action with the state it was computed from: the client's IK from the
    # recorded state toward the recorded target gives the recorded action (format 2)
    assert episode.start["format"] == 2 and not episode.realigned
    assert _teleop_ik_agreement(episode) > 0.9
    # the per-task split of the set matches the labels
    demos = DemoSet(client.config.out)
    for k in range(3):
        segment = demos.segments(k)
        assert len(segment.obs) == int((labels == k).sum()) and segment.episode_starts.sum() == 1
        assert segment.obs.shape[1] == 63 and segment.actions.shape[1] == 7


def test_bad_inputs_are_rejected_and_the_client_keeps_serving(teleop):
    client, endpoint = teleop(episodes=1)
    good = dict(v=1, seq=1, stamp=0.0, position=[0.4, 0.0, 0.2], orientation=[1, 0, 0, 0], gripper=0.0)
    bad = [
        b"{broken",
        json.dumps({k: v for k, v in good.items() if k != "position"}).encode(),
        json.dumps({**good, "gripper": "open"}).encode(),
        b'{"v": 1, "seq": 1, "stamp": 0, "position": [NaN, 0, 0], "orientation": [1, 0, 0, 0], "gripper": 0}',
        json.dumps({**good, "orientation": [3, 0, 0, 0]}).encode(),
        json.dumps({**good, "position": [9.0, 0.0, 0.2]}).encode(),  # clamped
        json.dumps({**good, "position": [0.05, 0.44, 0.74]}).encode(),  # a jump from the clamped one: rejected
    ]
    velocities = []
    with TestOperator("test", endpoint) as operator:
        operator.injections.extend(bad)
        original = client.env.step

        def step(action):
            out = original(action)
            velocities.append(client.raw.agent.robot.get_qvel()[0, :6].numpy().copy())
            return out

        client.env.step = step
        finished = client.run()
    assert len(finished) == 1 and finished[0]["success"], "the client kept serving and the episode succeeded"
    counts = client.rejections.counts
    assert counts.get("outside_workspace", 0) == 1
    assert sum(counts.values()) >= len(bad), counts
    limit = ARM_VELOCITY_LIMITS * RCGraspArm.velocity_action_fraction
    ratio = np.abs(np.array(velocities)) / limit
    assert np.all(ratio <= 1.05), "never faster than the velocity limits"
    # the operator was told: the states carry the latest refusal (here the last one sent, the jump)
    # with its distance and what to do
    far = [r for r in operator.refusals if r["distance"] is not None]
    assert far and far[0]["distance"] > 0.25 and "bring the target back" in far[0]["advice"]
    assert far[0]["episode"] == 0 and far[0]["stamp"] > 0
    # ... and what the session is recording: the file, its clock, and the operator's own stamps echoed
    running = [r for r in operator.recordings if r["file"] is not None]
    assert running and {r["file"] for r in running} == {Path(finished[0]["path"]).name}
    assert all(r["recorded"] == 0 for r in running) and running[-1]["elapsed_s"] > running[0]["elapsed_s"]
    stamps = [r["target_stamp"] for r in running if r["target_stamp"] is not None]
    assert stamps and 0 < time.time() - max(stamps) < 600  # (the injected targets carry stamp 0)
    # ... and the cup and the box the page draws: the one the clamped target above was clamped onto
    last = operator.last_state
    assert last.cup == "default" and last.workspace["max_jump"] == 0.25
    assert np.allclose(last.workspace["high"], client.filter.limits.workspace_high)


def test_a_lockstep_client_waits_longer_for_an_operator_it_has_not_heard_yet(teleop):
    """A spawned operator imports ManiSkill before its first answer: longer than `operator_timeout`."""
    import threading

    client, endpoint = teleop(episodes=1, operator_timeout=1.0, first_answer_timeout=60.0)
    late = threading.Thread(target=lambda: (time.sleep(2.5), _drive_one_episode(endpoint)), daemon=True)
    late.start()
    finished = client.run()
    late.join(timeout=30)
    assert len(finished) == 1 and finished[0]["success"], finished


def test_a_lockstep_client_sends_a_lost_state_again_while_the_operator_repeats_its_last_answer(teleop):
    """The operator page answers at a fixed rate with the newest step it saw: if a state is lost
    on the way, its targets keep acknowledging the step before, and only a state sent again
    brings the episode on (before the operator's timeout would discard it)."""
    client, endpoint = teleop(episodes=1, operator_timeout=3.0)
    with TestOperator("test", endpoint, resend_every=0.02, lose_step=5) as operator:
        finished = client.run()
    assert operator.lost == 1
    assert len(finished) == 1 and finished[0]["success"], finished


def _drive_one_episode(endpoint: str) -> None:
    with TestOperator("test", endpoint) as operator:
        operator.thread.join(timeout=60)


def _teleop_ik_agreement(episode) -> float:
    """Share of steps whose action the teleop client's IK reproduces from the step's own state and
    target (targets the client's filter held back are the rest)."""
    import torch

    from ms_rcgrasp.ik import IKConfig
    from ms_rcgrasp.objects.cup import load_cup_spec
    from ms_rcgrasp.rl.helpers.ik_hint import IKHint, ik_action, jacobian, pose_error

    as_tensor = lambda name: torch.as_tensor(episode.array(name), dtype=torch.float32)  # noqa: E731
    obs, actions = as_tensor("pose_state"), as_tensor("action")
    constants = IKHint(load_cup_spec(), "grasp")  # the arm's joint axes and action scale
    error = pose_error(obs[:, 49:56], as_tensor("target_position"), as_tensor("target_orientation"))
    ik = ik_action(jacobian(obs, constants.axes), error, IKConfig(), constants.action_scale)
    return float(((ik - actions[:, :6]).abs().amax(-1) < 1e-3).float().mean())
