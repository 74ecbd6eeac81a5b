"""The learner's bookkeeping: which chunks it learns from (task, shapes, policy lag), when it
updates, and the run config's JSON form."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from ms_rcgrasp.rl.config import PPOConfig, TrainConfig
from ms_rcgrasp.rl.learner import Learner
from ms_rcgrasp.rl.policy import PolicyConfig, RecurrentPolicy
from ms_rcgrasp.rl.rollout import RolloutCollector
from ms_rcgrasp.rl.task_learner import TaskLearner

from .chain_env import ChainEnv

SMALL = PolicyConfig(obs_dim=3, action_dim=2, hidden=8, layers=2)


def _setup(max_lag: int = 1, batch_chunks: int = 2):
    config = TrainConfig(policy=SMALL, policy_variant="pose63", ppo=PPOConfig(minibatches=1), chunk_steps=4, batch_chunks=batch_chunks,
                         max_policy_lag=max_lag, total_env_steps=10_000)
    torch.manual_seed(0)
    collector = RolloutCollector(ChainEnv(task_steps=(20, 1, 1)), {t: RecurrentPolicy(SMALL) for t in (1, 2, 3)}, 4, "w")
    return config, Learner(config, (1, 2, 3)), collector


def test_updates_once_a_task_has_a_full_batch_and_the_version_moves():
    config, learner, collector = _setup()
    for chunk in collector.collect(8):  # two task-1 chunks
        assert learner.submit(chunk) is None
    results = learner.step()
    assert list(results) == [1] and learner.task_learners[1].version == 1 and learner.task_learners[2].version == 0
    assert np.isfinite(results[1]["ppo/policy_loss"]) and learner.env_steps == 8


def test_stale_future_foreign_and_misshapen_chunks_are_dropped_with_reasons():
    config, learner, collector = _setup(max_lag=1)
    chunk = collector.collect(4)[0]
    learner.task_learners[1].version = 3
    assert learner.submit(chunk).startswith("stale: policy lag 3 > max_policy_lag 1")
    chunk.policy_version = 5
    assert "newer than the learner" in learner.submit(chunk)
    chunk.policy_version, chunk.task = 3, 9
    assert "task 9 is not trained" in learner.submit(chunk)
    chunk.task = 1
    chunk.arrays["obs"] = chunk.arrays["obs"][:, :2]
    assert "array 'obs' has shape (4, 2)" in learner.submit(chunk)
    assert sum(learner.dropped.values()) == 4 and not learner.queues[1]


def test_queued_chunks_that_an_update_makes_stale_are_dropped():
    config, learner, collector = _setup(max_lag=0, batch_chunks=1)
    first, second = collector.collect(8)
    learner.submit(first), learner.submit(second)
    learner.step()  # learns from `first`; `second` was acted by version 0, now lag 1 > 0
    assert learner.queues[1] == [] and learner.task_learners[1].version == 1


def test_summary_counts_episodes_and_successes_over_the_run_and_rates_over_the_last_100():
    config, learner, _ = _setup()
    learner.record_episodes([{"return": 1.0, "success": i < 30} for i in range(150)] + [{"no": "return"}])
    summary = learner.summary()
    assert (summary["episodes"], summary["successes"]) == (150, 30)
    assert summary["episode/success_rate"] == 0.0  # the 30 successes are older than the last 100


def test_the_episode_window_and_counts_round_trip():
    a = Learner(TrainConfig(policy=SMALL, policy_variant="pose63"), (1,))
    a.record_episodes([{"return": float(i), "length": 10, "success": i % 3 == 0} for i in range(120)])
    b = Learner(TrainConfig(policy=SMALL, policy_variant="pose63"), (1,))
    b.load_episode_state(a.episode_state())
    assert b.summary()["episodes"] == 120 and b.summary()["successes"] == 40
    assert b.summary()["episode/success_rate"] == a.summary()["episode/success_rate"]
    assert len(b.episodes) == 100  # the window's length stays the learner's


def test_task_learner_state_round_trips():
    config = TrainConfig(policy=SMALL, policy_variant="pose63", ppo=PPOConfig(minibatches=1), chunk_steps=4, batch_chunks=2)
    a, b = TaskLearner(1, config), TaskLearner(1, config)
    _, learner, collector = _setup()
    a.update(collector.collect(8)[:2])
    b.load_state_dict(a.state_dict())
    assert (b.version, b.env_steps, b.updates) == (1, 8, 1)
    for name, value in a.policy.state_dict().items():
        torch.testing.assert_close(b.policy.state_dict()[name], value)


def test_config_round_trips_through_json_and_rejects_typos():
    config = TrainConfig(policy=SMALL, policy_variant="pose63", chunk_steps=8)
    assert TrainConfig.from_json(config.to_json()) == config
    data = json.loads(config.to_json())
    data["ppo"]["learning_rate"] = 1e-3
    with pytest.raises(ValueError, match="learning_rate"):
        TrainConfig.from_dict(data)
    with pytest.raises(ValueError, match="minibatches"):
        TrainConfig(batch_chunks=2)
    with pytest.raises(ValueError, match="not JSON"):
        TrainConfig.from_json("{")


def test_gail_without_demos_is_a_config_error():
    with pytest.raises(ValueError, match="need demo segments"):
        TaskLearner(1, TrainConfig.from_dict({"mix": {"gail": 1.0}}))


def _warm_started(**bc) -> tuple[TaskLearner, RolloutCollector]:
    from ms_rcgrasp.rl.config import BCConfig
    from ms_rcgrasp.demos.dataset import TaskSegments

    rng = np.random.default_rng(0)
    demos = TaskSegments(0, rng.normal(size=(40, 3)).astype(np.float32), rng.uniform(-1, 1, (40, 2)).astype(np.float32),
                         np.arange(40) % 20 == 0, [20, 20])
    # no KL target: the collector's chunks were acted by another policy, and a KL stop before the first
    # step would leave the actor where it is for reasons these tests are not about
    config = TrainConfig(policy=SMALL, policy_variant="pose63", ppo=PPOConfig(minibatches=1, critic_warmup_updates=2, target_kl=None), chunk_steps=4,
                         batch_chunks=2, bc=BCConfig(steps=5, sequence_steps=8, batch_sequences=2, **bc))
    learner = TaskLearner(1, config, demos)
    learner.warm_start()
    _, _, collector = _setup()
    return learner, collector


def test_a_tasks_own_bc_steps_replace_the_common_count():
    """`bc.steps_per_task` sets one task's warm start (0: none for it) and leaves the others'."""
    from ms_rcgrasp.rl.config import BCConfig

    skipped, _ = _warm_started(steps_per_task={"1": 0})
    assert not skipped.warm_started and skipped.version == 0
    other, _ = _warm_started(steps_per_task={"2": 0})
    assert other.warm_started and other.version == 1
    assert BCConfig(steps=1000, steps_per_task={"3": 300}).steps_for(3) == 300
    assert BCConfig(steps=1000, steps_per_task={"3": 300}).steps_for(1) == 1000
    for bad in ({"4": 10}, {"3": -1}, {"3": 2.5}):
        with pytest.raises(ValueError, match="steps_per_task"):
            BCConfig(steps=10, steps_per_task=bad)


def test_after_bc_the_critic_warms_up_alone_then_ppo_moves_the_actor():
    learner, collector = _warm_started()
    actor = lambda: {n: p.detach().clone() for n, p in learner.policy.named_parameters() if not n.startswith("value_head")}  # noqa: E731
    head = lambda: learner.policy.value_head.weight.detach().clone()  # noqa: E731
    for update in range(3):
        before, head_before = actor(), head()
        stats = learner.update(collector.collect(8)[:2])
        moved = any(not torch.equal(before[n], p) for n, p in actor().items())
        assert not torch.equal(head_before, head())
        assert moved == (update >= 2), (update, stats)
        assert ("ppo/critic_warmup" in stats) == (update < 2)


def test_the_demo_term_joins_ppo_after_the_warm_up_and_decays():
    learner, collector = _warm_started(demo_loss_weight=1.0, demo_loss_decay=0.5)
    weights = [learner.update(collector.collect(8)[:2]).get("ppo/demo_weight") for _ in range(4)]
    assert weights == [None, None, 1.0, 0.5]


def test_an_ended_demo_term_stays_off_through_a_checkpoint():
    learner, collector = _warm_started(demo_loss_weight=1.0, demo_loss_decay=0.5)
    weights = [learner.update(collector.collect(8)[:2]).get("ppo/demo_weight") for _ in range(3)]
    learner.end_demo_term()
    resumed, _ = _warm_started(demo_loss_weight=1.0, demo_loss_decay=0.5)
    resumed.load_state_dict(learner.state_dict())
    after = [t.update(collector.collect(8)[:2]).get("ppo/demo_weight") for t in (learner, resumed)]
    assert weights == [None, None, 1.0] and after == [None, None]


def test_bounding_exploration_moves_only_the_stds_outside_the_bounds():
    learner, _ = _warm_started()
    with torch.no_grad():
        learner.policy.log_std.copy_(torch.log(torch.tensor([0.05, 0.6])))
    mean_std = learner.bound_exploration(0.3)
    assert learner.policy.log_std.exp().tolist() == pytest.approx([0.3, 0.6]) and mean_std == pytest.approx(0.45)
    resumed, _ = _warm_started()
    resumed.load_state_dict(learner.state_dict())  # the std is a weight: a checkpoint keeps it
    assert resumed.policy.log_std.exp().tolist() == pytest.approx([0.3, 0.6])
    resumed.bound_exploration([0.0, 0.8])  # one floor per action, 0: that std stays
    assert resumed.policy.log_std.exp().tolist() == pytest.approx([0.3, 0.8])
    assert resumed.bound_exploration(max_std=0.5) == pytest.approx(0.4)  # a ceiling lowers only those above it
    assert resumed.policy.log_std.exp().tolist() == pytest.approx([0.3, 0.5])


def test_an_update_stops_its_epochs_once_the_policy_strays_past_the_kl_target():
    _, _, collector = _setup()
    chunks = collector.collect(8)[:2]
    results = {}
    for target in (None, 1e-7):
        config = TrainConfig(policy=SMALL, policy_variant="pose63", ppo=PPOConfig(minibatches=1, epochs=4, target_kl=target), chunk_steps=4,
                             batch_chunks=2)
        learner = TaskLearner(1, config)
        learner.policy.load_arrays(collector.policies[1].arrays())  # the policy that acted: KL 0 at the start
        results[target] = learner.update(chunks)
    assert results[None]["ppo/minibatch_steps"] == 4 and results[None]["ppo/kl_stopped"] == 0.0
    assert results[1e-7]["ppo/minibatch_steps"] == 1 and results[1e-7]["ppo/kl_stopped"] == 1.0  # epoch 1 only


def test_the_observation_normaliser_bc_fitted_stays_fixed_while_ppo_fine_tunes():
    learner, collector = _warm_started()
    fitted = learner.policy.obs_norm.mean.clone()
    for _ in range(3):
        learner.update(collector.collect(8)[:2])
    torch.testing.assert_close(learner.policy.obs_norm.mean, fitted)
    plain = TaskLearner(1, TrainConfig(policy=SMALL, policy_variant="pose63", ppo=PPOConfig(minibatches=1), chunk_steps=4, batch_chunks=2))
    before = plain.policy.obs_norm.mean.clone()
    plain.update(collector.collect(8)[:2])
    assert not torch.equal(plain.policy.obs_norm.mean, before)  # without BC it follows the rollouts


def test_a_changed_reward_mix_restarts_the_critic_on_new_return_statistics():
    learner, collector = _warm_started()
    for _ in range(3):
        learner.update(collector.collect(8)[:2])
    norm = learner.policy.value_norm
    assert float(norm.count) > 1
    learner.set_mix(env=learner.mix.env)  # the same mix: nothing restarts
    assert float(norm.count) > 1
    learner.set_mix(env=0.5, gail=0.0)
    assert float(norm.count) < 1 and float(norm.mean) == 0.0
    stats = [learner.update(collector.collect(8)[:2]) for _ in range(3)]
    assert ["ppo/critic_warmup" in s for s in stats] == [True, True, False]
    assert float(norm.count) == pytest.approx(3 * 2 * 4, abs=1e-3)  # only the 3 batches of 2 chunks x 4 steps since


def test_a_new_task_learners_first_mix_does_not_count_as_a_change():
    learner, _ = _warm_started()
    learner.set_mix(env=0.0, gail=1.0)
    assert learner.critic_only_until == 2  # the warm start's warm-up, not a restart


def test_the_gail_absorbing_state_is_worth_its_real_horizon_unless_capped():
    assert TrainConfig(ppo=PPOConfig(gamma=0.99)).absorbing_horizon == pytest.approx(100.0)
    assert TrainConfig(ppo=PPOConfig(gamma=0.9)).absorbing_horizon == pytest.approx(10.0)
    assert TrainConfig.from_dict({"gail": {"absorbing_steps": 20.0}}).absorbing_horizon == 20.0
