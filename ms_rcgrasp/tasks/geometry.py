"""Where the hand is relative to the predetermined grasp: the quantities every task judges.

Pure batched torch functions of the TCP pose and the grasp frame, so that success tests, reward
terms and the teleop operator's task-state lines agree by construction and are unit-testable
without a simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np
import torch

from ..config_dicts import config_argument


@dataclass(frozen=True)
class GraspThresholds:
    """Tolerances of the three tasks' conditions (angles in rad, distances in m)."""

    facing_angle: float = float(np.deg2rad(10))
    """Task 1 success: the hand's direction within this of the grasp direction"""
    roll_angle: float = float(np.deg2rad(15))
    """Task 1 success: the closing axis within this of the grasp's (either sign: the gripper is symmetric)"""
    axis_distance: float = 0.015
    """Task 1 success: the TCP within this of the grasp axis"""
    pregrasp_range: tuple[float, float] = (0.05, 0.15)
    """Task 1 success: the TCP this far in front of the grasp point along the axis"""
    keep_facing_angle: float = float(np.deg2rad(15))
    """Task 2 constraint: beyond this direction error the hand counts as not facing the grasp direction"""
    grasp_distance: float = 0.012
    """Task 2 success: the TCP within this of the grasp point"""
    handover_speed: float = 10.0
    """Task 2 success: the TCP slower than this (m/s) at the grasp point, so Task 3 starts from a
    hand at rest (10 m/s, beyond the arm's reach: no limit)"""
    hold_distance: float = 0.03
    """Task 3 failure: the TCP farther than this from the grasp point (hand moved away)"""
    closed_margin: float = 0.008
    """Task 3 success: finger opening at most the handle width plus this"""
    too_far: float = 0.45
    """Tasks 1-2 failure: the TCP farther than this from the grasp point"""
    contact_force: float = 0.5
    """a contact above this force (N) counts as a collision"""


@dataclass
class GraspGeometry:
    """Batched [B] quantities of one step."""

    direction_error: torch.Tensor  # angle between the hand's z axis and the approach direction
    roll_error: torch.Tensor  # angle between the hand's y axis and the closing axis, modulo the half turn
    along_axis: torch.Tensor  # how far in front of the grasp point the TCP is, along the approach axis
    off_axis: torch.Tensor  # distance of the TCP from the grasp axis line
    pregrasp_distance: torch.Tensor  # distance of the TCP from the pre-grasp segment of the axis
    grasp_distance: torch.Tensor  # distance of the TCP from the grasp point
    opening: torch.Tensor  # distance between the finger pads


def grasp_thresholds(value: GraspThresholds | dict | None) -> GraspThresholds:
    """The env's `thresholds=` argument as a config (see `config_argument`)."""
    return config_argument(GraspThresholds, value, "grasp thresholds")


def updated_thresholds(thresholds: GraspThresholds, **changes: float) -> GraspThresholds:
    """A copy with `changes` applied to scalar tolerances; unknown names (or `pregrasp_range`, a
    pair) and values that are not finite and positive are errors naming them."""
    scalars = {f.name for f in fields(GraspThresholds) if f.type in (float, "float")}
    unknown = sorted(set(changes) - scalars)
    if unknown:
        raise KeyError(f"no scalar grasp threshold(s) {unknown}; they are {sorted(scalars)}")
    for name, value in changes.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise ValueError(f"grasp threshold {name!r} must be a finite positive number, got {value!r}")
    return replace(thresholds, **{k: float(v) for k, v in changes.items()})


def _angle(cos: torch.Tensor) -> torch.Tensor:
    return torch.arccos(torch.clamp(cos, -1.0, 1.0))


def roll_error(hand_y: torch.Tensor, closing: torch.Tensor) -> torch.Tensor:
    """[B] angle between the hand's closing (y) axis and the grasp's closing axis, modulo the half
    turn: the parallel gripper is symmetric, so either sign of the axis is the same grasp."""
    return _angle((hand_y * closing).sum(-1).abs())


def grasp_geometry(tcp_pos: torch.Tensor, hand_y: torch.Tensor, hand_z: torch.Tensor, grasp_point: torch.Tensor,
                   approach: torch.Tensor, closing: torch.Tensor, opening: torch.Tensor,
                   thresholds: GraspThresholds) -> GraspGeometry:
    """All inputs [B, 3] in one frame: the TCP's position, its y (closing) and z (pointing) axes,
    the grasp point, approach direction and closing axis; `opening` [B] is the finger gap."""
    to_grasp = grasp_point - tcp_pos
    along = (to_grasp * approach).sum(-1)
    off_axis = torch.linalg.norm(to_grasp - along[:, None] * approach, dim=-1)
    low, high = thresholds.pregrasp_range
    along_gap = along - torch.clamp(along, low, high)
    return GraspGeometry(
        direction_error=_angle((hand_z * approach).sum(-1)),
        roll_error=roll_error(hand_y, closing),
        along_axis=along,
        off_axis=off_axis,
        pregrasp_distance=torch.sqrt(off_axis**2 + along_gap**2),
        grasp_distance=torch.linalg.norm(to_grasp, dim=-1),
        opening=opening,
    )


def faces_grasp_direction(g: GraspGeometry, t: GraspThresholds) -> torch.Tensor:
    """Task 1's orientation condition (the paper's red hand line on the blue target line)."""
    return (g.direction_error <= t.facing_angle) & (g.roll_error <= t.roll_angle)


def at_pregrasp(g: GraspGeometry, t: GraspThresholds) -> torch.Tensor:
    """Task 1's position condition: on the grasp axis, in front of the handle."""
    low, high = t.pregrasp_range
    return (g.off_axis <= t.axis_distance) & (g.along_axis >= low) & (g.along_axis <= high)


def keeps_facing(g: GraspGeometry, t: GraspThresholds) -> torch.Tensor:
    """Task 2's constraint: Task 1's orientation, with the looser tolerance of a moving hand."""
    return g.direction_error <= t.keep_facing_angle


def at_grasp_point(g: GraspGeometry, t: GraspThresholds, tcp_speed: torch.Tensor) -> torch.Tensor:
    """Task 2's position condition: within `grasp_distance` of the point, slower than `handover_speed`."""
    return (g.grasp_distance <= t.grasp_distance) & (tcp_speed <= t.handover_speed)
