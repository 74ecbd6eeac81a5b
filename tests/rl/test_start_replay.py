"""Failed starts replayed: kept on failure, dropped on success, replayed at the stored state, out of the window."""

from __future__ import annotations

import numpy as np
import pytest

from ms_rcgrasp.rl.config import EnvConfig, StartReplayConfig, TrainConfig
from ms_rcgrasp.rl.learner import Learner
from ms_rcgrasp.rl.policy import PolicyConfig, RecurrentPolicy
from ms_rcgrasp.rl.rollout import RolloutCollector, make_env
from ms_rcgrasp.rl.start_replay import FailedStartReplay, replay_for, start_state


def _start(i: float, shape: str | None = None) -> tuple[np.ndarray, np.ndarray, str | None]:
    return np.full(8, i, np.float32), np.array([i, 0, 0, 1, 0, 0, 0], np.float32), shape


def test_failures_are_kept_successes_are_not_and_the_oldest_go_first():
    replay = FailedStartReplay(StartReplayConfig(tasks=(1,), capacity=2), seed=0)
    replay.record(_start(1), success=True)
    assert len(replay) == 0
    for i in (2, 3, 4):
        replay.record(_start(i), success=False)
    assert [float(q[0]) for q, _, _ in replay.starts] == [3.0, 4.0]


def test_a_replay_takes_its_start_out_until_it_fails_again():
    replay = FailedStartReplay(StartReplayConfig(tasks=(1,), share=0.999), seed=0)
    assert replay.sample() is None  # nothing failed yet
    replay.record(_start(5), success=False)
    options = replay.sample()
    assert options["initial_states"]["qpos"].shape == (1, 8) and options["initial_states"]["qpos"][0, 0] == 5
    assert options["initial_states"]["cup_pose"][0, 0] == 5 and len(replay) == 0
    assert "cups" not in options["initial_states"], "one cup: nothing to rebuild"
    replay.record(_start(6, "mug-a49c0ad7"), success=False)
    assert replay.sample()["initial_states"]["cups"] == ["mug-a49c0ad7"], "over a set, a start names its shape"


def test_the_share_of_replayed_resets():
    replay = FailedStartReplay(StartReplayConfig(tasks=(1,), share=0.25), seed=1)
    replayed = 0
    for _ in range(2000):
        replay.record(_start(0), success=False)
        replayed += replay.sample() is not None
        replay.starts.clear()
    assert 0.2 < replayed / 2000 < 0.3


@pytest.mark.parametrize("bad", [dict(share=0.0), dict(share=1.0), dict(capacity=0), dict(tasks=(4,))])
def test_a_wrong_replay_config_is_an_error(bad):
    with pytest.raises(ValueError, match="start_replay"):
        StartReplayConfig(**{"tasks": (1,), **bad})


def test_a_failed_real_episode_is_replayed_from_its_own_arm_and_cup():
    config = TrainConfig(policy=PolicyConfig(hidden=16, layers=1), policy_variant="pose63",
                         start_replay=StartReplayConfig(tasks=(1,), share=0.999))
    env = make_env(EnvConfig(env_id="RCGrasp-FaceGraspDirection-v1", kwargs={"step_limit": 3}))
    try:
        replay = replay_for(config, env, seed=0)
        collector = RolloutCollector(env, {1: RecurrentPolicy(config.policy)}, 8, "w", seed=3, start_replay=replay)
        first_arm, first_cup = start_state(env)
        collector.collect(3)  # a 3-step timeout: a failure, so the next reset replays its start
        arm, cup = start_state(env)
        np.testing.assert_allclose(arm, first_arm, atol=1e-5)
        np.testing.assert_allclose(cup, first_cup, atol=1e-5)
        chunks = collector.collect(5)  # the replayed episode ends at step 6
        stats = [e for c in chunks for e in c.episode_stats]
        assert [e.get("replayed", False) for e in stats] == [False, True]
    finally:
        env.close()


def test_only_one_task_envs_named_in_the_config_replay():
    config = TrainConfig(policy_variant="pose63", start_replay=StartReplayConfig(tasks=(2,)))
    env = make_env(EnvConfig(env_id="RCGrasp-FaceGraspDirection-v1"))
    chained = make_env(EnvConfig(env_id="RCGrasp-Grasp-v1"))
    try:
        assert replay_for(config, env, seed=0) is None
        assert replay_for(config, chained, seed=0) is None
        assert replay_for(TrainConfig(policy_variant="pose63", start_replay=StartReplayConfig(tasks=(1,))), env, 0) is not None
    finally:
        env.close()
        chained.close()


def test_the_learner_keeps_replayed_episodes_out_of_the_stage_window():
    learner = Learner(TrainConfig(policy=PolicyConfig(hidden=16, layers=1), policy_variant="pose63"), (1,))
    learner.record_episodes([{"return": 0.0, "length": 150, "success": False, "replayed": True},
                             {"return": 1.0, "length": 50, "success": True}])
    summary = learner.summary()
    assert summary["episodes"] == 1 and summary["episode/success_rate"] == 1.0
    assert summary["replay/success_rate"] == 0.0
    restored = Learner(TrainConfig(policy=PolicyConfig(hidden=16, layers=1), policy_variant="pose63"), (1,))
    restored.load_episode_state(learner.episode_state())
    assert len(restored.replay_episodes) == 1
    learner.record_episodes([{"return": 0.0, "length": 3, "success": False, "replayed": "yes"}])
    assert learner.rejected_episodes["replayed"] == 1
