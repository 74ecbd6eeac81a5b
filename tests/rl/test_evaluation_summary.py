"""The summary of seeded episodes, from hand-made episode results (no simulator)."""

from __future__ import annotations

from ms_rcgrasp.rl.evaluation_summary import summarize
from ms_rcgrasp.seeds import TEST


def _episode(seed: int, cup: str, outcome: str, held: bool | None = None) -> dict:
    result = dict(success=outcome == "success", steps=50, tasks_completed=3 if outcome == "success" else 1,
                  outcome=outcome, seed=seed, cup=cup, task_steps=[20, 20, 10] if outcome == "success" else [20],
                  failed_in=None if outcome == "success" else 2, cup_shift_mm=0.5 if held else 6.0)
    if outcome == "success":
        result["handovers"] = {"2": dict(tcp_speed=0.2, depth_mm=-100.0), "3": dict(tcp_speed=0.01 if held else 0.15,
                                                                                   depth_mm=-1.0 if held else -9.0)}
    if held is not None:
        result["hold"] = dict(held=held, rise=0.05 if held else 0.01, slip=0.001 if held else 0.02,
                              depth_mm=-2.0, closing_mm=0.5, normal_mm=3.0 if held else -11.0, roll_deg=4.0)
    return result


def test_the_summary_says_which_successes_dropped_and_how_each_shape_fared():
    results = [_episode(TEST.start, "mug-a", "success", held=True),
               _episode(TEST.start + 1, "mug-b", "success", held=False),
               _episode(TEST.start + 2, "mug-a", "collided_target"),
               _episode(TEST.start + 3, "mug-b", "success", held=True)]
    summary = summarize(results, "RCGrasp-Grasp-v1", 240.0, TEST, 0)
    assert summary["success_rate"] == 0.75 and summary["held"] == 2 and summary["hold_tested"] == 3
    assert summary["failed_seeds"] == [TEST.start + 2]
    assert summary["dropped_seeds"] == [TEST.start + 1], "a dropped grasp is a success the lift did not carry"
    assert summary["by_cup"] == {"mug-a": dict(episodes=2, success=1, held=1), "mug-b": dict(episodes=2, success=2, held=1)}
    assert summary["hold_placement"]["dropped"]["normal_mm"] == 11.0 and summary["hold_placement"]["held"]["normal_mm"] == 3.0
    assert summary["hold_offsets"]["dropped"]["normal_mm"] == -11.0, "the signed figure keeps the side"
    assert summary["hold_offsets"]["held"]["depth_mm"] == -2.0
    assert summary["task3_handover"] == {"held": dict(tcp_speed=0.01, depth_mm=-1.0, cup_shift_mm=0.5),
                                         "dropped": dict(tcp_speed=0.15, depth_mm=-9.0, cup_shift_mm=6.0)}
    assert summary["outcomes"]["collided_target"] == 1 and summary["failures_by_task"] == {"2": {"collided_target": 1}}


def test_no_episodes_is_an_empty_summary_not_an_error():
    summary = summarize([], "RCGrasp-Grasp-v1", 0.0, TEST, 0)
    assert summary["episodes"] == 0 and summary["by_cup"] == {} and summary["hold_rate"] is None
    assert summary["task3_handover"] == {"held": None, "dropped": None}
