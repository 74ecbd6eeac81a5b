"""Reward term tables: every weight has a term, and updates are validated."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from ms_rcgrasp.tasks.geometry import GraspGeometry
from ms_rcgrasp.tasks.rewards import TASK_REWARDS, StepEvents, task_terms, updated_weights


def _geometry(value: float) -> GraspGeometry:
    return GraspGeometry(*[torch.tensor([value]) for _ in dataclasses.fields(GraspGeometry)])


def _events() -> StepEvents:
    return StepEvents(*[torch.tensor([False]) for _ in dataclasses.fields(StepEvents)])


@pytest.mark.parametrize("task", [1, 2, 3])
def test_every_weight_has_a_term(task):
    terms = task_terms(task, _geometry(0.1), _geometry(0.2), _events())
    assert set(terms) == {f.name for f in dataclasses.fields(TASK_REWARDS[task])}
    assert "step" in terms and TASK_REWARDS[task]().step == 0.0, "the step penalty starts off"


def test_progress_is_previous_minus_current():
    terms = task_terms(2, _geometry(0.1), _geometry(0.25), _events())
    assert terms["approach_progress"].item() == pytest.approx(0.15)


def test_task2_axis_progress_counts_only_the_sideways_part_of_the_approach():
    before = dataclasses.replace(_geometry(0.1), off_axis=torch.tensor([0.015]))
    sideways = dataclasses.replace(before, off_axis=torch.tensor([0.005]))
    straight_in = dataclasses.replace(before, along_axis=torch.tensor([0.02]))
    assert task_terms(2, sideways, before, _events())["axis_progress"].item() == pytest.approx(0.01)
    assert task_terms(2, straight_in, before, _events())["axis_progress"].item() == 0.0


def test_updated_weights_returns_a_copy_and_validates():
    weights = TASK_REWARDS[2]()
    softer = updated_weights(weights, collision_target=-1.0)
    assert softer.collision_target == -1.0 and weights.collision_target == -10.0
    with pytest.raises(KeyError):
        updated_weights(weights, nope=1.0)
    with pytest.raises(ValueError):
        updated_weights(weights, step=float("inf"))


def test_unknown_task_is_an_error():
    with pytest.raises(ValueError, match="unknown task 4"):
        task_terms(4, _geometry(0.1), _geometry(0.2), _events())
