"""Would a grasp carry the cup? A scripted lift of the closed hand, judged by how the cup follows.

One criterion serves two places: the evaluation's hold test (`ms_rcgrasp.hold`, after every
successful episode) and, when an env is built with `hold_test=`, Task 3's success itself (the
env lifts at the moment the hand closes on the handle, judges, and puts the scene back). The lift
drives the physics through ManiSkill's `_step_action` (controller and substeps), not through
`step`: it is a probe of the state, not an env step, so no task bookkeeping, reward or episode
counter moves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scripted import IKExpert


@dataclass(frozen=True)
class HoldTest:
    """A grasp counts as held when lifting the closed hand carries the cup with it, as a real lift would."""

    lift: float = 0.05
    """how far the TCP is lifted, m"""
    steps: int = 20
    """control steps of the lift (1 s at the envs' 20 Hz)"""
    min_rise: float = 0.04
    """the cup counts as carried if it rose at least this much, m"""
    max_slip: float = 0.01
    """... and never moved more than this relative to the TCP, m"""
    gripper: float = -1.0
    """the hand's command during the lift (-1: keep closing, as a grasp that holds would)"""

    def __post_init__(self):
        if self.steps < 1 or not (0 < self.min_rise <= self.lift) or self.max_slip <= 0:
            raise ValueError(f"a hold test needs steps >= 1, 0 < min_rise <= lift and max_slip > 0, got {self}")


def lift(base, test: HoldTest, expert: IKExpert | None = None) -> dict[str, float | bool]:
    """Lift the closed hand of `base` (an unwrapped single RCGrasp env) straight up by the
    teleop client's Jacobian IK and judge it: held = the cup rose at least `min_rise` and stayed
    within `max_slip` of where it sat in the hand at every step. Leaves the scene lifted."""
    expert = expert or IKExpert(base)
    cup0, tcp0 = _cup_position(base), _tcp_position(base)
    start = expert.kinematics.tcp_pose(expert.qpos())
    slip = 0.0
    for k in range(1, test.steps + 1):
        target = start.copy()
        target[2, 3] += test.lift * k / test.steps
        base._step_action(expert.action_to(target, gripper=test.gripper)[None])
        offset_now = _cup_position(base) - _tcp_position(base)
        slip = max(slip, float(np.linalg.norm(offset_now - (cup0 - tcp0))))
    rise = float(_cup_position(base)[2] - cup0[2])
    return dict(held=rise >= test.min_rise and slip <= test.max_slip, rise=rise, slip=slip)


def _cup_position(base) -> np.ndarray:
    return base.cup.pose.p[0].cpu().numpy().astype(np.float64)


def _tcp_position(base) -> np.ndarray:
    return base.agent.tcp_pose.p[0].cpu().numpy().astype(np.float64)
