"""Seed ranges by purpose are disjoint, and training episodes never leave theirs."""

from __future__ import annotations

import pytest

from ms_rcgrasp.rl.config import EnvConfig
from ms_rcgrasp.rl.policy import PolicyConfig, RecurrentPolicy
from ms_rcgrasp.rl.rollout import RolloutCollector, make_env
from ms_rcgrasp.seeds import DEMO, EVALUATION, POOL, RANGES, TEST, TRAINING, SeedRange, check_disjoint, training_seed


def test_the_shipped_ranges_are_disjoint_and_an_overlap_is_refused():
    check_disjoint(RANGES)
    starts = sorted(r.start for r in RANGES)
    assert len(set(starts)) == len(RANGES)
    with pytest.raises(ValueError, match="overlap"):
        check_disjoint((EVALUATION, SeedRange("mine", EVALUATION.start + 50, 10)))


def test_a_range_refuses_an_index_past_its_end():
    assert TEST.seed(0) == TEST.start and TEST.seed(TEST.size - 1) in TEST
    with pytest.raises(ValueError, match="outside"):
        TEST.seed(TEST.size)


@pytest.mark.parametrize("stream", [0, 1, 7919, 99_999, 2**31])
def test_training_seeds_stay_in_the_training_range(stream):
    for episode in (0, 1, 10**6, 2**40):
        seed = training_seed(stream, episode)
        assert seed in TRAINING
        assert not any(seed in r for r in (DEMO, POOL, EVALUATION, TEST))


def test_a_collector_seeds_every_episode_from_the_training_range():
    seen = []

    class Recording:
        def __init__(self, env):
            self.env = env

        def __getattr__(self, name):
            return getattr(self.env, name)

        def reset(self, seed=None, options=None):
            seen.append(seed)
            return self.env.reset(seed=seed, options=options)

    env = Recording(make_env(EnvConfig(env_id="RCGrasp-FaceGraspDirection-v1", kwargs={"step_limit": 3})))
    try:
        policy = RecurrentPolicy(PolicyConfig(hidden=8, layers=1))
        collector = RolloutCollector(env, {1: policy}, chunk_steps=4, worker_id="w", seed=5)
        collector.collect(7)
    finally:
        env.close()
    assert len(seen) >= 3 and len(set(seen)) == len(seen) and all(s in TRAINING for s in seen)
