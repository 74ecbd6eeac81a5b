"""The algorithms learn: recurrent PPO with memory, PPO on Task 1, GAIL's discriminator and GAIL
alone, the BC warm start. Small budgets, fixed seeds; each assertion is a margin a broken
update (wrong sign, no state carry, no credit) does not reach."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from ms_rcgrasp.rl.bc import action_error, behaviour_cloning
from ms_rcgrasp.rl.config import BCConfig, EnvConfig, GAILConfig, PPOConfig, RewardMix, TrainConfig
from ms_rcgrasp.rl.gail import GAIL
from ms_rcgrasp.rl.policy import PolicyConfig, RecurrentPolicy
from ms_rcgrasp.rl.trainer import SyncTrainer
from ms_rcgrasp.demos.dataset import DemoSet

from . import memory_env, reach_env


def _train(config: TrainConfig, demos=None) -> list[dict]:
    trainer = SyncTrainer(config, demos=demos)
    try:
        return trainer.run()
    finally:
        trainer.close()


def test_recurrent_ppo_learns_a_task_that_needs_memory():
    config = TrainConfig(env=EnvConfig(env_id=memory_env.ENV_ID),
                         policy=PolicyConfig(obs_dim=2, action_dim=1, hidden=32, layers=1), policy_variant="pose63",
                         ppo=PPOConfig(lr=3e-3, minibatches=2, lr_schedule="constant"),
                         chunk_steps=20, batch_chunks=8, total_env_steps=6000)
    history = _train(config)
    # the cue is only visible 4 steps before the answer: without memory the expected return is 0
    assert history[0]["episode/return"] < 0.3
    assert history[-1]["episode/return"] > 0.8


@pytest.mark.slow
def test_ppo_improves_the_face_grasp_direction_return():
    config = TrainConfig(env=EnvConfig(env_id="RCGrasp-FaceGraspDirection-v1"),
                         ppo=PPOConfig(lr_schedule="constant"), chunk_steps=64, batch_chunks=8,
                         total_env_steps=6144, torch_threads=2)
    history = _train(config)  # the paper's network: 3 LSTM layers of 256
    first, last = history[0]["episode/return"], history[-1]["episode/return"]
    assert last > first + 3.0, (first, last)


def test_gail_discriminator_separates_demos_from_random_actions(recorded_demos):
    folder, _ = recorded_demos
    segments = DemoSet(folder).segments(0)
    gail = GAIL(segments, GAILConfig(hidden=64), seed=0)
    obs, actions = torch.as_tensor(segments.obs), torch.as_tensor(segments.actions)
    random = torch.rand(actions.shape, generator=torch.Generator().manual_seed(0)) * 2 - 1
    none = torch.zeros(len(obs), dtype=torch.bool)
    for _ in range(30):  # 600 discriminator steps
        stats = gail.update(obs, random, none, none)
    assert stats["gail/demo_accuracy"] > 0.8 and stats["gail/policy_accuracy"] > 0.8
    demo_reward, _ = gail.rewards(obs, actions)
    random_reward, _ = gail.rewards(obs, random)
    assert demo_reward.mean() > 1.3 * random_reward.mean()
    assert (demo_reward > random_reward).float().mean() > 0.8  # state by state, the demo's action scores higher


def test_absorbing_states_score_failure_zero_and_success_by_rates(recorded_demos):
    segments = DemoSet(recorded_demos[0]).segments(0)
    gail = GAIL(segments, GAILConfig(hidden=16))
    obs, actions = torch.as_tensor(segments.obs), torch.as_tensor(segments.actions)
    terminated = torch.zeros(len(obs), dtype=torch.bool)
    terminated[::50] = True
    gail.update(obs, actions, terminated, torch.zeros_like(terminated))  # the policy only ever fails
    _, absorbing = gail.rewards(obs, actions)
    assert absorbing[1] == 0.0  # demos never fail: D* = 0 there, -log(1 - 0) = 0
    assert absorbing[0] == GAILConfig().reward_clip  # the policy never succeeds: D* = 1, clipped


def test_the_discriminator_does_not_blow_up_inputs_the_demos_hold_constant(recorded_demos):
    segments = DemoSet(recorded_demos[0]).segments(0)
    gail = GAIL(segments, GAILConfig(hidden=16))
    obs = torch.as_tensor(segments.obs)
    still = int(obs.std(0).argmin())  # an input the demos never move (std 0 here)
    nudged = obs[:1].clone()
    nudged[0, still] += 0.001  # a 1 mm nudge
    scaled = gail.discriminator.obs_norm(torch.cat([obs[:1], nudged]))
    # floored at std 0.01 the nudge is 0.1 sigma; unfloored it would be clipped at 10 sigma
    assert abs(float(scaled[1, still] - scaled[0, still])) == pytest.approx(0.1, abs=1e-3)


def test_gail_alone_moves_the_policy_toward_the_demos():
    demos = reach_env.expert_segments(20)
    config = TrainConfig(env=EnvConfig(env_id=reach_env.ENV_ID),
                         policy=PolicyConfig(obs_dim=4, action_dim=2, hidden=32, layers=1, init_log_std=-1.0), policy_variant="pose63",
                         ppo=PPOConfig(lr=1e-3, minibatches=2, lr_schedule="constant"),
                         gail=GAILConfig(hidden=64, gradient_penalty=0.1, updates_per_batch=50),
                         mix=RewardMix(env=0.0, gail=1.0), chunk_steps=32, batch_chunks=8, total_env_steps=14_000)
    history = _train(config, demos={1: demos})
    errors = [h["policy/demo_action_error"] for h in history]
    assert np.mean(errors[-4:]) < 0.8 * errors[0], (errors[0], errors[-4:])
    assert history[-1]["episode/return"] > history[0]["episode/return"] + 0.2  # the env reward was never seen


def test_bc_warm_start_fits_the_demo_segments(recorded_demos):
    segments = DemoSet(recorded_demos[0]).segments(0)
    torch.manual_seed(0)
    policy = RecurrentPolicy(PolicyConfig(hidden=64))
    stats = behaviour_cloning(policy, segments, BCConfig(steps=200, lr=3e-3))
    assert stats["bc/action_error_after"] < 0.5 * stats["bc/action_error_before"]
    assert action_error(policy, segments) == pytest.approx(stats["bc/action_error_after"])


def test_bc_on_rotation_matrix_inputs_stays_finite_and_a_broken_clone_is_refused(recorded_demos, monkeypatch):
    """The rot6d variant's inputs of the segments' zero padding once made every BC loss NaN."""
    from ms_rcgrasp.rl import task_learner
    from ms_rcgrasp.rl.task_learner import TaskLearner

    demos = DemoSet(recorded_demos[0])
    config = TrainConfig(policy=PolicyConfig(hidden=32, layers=1), policy_variant="pose63+rel+rot6d",
                         bc=BCConfig(steps=5, tasks=(1,)))
    stats = TaskLearner(1, config, demos.segments(0)).warm_start()
    assert np.isfinite(stats["bc/action_error_before"]) and np.isfinite(stats["bc/action_error_after"])

    def poisoned(policy, *args, **kwargs):
        with torch.no_grad():
            policy.mean_head.bias.fill_(float("nan"))
        return {}
    monkeypatch.setattr(task_learner, "behaviour_cloning", poisoned)
    with pytest.raises(RuntimeError, match="non-finite weights"):
        TaskLearner(1, config, demos.segments(0)).warm_start()


def test_bc_warm_starts_only_the_configured_tasks(recorded_demos):
    from ms_rcgrasp.rl.task_learner import TaskLearner

    demos = DemoSet(recorded_demos[0])
    config = TrainConfig(policy=PolicyConfig(hidden=32, layers=1), policy_variant="pose63",
                         bc=BCConfig(steps=5, tasks=(1,)))
    skipped = TaskLearner(2, config, demos.segments(1))
    before = {k: v.clone() for k, v in skipped.policy.state_dict().items()}
    assert skipped.warm_start() == {} and not skipped.warm_started and skipped.version == 0
    assert all(torch.equal(before[k], v) for k, v in skipped.policy.state_dict().items())
    cloned = TaskLearner(1, config, demos.segments(0))
    assert "bc/action_error_after" in cloned.warm_start() and cloned.warm_started and cloned.version == 1
    single = TaskLearner(1, replace(config, bc=BCConfig(steps=5, tasks=(3,)), single_policy=True),
                         demos.whole_episodes())
    assert single.warm_start() and single.warm_started  # a baseline's one policy is always cloned
    with pytest.raises(ValueError, match="bc.tasks must name tasks 1-3"):
        BCConfig(tasks=(4,))
