"""What the client does with targets that are valid JSON but unsafe to follow.

Outside the workspace box: clamped onto it. Farther than `max_jump` from where the hand is now:
rejected, the robot keeps the previous target (measured from the hand, not from the last target,
so that one wild target can never lock out the operator's next sane one). Speed is bounded anyway by the IK's clamp on
dq and the joint velocity limits, so nothing an operator sends moves the arm faster than that.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..logs import RateLimitedLog
from .protocol import ProtocolError, TargetMessage


class TargetTooFar(ProtocolError):
    """A target farther from the hand than `max_jump`: the operator is told how far, and what to do."""

    def __init__(self, distance: float, limit: float):
        super().__init__(f"target {distance:.3f} m from the hand (limit {limit} m); holding the previous target")
        self.distance, self.limit = distance, limit


@dataclass(frozen=True)
class TargetLimits:
    workspace_low: tuple[float, float, float] = (0.05, -0.45, -0.02)
    """lower corner of the box the TCP target may lie in, robot base frame, m"""
    workspace_high: tuple[float, float, float] = (0.75, 0.45, 0.75)
    max_jump: float = 0.25
    """largest accepted distance between a target and the current TCP position, m"""

    def state_field(self) -> dict:
        """The state's `workspace` field: what the operator page draws and clamps its marker by."""
        return dict(low=list(self.workspace_low), high=list(self.workspace_high), max_jump=self.max_jump)


class TargetFilter:
    def __init__(self, limits: TargetLimits = TargetLimits(), log: "RateLimitedLog | None" = None):
        self.limits = limits
        self.log = log or RateLimitedLog(logging.getLogger("rcgrasp.teleop"))

    def apply(self, target: TargetMessage, tcp_position: np.ndarray) -> np.ndarray:
        """The position to follow; raises ProtocolError for a rejected jump."""
        position = np.asarray(target.position, dtype=np.float64)
        clamped = np.clip(position, self.limits.workspace_low, self.limits.workspace_high)
        if not np.allclose(clamped, position):
            self.log.warning("outside_workspace", "target %s outside the workspace box, clamped to %s",
                             np.round(position, 3).tolist(), np.round(clamped, 3).tolist())
        jump = float(np.linalg.norm(clamped - tcp_position))
        if jump > self.limits.max_jump:
            raise TargetTooFar(jump, self.limits.max_jump)
        return clamped
