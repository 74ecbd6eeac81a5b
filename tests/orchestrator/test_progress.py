"""The whole stage's model selection (`orchestrator.progress.ModelSelection`)."""

from __future__ import annotations

import torch

from orchestrator.progress import ModelSelection
from orchestrator.run_state import RunState


def _observe(selection: ModelSelection, state: RunState, held: int, steps: int, policy: torch.nn.Linear) -> bool:
    with torch.no_grad():
        policy.weight.fill_(steps)  # the weights say which evaluation they were kept at
    return selection.observe(state, dict(held=held, episodes=40, total_steps=steps), {1: policy})


def test_the_best_held_policies_are_kept_and_the_later_of_equal_ones():
    state, selection, policy = RunState(), ModelSelection(patience=0), torch.nn.Linear(2, 2)
    ends = [_observe(selection, state, held, steps, policy) for held, steps in ((30, 100), (36, 200), (33, 300), (36, 400), (35, 500))]
    assert ends == [False] * 5, "patience 0 never ends the stage"
    assert state.whole_best == dict(score=36 / 40, total_steps=400, stale=1)
    selection.restore(state, {1: policy})
    assert float(policy.weight[0, 0]) == 400.0


def test_patience_ends_the_stage_after_that_many_evaluations_without_a_better_one():
    state, selection, policy = RunState(), ModelSelection(patience=2), torch.nn.Linear(2, 2)
    ends = [_observe(selection, state, held, steps, policy) for held, steps in ((36, 100), (35, 200), (34, 300))]
    assert ends == [False, False, True]
    assert "kept the policies of 100 env steps (90% of" in selection.restore(state, {1: policy})
    assert float(policy.weight[0, 0]) == 100.0
