"""The paper's reward timings for each task, as named terms with weights.

Each task's reward is  sum_k weight_k * term_k  where every term is a plain per-step quantity
(an indicator, or the progress made since the previous step). Progress terms reward *approaching*
("when the direction of the robot hand approaches the grasping direction"), which is what the
paper lists, and are potential-based, so they shape without changing which policy is optimal.
Weights are dataclass fields so the orchestrator's adaptive schedules can change them while the
env runs (`RCGraspTaskEnv.set_reward_weights`); `step` is the paper's small per-step penalty,
0 until the step-reward stage turns it on.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import torch

from .geometry import GraspGeometry

PRECISION_LENGTH = 0.02
"""length scale (m) of the precision terms' potential 1 - tanh(d / PRECISION_LENGTH): most of its
rise lies in the last few centimetres, where the linear progress terms pay almost nothing"""
ANGLE_PRECISION = 0.15
"""angle scale (rad, about 9 deg) of the orientation precision potential 1 - tanh(angle / ANGLE_PRECISION):
its rise lies within the tolerances' neighbourhood (Task 1 succeeds within 10 deg of direction, 15 of roll)"""
CENTER_LENGTH = 0.005
"""length scale (m) of Task 3's `centered_success` and `grasp_precision`: half the potential is gone
2.7 mm from the point"""


@dataclass(frozen=True)
class ReachOutcomes:
    """The terms that end Tasks 1 and 2 (and the step penalty), which both tasks weigh alike."""

    success: float = 10.0
    """reached the task's goal: facing the grasp direction at the pre-grasp position (Task 1), at
    the grasp point still facing it (Task 2)"""
    timeout: float = -5.0
    """the step limit was reached"""
    collision_target: float = -10.0
    """touched the cup: the term the paper's adaptive schedule softens and hardens again in Task 2"""
    collision_env: float = -10.0
    too_far: float = -10.0
    """the hand moved too far from the cup"""
    step: float = 0.0


@dataclass(frozen=True)
class FaceGraspDirectionRewards(ReachOutcomes):
    """Task 1: face the hand toward the grasp direction, ending on the axis in front of the handle."""

    direction_progress: float = 10.0
    """per rad the hand's direction error shrank this step"""
    position_progress: float = 50.0
    """per m the TCP came closer to the pre-grasp segment of the grasp axis"""
    roll_progress: float = 0.0
    """per rad the closing axis's misalignment (`roll_error`) shrank this step: success needs it
    within 15 deg, and otherwise only the success bonus pays for it"""
    orientation_precision: float = 0.0
    """per unit the potentials 1 - tanh(angle / ANGLE_PRECISION) of the direction and the roll
    errors rose this step (their sum): like `position_precision`, steepest near the tolerances"""
    position_precision: float = 0.0
    """per unit the potential 1 - tanh(d / PRECISION_LENGTH) of that distance rose this step (a
    telescoping term whose slope is steepest within a few cm of the segment)"""


@dataclass(frozen=True)
class ApproachGraspPointRewards(ReachOutcomes):
    """Task 2: reach the grasp point while still facing the grasp direction."""

    approach_progress: float = 50.0
    """per m the TCP came closer to the grasp point"""
    axis_progress: float = 1000.0
    """per m the TCP came closer to the grasp axis line: from 10 cm out, closing Task 1's up to
    15 mm offset shortens the distance to the grasp point by about 1 mm, which
    `approach_progress` alone barely pays for (docs/learning.md)"""
    grasp_precision: float = 0.0
    """per unit the potential 1 - tanh(d / PRECISION_LENGTH) of the distance to the grasp point rose"""
    not_facing: float = -0.5
    """each step the hand does not face the grasp direction"""


@dataclass(frozen=True)
class CloseHandRewards:
    """Task 3: close the hand to the grasp at the grasp point and hold the cup."""

    closing_progress: float = 20.0
    """per m the finger opening shrank while the hand is at the grasp point"""
    centered_success: float = 0.0
    """at success, per unit of 1 - tanh(d / CENTER_LENGTH) of the distance d to the grasp point: a
    grasp's quality, paid once, so (unlike a potential) it also raises the value Task 2 hands
    over into (docs/learning.md, *Why learned grasps drop the cup*)"""
    grasp_precision: float = 0.0
    """per unit the potential 1 - tanh(d / CENTER_LENGTH) of the distance to the grasp point rose
    this step: a hand that arrives moving drifts past the point while its fingers close, and this
    pays each step for staying on it (docs/learning.md, *A hand that stops to close*)"""
    success: float = 100.0
    """hand closed to the grasp at the grasp point, both fingers on the handle (the paper's 100)"""
    timeout: float = -5.0
    collision_env: float = -10.0
    moved_away: float = -10.0
    """the hand moved away from the grasp point"""
    dropped: float = -10.0
    """the hand closed on the handle but the env's hold test (`hold_test=`) left the cup behind"""
    step: float = 0.0


TASK_REWARDS = {1: FaceGraspDirectionRewards, 2: ApproachGraspPointRewards, 3: CloseHandRewards}
TaskRewards = FaceGraspDirectionRewards | ApproachGraspPointRewards | CloseHandRewards


@dataclass
class StepEvents:
    """Batched [B] booleans of one step that the terms read."""

    success: torch.Tensor
    timeout: torch.Tensor
    collided_target: torch.Tensor
    collided_env: torch.Tensor
    too_far: torch.Tensor
    moved_away: torch.Tensor
    dropped: torch.Tensor
    facing: torch.Tensor
    at_grasp_point: torch.Tensor


def task_terms(task: int, now: GraspGeometry, before: GraspGeometry, events: StepEvents) -> dict[str, torch.Tensor]:
    """Unweighted per-step terms of `task` (1, 2 or 3), keyed like its reward dataclass's fields."""
    f = lambda b: b.float()  # noqa: E731
    step = torch.ones_like(now.grasp_distance)
    if task == 1:
        return dict(
            direction_progress=before.direction_error - now.direction_error,
            position_progress=before.pregrasp_distance - now.pregrasp_distance,
            position_precision=_precision(before.pregrasp_distance, now.pregrasp_distance),
            roll_progress=before.roll_error - now.roll_error,
            orientation_precision=_precision(before.direction_error, now.direction_error, ANGLE_PRECISION)
            + _precision(before.roll_error, now.roll_error, ANGLE_PRECISION),
            **_reach_outcomes(events, step),
        )
    if task == 2:
        return dict(
            approach_progress=before.grasp_distance - now.grasp_distance,
            axis_progress=before.off_axis - now.off_axis,
            grasp_precision=_precision(before.grasp_distance, now.grasp_distance),
            not_facing=f(~events.facing),
            **_reach_outcomes(events, step),
        )
    if task == 3:
        return dict(
            closing_progress=(before.opening - now.opening) * f(events.at_grasp_point),
            centered_success=f(events.success) * (1 - torch.tanh(now.grasp_distance / CENTER_LENGTH)),
            grasp_precision=_precision(before.grasp_distance, now.grasp_distance, CENTER_LENGTH),
            success=f(events.success), timeout=f(events.timeout), collision_env=f(events.collided_env),
            moved_away=f(events.moved_away), dropped=f(events.dropped), step=step,
        )
    raise ValueError(f"unknown task {task}: tasks are 1, 2 and 3")


def sequence_reward(weights: dict[int, TaskRewards], task: torch.Tensor, now: GraspGeometry, before: GraspGeometry,
                    events: StepEvents) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """[B] reward of each env's active task (`task`, one of `weights`' keys, in their order) and
    every weighted term as `task<k>/<name>`, zero where task k is not active."""
    zeros = torch.zeros_like(now.grasp_distance)
    reward, terms = zeros, {}
    running = set(task.unique().tolist())
    for k, task_weights in weights.items():
        if k not in running:  # no env is in task k: its terms are zero, skip computing them
            terms.update({f"task{k}/{f.name}": zeros for f in fields(task_weights)})
            continue
        active = (task == k).float()
        for name, value in weighted(task_weights, task_terms(k, now, before, events)).items():
            terms[f"task{k}/{name}"] = value * active
            reward = reward + value * active
    return reward, terms


def _reach_outcomes(events: StepEvents, step: torch.Tensor) -> dict[str, torch.Tensor]:
    """`ReachOutcomes`' terms, in the order Tasks 1 and 2 sum them."""
    return dict(success=events.success.float(), timeout=events.timeout.float(),
                collision_target=events.collided_target.float(), collision_env=events.collided_env.float(),
                too_far=events.too_far.float(), step=step)


def _precision(before: torch.Tensor, now: torch.Tensor, scale: float = PRECISION_LENGTH) -> torch.Tensor:
    """Rise of the potential 1 - tanh(d / scale) from `before` to `now` (a distance or an angle)."""
    return torch.tanh(before / scale) - torch.tanh(now / scale)


def weighted(weights: TaskRewards, terms: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {name: getattr(weights, name) * value for name, value in terms.items()}


def updated_weights(weights: TaskRewards, **changes: float) -> TaskRewards:
    """A copy of `weights` with `changes` applied; unknown names and non-finite values are errors."""
    known = {f.name for f in fields(weights)}
    unknown = sorted(set(changes) - known)
    if unknown:
        raise KeyError(f"{type(weights).__name__} has no reward term(s) {unknown}; terms are {sorted(known)}")
    for name, value in changes.items():
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"reward weight {name!r} must be a finite number, got {value!r}")
    return replace(weights, **{k: float(v) for k, v in changes.items()})


def as_dict(weights: TaskRewards) -> dict[str, float]:
    return asdict(weights)
