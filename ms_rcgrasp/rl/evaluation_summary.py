"""What a list of seeded episodes adds up to: the figures every evaluation reports.

One episode's result (`evaluation._episode`) says how it ended, in which task, on which shape and,
after a success, whether the hold test's lift carried the cup; the summary counts those, says
which seeds failed or dropped (so one can be replayed and filmed) and where the grasps closed.
"""

from __future__ import annotations

import numpy as np

from ..hold import PLACEMENT
from ..seeds import SeedRange
from .failures import failures_by_task, timeouts_by_task

OUTCOMES = ("success", "collided_env", "collided_target", "too_far", "moved_away", "dropped", "timeout")
"""how an episode ended: success, the failure that ended the task it was in, or the step limit"""


def summarize(results: list[dict], env_id: str, demo_mean_steps: float, seeds: SeedRange, first: int) -> dict:
    successes = [r for r in results if r["success"]]
    outcomes = {k: sum(r["outcome"] == k for r in results) for k in OUTCOMES}
    tested = [r for r in successes if "hold" in r]
    groups = {group: [r for r in tested if r["hold"]["held"] == (group == "held")] for group in ("held", "dropped")}
    lifts = {group: [r["hold"] for r in episodes] for group, episodes in groups.items()}
    hold = dict(held=len(groups["held"]), hold_tested=len(tested),
                hold_rate=len(groups["held"]) / len(tested) if tested else None,
                hold_placement={group: _placement(tests, _mean_abs) for group, tests in lifts.items()},
                hold_offsets={group: _placement(tests, np.median) for group, tests in lifts.items()},
                task3_handover={group: _task3_handover(episodes) for group, episodes in groups.items()})
    return dict(env=env_id, episodes=len(results), seed_range=seeds.name, first_seed=seeds.seed(first) if results else None,
                success_rate=len(successes) / max(1, len(results)), **hold,
                outcomes=outcomes, failures_by_task=failures_by_task(results), timeouts_by_task=timeouts_by_task(results),
                failed_seeds=[r["seed"] for r in results if not r["success"]],
                dropped_seeds=[r["seed"] for r in successes if "hold" in r and not r["hold"]["held"]],
                by_cup=_by_cup(results), mean_steps=float(np.mean([r["steps"] for r in results])) if results else 0.0,
                mean_success_steps=float(np.mean([r["steps"] for r in successes])) if successes else float("nan"),
                mean_tasks_completed=float(np.mean([r["tasks_completed"] for r in results])) if results else 0.0,
                mean_success_task_steps=_mean_task_steps(successes),
                env_steps=int(sum(r["steps"] for r in results)), demo_mean_steps=demo_mean_steps,
                **_perceived_counts(results))


def _task3_handover(episodes: list[dict]) -> dict[str, float] | None:
    """Medians over some hold-tested episodes of the TCP speed (m/s) and depth (mm, negative: short
    of the point) where Task 3 took the hand over, and of how far the cup moved while Task 3 closed
    (mm): whether the drops follow a hand handed over moving or a pushed cup."""
    episodes = [r for r in episodes if "3" in r.get("handovers", {})]
    if not episodes:
        return None
    handovers = [r["handovers"]["3"] for r in episodes]
    return dict(tcp_speed=round(float(np.median([h["tcp_speed"] for h in handovers])), 4),
                depth_mm=round(float(np.median([h["depth_mm"] for h in handovers])), 2),
                cup_shift_mm=round(float(np.median([r["cup_shift_mm"] for r in episodes])), 2))


def _by_cup(results: list[dict]) -> dict[str, dict[str, int]]:
    """Episodes, successes and held grasps per shape drawn: whether a set's failures gather on a
    few shapes or spread over it, which the set's totals cannot say."""
    counts: dict[str, dict[str, int]] = {}
    for r in results:
        c = counts.setdefault(r["cup"], dict(episodes=0, success=0, held=0))
        c["episodes"] += 1
        c["success"] += int(r["success"])
        c["held"] += int(bool(r.get("hold", {}).get("held", False)))
    return dict(sorted(counts.items()))


def _mean_task_steps(successes: list[dict]) -> list[float] | None:
    """Per task of the sequence, its mean steps over the successful episodes (None without any)."""
    steps = [r["task_steps"] for r in successes]
    if not steps or len({len(s) for s in steps}) != 1:
        return None
    return np.mean(steps, axis=0).round(2).tolist()


def _perceived_counts(results: list[dict]) -> dict:
    """With a perceived target: the steps the policy acted on the workspace prior (no confident
    estimate yet in the episode), and the episodes that started so."""
    if not results or "unestimated_steps" not in results[0]:
        return {}
    return dict(unestimated_steps=int(sum(r["unestimated_steps"] for r in results)),
                episodes_started_unestimated=int(sum(r["started_unestimated"] for r in results)))


def _mean_abs(values: list[float]) -> float:
    return float(np.mean(np.abs(values)))


def _placement(tests: list[dict], reduce) -> dict[str, float] | None:
    """One figure per grasp offset (`ms_rcgrasp.hold.grasp_placement`) of some hold tests: the mean
    absolute offset says how far off they closed (`hold_placement`), the signed median on which
    side (`hold_offsets`: a hand that drifts past the point reads positive depth)."""
    if not tests:
        return None
    return {key: round(float(reduce([t[key] for t in tests])), 2) for key in PLACEMENT}
