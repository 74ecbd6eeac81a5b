"""How failed evaluation episodes ended, by the task each failed in, and why a timeout ran out of steps.

A timeout alone does not say what to fix: the arm pressed against a joint limit (the pose wants
the other IK branch), at rest short of the task, or still moving (too slow). `TimeoutWatch` tells
these apart from an episode's last steps.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

TIMEOUT_KINDS = ("joint_limit", "stalled", "moving")
"""why a timeout ran out of steps: an arm joint held at a limit by its command, the TCP at rest, or neither"""


@dataclass
class TimeoutWatch:
    """The TCP's last `window` positions of an episode and, at its end, why it timed out."""

    window: int = 20
    """control steps looked back (1 s at the envs' 20 Hz)"""
    rest: float = 0.002
    """the TCP counts as at rest when it stayed within this of its last position over the window, m"""
    limit_margin: float = 0.02
    """an arm joint counts as at its limit within this of it, rad"""
    tcp: deque = field(init=False)

    def __post_init__(self):
        self.tcp = deque(maxlen=self.window)

    def observe(self, env) -> None:
        """Record the TCP after a step of `env` (one env, a wrapper or the ManiSkill env itself)."""
        self.tcp.append(env.unwrapped.agent.tcp_pose.p.reshape(-1, 3)[0].cpu().numpy().copy())

    def kind(self, env, action: np.ndarray) -> str:
        """One of `TIMEOUT_KINDS` for the episode's end state and its last action."""
        agent = env.unwrapped.agent
        arm = len(agent.arm_joint_names)
        qpos = agent.robot.get_qpos().reshape(-1)[:arm].cpu().numpy()
        limits = agent.robot.get_qlimits().reshape(-1, 2)[:arm].cpu().numpy()
        command = np.asarray(action, dtype=float).reshape(-1)[:arm]
        pressed = ((qpos <= limits[:, 0] + self.limit_margin) & (command < 0)) | \
                  ((qpos >= limits[:, 1] - self.limit_margin) & (command > 0))
        if pressed.any():
            return "joint_limit"
        if len(self.tcp) == self.window and max(np.linalg.norm(p - self.tcp[-1]) for p in self.tcp) <= self.rest:
            return "stalled"
        return "moving"


def failures_by_task(results: list[dict]) -> dict[str, dict[str, int]]:
    """How the failed episodes ended, by the task each failed in: where a chain breaks."""
    return _count_by_task([r for r in results if not r["success"]], "outcome")


def timeouts_by_task(results: list[dict]) -> dict[str, dict[str, int]]:
    """`TIMEOUT_KINDS` of the timed-out episodes, by the task each ran out of steps in."""
    return _count_by_task([r for r in results if "timeout_kind" in r], "timeout_kind")


def _count_by_task(results: list[dict], key: str) -> dict[str, dict[str, int]]:
    counts: dict[str, dict[str, int]] = {}
    for r in results:
        by_value = counts.setdefault(str(r["failed_in"]), {})
        by_value[r[key]] = by_value.get(r[key], 0) + 1
    return dict(sorted(counts.items()))
