"""The reverse curriculum: frontiers step back on success, starts concentrate there, states travel intact."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ms_rcgrasp.demos.starts import DemoStarts
from ms_rcgrasp.rl.config import ReverseCurriculumConfig, TrainConfig
from ms_rcgrasp.rl.learner import Learner
from ms_rcgrasp.rl.policy import PolicyConfig
from ms_rcgrasp.rl.reverse_curriculum import ReverseCurriculum, StartSampler, sampler_for


def _starts(lengths=(20, 12)) -> DemoStarts:
    rng = np.random.default_rng(0)
    qpos = tuple(rng.normal(0, 0.5, (n, 8)).astype(np.float32) for n in lengths)
    cup = tuple(np.tile(np.array([0.0, 0.1, 0.0, 1.0, 0.0, 0.0, 0.0], np.float32), (n, 1)) for n in lengths)
    return DemoStarts(qpos, cup)


def test_a_frontier_steps_back_after_enough_successes_at_it():
    curriculum = ReverseCurriculum([20], ReverseCurriculumConfig(tasks=(1,), step_back=8, window=4, threshold=0.75))
    assert curriculum.frontiers == [19]
    for success in (True, False, True):
        assert not curriculum.record(0, 19, success)
    assert curriculum.record(0, 19, True)  # 3 of 4
    assert curriculum.frontiers == [11]


def test_only_starts_at_the_frontier_move_it_and_failures_hold_it():
    curriculum = ReverseCurriculum([20], ReverseCurriculumConfig(tasks=(1,), window=2, threshold=1.0))
    for _ in range(5):
        curriculum.record(0, 18, True)  # behind the frontier: says nothing about it
    assert curriculum.frontiers == [19]
    for _ in range(6):
        curriculum.record(0, 19, False)
    assert curriculum.frontiers == [19] and curriculum.moves == 0


def test_a_demo_is_solved_once_its_first_frame_passes_the_test():
    curriculum = ReverseCurriculum([10], ReverseCurriculumConfig(tasks=(1,), step_back=8, window=1, threshold=1.0))
    for frame in (9, 1, 0):
        assert curriculum.record(0, frame, True)
    assert curriculum.frontiers == [0] and curriculum.solved == [True] and curriculum.done
    assert curriculum.progress() == 1.0


def test_curriculum_state_round_trips_and_refuses_other_demos():
    config = ReverseCurriculumConfig(tasks=(1,), window=3)
    curriculum = ReverseCurriculum([20, 12], config)
    curriculum.record(1, 11, True)
    restored = ReverseCurriculum([20, 12], config)
    restored.load_state_dict(curriculum.state_dict())
    assert restored.record(1, 11, True) is False and restored.record(1, 11, True)  # the saved outcome counted
    with pytest.raises(ValueError, match="lengths"):
        ReverseCurriculum([20], config).load_state_dict(curriculum.state_dict())


def test_starts_concentrate_at_the_frontier_and_carry_the_demo_state():
    starts = _starts()
    sampler = StartSampler(1, starts, ReverseCurriculumConfig(tasks=(1,), ordinary_share=0.0, qpos_noise=0.0), seed=0)
    sampler.update([10, 11], [False, False])
    picks = [sampler.sample() for _ in range(400)]
    assert all(p is not None for p in picks)
    at_frontier = np.mean([p.step == (10 if p.demo == 0 else 11) for p in picks])
    assert 0.4 < at_frontier < 0.8  # decay 0.5: about half the starts exactly at the frontier
    assert all(p.step >= (10 if p.demo == 0 else 11) for p in picks)
    pick = picks[0]
    state = pick.options["initial_states"]
    assert np.array_equal(state["qpos"][0], starts.qpos[pick.demo][pick.step])
    assert pick.step_limit == 20 + int(np.ceil(1.5 * (starts.lengths[pick.demo] - pick.step)))
    assert pick.meta() == {"task": 1, "demo": pick.demo, "step": pick.step}


def test_solved_demos_give_ordinary_starts():
    sampler = StartSampler(1, _starts(), ReverseCurriculumConfig(tasks=(1,), ordinary_share=0.0), seed=0)
    sampler.update([0, 3], [True, False])
    assert {sampler.sample().demo for _ in range(50)} == {1}
    sampler.update([0, 0], [True, True])
    assert sampler.sample() is None


def test_the_sampler_refuses_frontiers_that_do_not_fit_its_demos():
    sampler = StartSampler(1, _starts(), ReverseCurriculumConfig(tasks=(1,)), seed=0)
    with pytest.raises(ValueError, match="3 demos, this worker has 2"):
        sampler.update([1, 2, 3], [False] * 3)
    with pytest.raises(ValueError, match="outside"):
        sampler.update([25, 3], [False, False])


def test_demo_starts_survive_the_config_json_and_reject_truncated_rows():
    starts = _starts()
    back = DemoStarts.from_dict(json.loads(json.dumps(starts.to_dict())))
    assert all(np.array_equal(a, b) for a, b in zip(back.qpos, starts.qpos))
    broken = starts.to_dict()
    broken["qpos"][0] = broken["qpos"][0][:-8]  # a few bytes short: not whole rows of 8 float32
    with pytest.raises(ValueError, match="malformed"):
        DemoStarts.from_dict(broken)
    with pytest.raises(ValueError, match="encoding"):
        DemoStarts.from_dict({"qpos": [], "cup_pose": []})


def _config(**kwargs) -> TrainConfig:
    return TrainConfig(policy=PolicyConfig(hidden=16, layers=1), policy_variant="pose63",
                       curriculum=ReverseCurriculumConfig(tasks=(1,), window=1, threshold=1.0),
                       demo_starts={"1": _starts().to_dict()}, **kwargs)


def test_the_learner_feeds_curriculum_episodes_to_their_task_and_keeps_them_out_of_the_stage_window():
    learner = Learner(_config(), (1,))
    learner.record_episodes([{"return": 1.0, "length": 5, "success": True, "start": {"task": 1, "demo": 0, "step": 19}},
                             {"return": 0.0, "length": 150, "success": False}])
    assert learner.task_learners[1].curriculum.frontiers == [11, 11]
    summary = learner.summary()
    assert summary["episode/success_rate"] == 0.0 and summary["curriculum/success_rate"] == 1.0
    assert summary["episodes"] == 1  # the stage rules count ordinary starts only
    learner.record_episodes([{"return": 0.0, "length": 3, "success": True, "start": {"task": "x"}}])
    assert learner.rejected_episodes["start"] == 1


def test_a_curriculum_task_needs_its_demo_frames_and_workers_build_the_same_sampler():
    with pytest.raises(ValueError, match="with_demo_starts"):
        Learner(_config().__class__(policy=PolicyConfig(hidden=16, layers=1), policy_variant="pose63",
                                    curriculum=ReverseCurriculumConfig(tasks=(1,))), (1,))
    sampler = sampler_for(_config(), (1,), seed=3)
    assert sampler is not None and sampler.starts.lengths == [20, 12]
    assert sampler_for(_config(), (2,), seed=3) is None
    assert sampler_for(_config(single_policy=True), (1,), seed=3) is None


def test_demo_starts_over_several_shapes_name_each_segments_mug_in_their_starts():
    """A demo set recorded over a set of mugs: each start names its segment's mug (the env then
    rebuilds on it), and the names travel with the config."""
    plain = _starts()
    starts = DemoStarts(plain.qpos, plain.cup_pose, cups=("mug-a", "mug-b"))
    back = DemoStarts.from_dict(json.loads(json.dumps(starts.to_dict())))
    assert back.cups == ("mug-a", "mug-b") and DemoStarts.from_dict(plain.to_dict()).cups is None
    sampler = StartSampler(1, back, ReverseCurriculumConfig(tasks=(1,), ordinary_share=0.0), seed=0)
    pick = sampler.sample()
    assert pick.options["initial_states"]["cups"] == [("mug-a", "mug-b")[pick.demo]]
    assert "cups" not in StartSampler(1, plain, ReverseCurriculumConfig(tasks=(1,), ordinary_share=0.0),
                                      seed=0).sample().options["initial_states"]
    with pytest.raises(ValueError, match="cups must name each of the 2"):
        DemoStarts(plain.qpos, plain.cup_pose, cups=("mug-a",))
    with pytest.raises(ValueError, match="cups must name"):
        DemoStarts.from_dict({**starts.to_dict(), "cups": [1, 2]})
