"""The run's plots and report: the chained grasp gets a panel of its own."""

from __future__ import annotations

import csv

from orchestrator.reporting import CSV_FIELDS, plot, plot_panels, read_rows, write_report


def _metrics(path, phases):
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, CSV_FIELDS, restval="")
        writer.writeheader()
        steps = 0
        for phase, tasks in phases:
            for _ in range(3):
                steps += 100
                for task in tasks:
                    writer.writerow(dict(total_steps=steps, phase=phase, task=task, stage="gail+rl" if phase != "whole" else "whole",
                                         task_steps=steps, episodes=10, **{"return": 1.0}, length=120.0 if phase == "whole" else 40.0,
                                         success_rate=0.5))


def test_the_whole_motion_gets_its_own_panel_and_stays_off_the_tasks(tmp_path):
    _metrics(tmp_path / "metrics.csv", [("task1", [1]), ("task2", [2]), ("task3", [3])])
    assert [title for title, _ in plot_panels(read_rows(tmp_path / "metrics.csv"))] == ["task 1", "task 2", "task 3"]
    _metrics(tmp_path / "metrics.csv", [("task1", [1]), ("task2", [2]), ("task3", [3]), ("whole", [1, 2, 3])])
    panels = plot_panels(read_rows(tmp_path / "metrics.csv"))
    assert [title for title, _ in panels] == ["task 1", "task 2", "task 3", "whole motion"]
    assert all(float(r["length"]) == 40.0 for _, rows in panels[:3] for r in rows)  # no chained episode on a task's axis
    assert len(panels[3][1]) == 3  # one point per whole-motion update, not one per task


def test_the_report_links_each_plot_with_what_it_shows(tmp_path):
    _metrics(tmp_path / "metrics.csv", [("task1", [1]), ("whole", [1, 2, 3])])
    plots = plot(tmp_path)
    report = write_report(tmp_path, "run", [], None, [], plots, variant="pose63+rel (learned: ...)").read_text()
    assert {p.name for p in plots} == {"reward.png", "steps.png", "success.png"}
    assert "- [steps.png](steps.png): average steps per episode" in report
    assert "Policy variant: **pose63+rel (learned" in report


def test_the_report_gives_each_tasks_share_of_a_chained_success(tmp_path):
    evaluation = dict(env="RCGrasp-Grasp-v1", episodes=2, success_rate=0.5, mean_steps=150.0, mean_success_steps=90.0,
                      demo_mean_steps=240.0, mean_tasks_completed=2.0, mean_success_task_steps=[50.0, 27.5, 12.5])
    report = write_report(tmp_path, "run", [], evaluation, [], []).read_text()
    assert "(successful: 90.0; per task 50.0 / 27.5 / 12.5)" in report
    older = write_report(tmp_path, "run", [], {**evaluation, "mean_success_task_steps": None}, [], []).read_text()
    assert "(successful: 90.0);" in older


def test_the_report_says_which_task_each_failure_happened_in(tmp_path):
    evaluation = dict(env="RCGrasp-Grasp-v1", episodes=4, success_rate=0.25, mean_steps=150.0, mean_success_steps=90.0,
                      demo_mean_steps=240.0, mean_tasks_completed=1.0, mean_success_task_steps=None,
                      failures_by_task={"1": {"timeout": 2}, "2": {"collided_target": 1}},
                      timeouts_by_task={"1": {"joint_limit": 1, "stalled": 1}})
    report = write_report(tmp_path, "run", [], evaluation, [], []).read_text()
    assert "- where the failures were: task 1: 2 timeout; task 2: 1 collided_target" in report
    assert "- why the timeouts ran out of steps: task 1: 1 joint_limit, 1 stalled" in report
    assert "where the failures" not in write_report(tmp_path, "run", [], {**evaluation, "failures_by_task": {}}, [], []).read_text()
