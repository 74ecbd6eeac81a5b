"""Seeded deterministic evaluation: same seeds, same result; outcomes name what ended each episode."""

from __future__ import annotations

import json

import pytest
import torch

from ms_rcgrasp.rl.evaluation import _outcome, evaluate, evaluate_expert
from ms_rcgrasp.rl.evaluation_summary import OUTCOMES
from ms_rcgrasp.rl.policy import PolicyConfig, RecurrentPolicy
from ms_rcgrasp.seeds import EVALUATION, TEST


def _info(task: int, success=False, fail=False, **flags) -> dict:
    return dict(task=torch.tensor(task), success=torch.tensor(success), fail=torch.tensor(fail),
                **{k: torch.tensor(flags.get(k, False)) for k in OUTCOMES[1:-1]})


def test_an_outcome_is_a_failure_of_the_task_that_was_running():
    assert _outcome(_info(1, success=True)) == "success"
    # far from the grasp point raises moved_away in any task, but only Task 3 fails on it
    assert _outcome(_info(1, moved_away=True)) == "timeout"
    assert _outcome(_info(1, fail=True, moved_away=True, collided_env=True)) == "collided_env"
    assert _outcome(_info(3, fail=True, moved_away=True)) == "moved_away"


def test_the_same_policy_scores_the_same_on_the_seeded_episodes():
    torch.manual_seed(0)
    policy = RecurrentPolicy(PolicyConfig(hidden=16, layers=1))
    env_kwargs = {"max_episode_steps": 12}
    first = evaluate({1: policy}, episodes=2, env_id="RCGrasp-FaceGraspDirection-v1", env_kwargs=env_kwargs)
    again = evaluate({1: policy}, episodes=2, env_id="RCGrasp-FaceGraspDirection-v1", env_kwargs=env_kwargs)
    same = ("success_rate", "outcomes", "mean_steps", "mean_tasks_completed")
    assert {k: first[k] for k in same} == {k: again[k] for k in same}
    assert first["env"] == "RCGrasp-FaceGraspDirection-v1" and sum(first["outcomes"].values()) == 2
    assert first["mean_steps"] <= 12
    assert first["thresholds"] == {}
    tight = evaluate({1: policy}, episodes=1, env_id="RCGrasp-FaceGraspDirection-v1",
                     env_kwargs={**env_kwargs, "thresholds": {"axis_distance": 0.005}})
    assert tight["thresholds"] == {"axis_distance": 0.005}, "a row names the tolerances it was judged by"


def test_a_helper_process_plays_the_same_episodes_as_one_process():
    """The episodes shared with a helper process (its own env, the policy's weights sent over a
    pipe) give the records one process gives, in seed order; the evaluation then moves to another
    env and a helper that failed is an error with its reason, not a missing episode. (Short
    episodes of an untrained policy: nothing of one episode's physics reaches the next.)"""
    from ms_rcgrasp.rl.evaluation import SeededEvaluation

    torch.manual_seed(1)
    policy = RecurrentPolicy(PolicyConfig(hidden=16, layers=1))
    kwargs = {"max_episode_steps": 6}
    alone = evaluate({1: policy}, episodes=6, env_id="RCGrasp-FaceGraspDirection-v1", env_kwargs=kwargs)
    shared = SeededEvaluation("RCGrasp-FaceGraspDirection-v1", kwargs, processes=2)
    try:
        helper = shared.helpers[0]
        together = shared({1: policy}, episodes=6)
        assert helper.ready and helper.in_flight == 0 and helper.played == 3, "round robin: every other seed"
        alone.pop("videos")
        assert json.dumps(together, sort_keys=True) == json.dumps(alone, sort_keys=True)
        shared.retarget("RCGrasp-ApproachGraspPoint-v1", kwargs)
        moved = shared({2: policy}, episodes=2)
        assert moved["env"] == "RCGrasp-ApproachGraspPoint-v1" and moved["episodes"] == 2
        with pytest.raises(KeyError):
            shared({3: policy}, episodes=6)  # the env asks for Task 2's policy, which was not sent
        assert helper.in_flight == 0, "a failed evaluation leaves nothing in flight for the next"
        assert shared({2: policy}, episodes=2)["mean_steps"] == moved["mean_steps"]
        helper.process.terminate()
        helper.process.join()
        with pytest.raises(RuntimeError, match="evaluation process ended"):
            shared({2: policy}, episodes=6)
    finally:
        shared.close()
    assert not helper.process.is_alive()


def test_the_ik_expert_is_scored_on_the_same_episodes_and_reaches_the_pregrasp_pose():
    """The reference row of the benchmark: the privileged expert must succeed at Task 1 (a broken
    expert or outcome bookkeeping would show as timeouts here)."""
    result = evaluate_expert(episodes=2, env_id="RCGrasp-FaceGraspDirection-v1", demo_mean_steps=80.0)
    assert result["outcomes"]["success"] == 2 and result["success_rate"] == 1.0
    assert 0 < result["mean_steps"] < 150 and result["demo_mean_steps"] == 80.0
    assert evaluate_expert(episodes=2, env_id="RCGrasp-FaceGraspDirection-v1")["mean_steps"] == result["mean_steps"]


def test_evaluation_seeds_come_from_the_named_range():
    torch.manual_seed(0)
    policy = RecurrentPolicy(PolicyConfig(hidden=16, layers=1))
    kwargs = dict(episodes=1, env_id="RCGrasp-FaceGraspDirection-v1", env_kwargs={"max_episode_steps": 3})
    assert evaluate({1: policy}, **kwargs)["first_seed"] == EVALUATION.start
    test = evaluate({1: policy}, seeds=TEST, first=5, **kwargs)
    assert test["seed_range"] == "test" and test["first_seed"] == TEST.start + 5
    assert test["failures_by_task"] == {"1": {"timeout": 1}}, "3 steps cannot face the grasp: Task 1 timed out"
    assert sum(test["timeouts_by_task"]["1"].values()) == 1, "the timeout says why it ran out of steps"
    assert test["failed_seeds"] == [TEST.start + 5], "a failure can be replayed (and filmed) from its seed"


def test_the_expert_grasps_are_lift_tested_and_hold():
    result = evaluate_expert(episodes=2, env_id="RCGrasp-CloseHand-v1")
    assert result["success_rate"] == 1.0
    assert result["hold_tested"] == 2 and result["hold_rate"] == 1.0
    held = result["hold_placement"]["held"]
    assert result["hold_placement"]["dropped"] is None and result["dropped_seeds"] == []
    assert held["depth_mm"] < 1.0 and held["closing_mm"] < 1.0 and held["roll_deg"] < 1.0, "the expert closes on the point"
    task1 = evaluate_expert(episodes=1, env_id="RCGrasp-FaceGraspDirection-v1")
    assert task1["hold_tested"] == 0 and task1["hold_rate"] is None  # no grasp to lift before Task 3


def test_an_evaluation_over_a_set_counts_each_drawn_shape():
    """`by_cup` says which shapes the episodes drew and how each fared: the held-out split's
    failures are read per mug from it."""
    from ms_rcgrasp.objects.mug_family import family

    result = evaluate_expert(episodes=3, env_id="RCGrasp-CloseHand-v1", env_kwargs={"cup": "test"})
    held_out = {params.name for params in family("test")}
    assert set(result["by_cup"]) <= held_out
    assert sum(c["episodes"] for c in result["by_cup"].values()) == 3
    assert sum(c["success"] for c in result["by_cup"].values()) == result["outcomes"]["success"]
    assert sum(c["held"] for c in result["by_cup"].values()) == result["held"]


def test_a_perceived_evaluation_counts_the_steps_without_an_estimate():
    """With the perceived target, every step the policy acts on the workspace prior is counted:
    an estimator that is never confident leaves all of them so, a working one none."""
    from ms_rcgrasp.perception.config import perceived_env_kwargs

    torch.manual_seed(0)
    policy = RecurrentPolicy(PolicyConfig(hidden=16, layers=1))
    kwargs = {"max_episode_steps": 6, **perceived_env_kwargs(cameras=2, every=3)}
    seeing = evaluate({1: policy}, episodes=1, env_id="RCGrasp-FaceGraspDirection-v1", env_kwargs=kwargs)
    assert seeing["unestimated_steps"] == 0 and seeing["episodes_started_unestimated"] == 0
    blind = dict(kwargs, perception={**kwargs["perception"], "estimator": {"min_confidence": 1.01}})
    result = evaluate({1: policy}, episodes=1, env_id="RCGrasp-FaceGraspDirection-v1", env_kwargs=blind)
    assert result["unestimated_steps"] == result["env_steps"] == 6 and result["episodes_started_unestimated"] == 1
    plain = evaluate({1: policy}, episodes=1, env_id="RCGrasp-FaceGraspDirection-v1", env_kwargs={"max_episode_steps": 6})
    assert "unestimated_steps" not in plain, "a simulator target has nothing to count"


def test_a_chained_evaluation_says_how_many_steps_each_task_took():
    """Where a chain's length goes: each success's per-task steps add up to its episode."""
    result = evaluate_expert(episodes=1, hold=None)
    task_steps = result["mean_success_task_steps"]
    assert result["success_rate"] == 1.0 and len(task_steps) == 3 and min(task_steps) > 0
    assert sum(task_steps) == result["mean_success_steps"]
    none = evaluate({1: RecurrentPolicy(PolicyConfig(hidden=16, layers=1))}, episodes=1,
                    env_id="RCGrasp-FaceGraspDirection-v1", env_kwargs={"max_episode_steps": 2})
    assert none["success_rate"] == 0 and none["mean_success_task_steps"] is None


def test_records_say_how_fast_and_where_each_task_took_the_hand_over():
    """Each episode's record keeps the hand's speed and place at each handover; the summary's
    `task3_handover` reads them for the held grasps. The expert arrives at the grasp point moving
    (about 0.1 m/s) unless Task 2 waits for a slower hand (`handover_speed`)."""
    moving = evaluate_expert(episodes=1, records=True)
    (record,) = moving["records"]
    assert record["seed"] == EVALUATION.start and set(record["handovers"]) == {"2", "3"}
    to_task3 = record["handovers"]["3"]
    assert to_task3["tcp_speed"] > 0.05 and to_task3["depth_mm"] < 0, "handed over moving, short of the point"
    assert record["hold"]["held"] and moving["task3_handover"]["held"]["tcp_speed"] == to_task3["tcp_speed"]
    assert 0 <= record["cup_shift_mm"] < 1, "the expert's close leaves the cup where it stood"
    assert moving["task3_handover"]["dropped"] is None
    json.dumps(record)  # a record is plain JSON (the CLI writes one a line)
    slowed = evaluate_expert(episodes=1, records=True, env_kwargs={"thresholds": {"handover_speed": 0.02}})
    assert slowed["records"][0]["handovers"]["3"]["tcp_speed"] <= 0.02
    assert "records" not in evaluate_expert(episodes=1, env_id="RCGrasp-FaceGraspDirection-v1")
