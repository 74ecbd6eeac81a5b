"""The stage machine on synthetic metric streams: each switch fires when, and only when, its
condition holds; schedules fire once, at the right step."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from orchestrator.config import OrchestratorConfig, ProgressEvaluation, Schedule, TaskPlan, WholeMotionPlan
from orchestrator.run_state import Phase
from orchestrator.stages import Evaluated, Metrics, Stage, StageMachine, apply_phase_mix, plateau_change

PLAN = TaskPlan(1, gail_success=0.3, rl_success=0.7, min_episodes=10, plateau_points=3, plateau_tolerance=0.05,
                max_env_steps=10_000)


def m(steps, episodes, success, ret=0.0, length=100.0, successes=0):
    return Metrics(task_steps=steps, episodes=episodes, success_rate=success, mean_return=ret, mean_length=length,
                   successes=successes)


def test_gail_moves_on_at_the_success_threshold_and_not_before():
    machine = StageMachine(PLAN)
    assert machine.observe(m(1000, 50, 0.29)) is None and machine.stage is Stage.GAIL
    switch = machine.observe(m(2000, 60, 0.30))
    assert (switch.source, switch.target, switch.metric, switch.task_steps) == ("gail", "gail+rl", "success_rate", 2000)
    assert machine.stage is Stage.GAIL_RL and machine.stage_start_steps == 2000


def test_success_counts_only_with_enough_episodes_in_the_stage():
    machine = StageMachine(PLAN)
    assert machine.observe(m(1000, 9, 1.0)) is None  # 9 < min_episodes
    assert machine.observe(m(1100, 10, 1.0)).target == "gail+rl"
    assert machine.observe(m(1200, 15, 1.0)) is None  # only 5 episodes since the switch
    assert machine.observe(m(1300, 20, 1.0)).target == "rl+step"


def test_step_stage_ends_on_a_plateau_of_both_return_and_length():
    machine = StageMachine(PLAN, stage=Stage.RL_STEP)
    for i in range(3):  # return still climbing
        assert machine.observe(m(100 * i, 0, 1.0, ret=10 + 5 * i, length=80)) is None
    for i in range(3):
        assert machine.observe(m(400 + 100 * i, 0, 1.0, ret=30.0, length=80)) is None  # compared with the climb
    for i in range(2):
        assert machine.observe(m(700 + 100 * i, 0, 1.0, ret=30.0, length=80 - 20 * i)) is None  # length still falling
    for i in range(5):
        switch = machine.observe(m(900 + 100 * i, 0, 1.0, ret=30.0, length=60))
        if switch:
            break
    assert switch is not None and switch.metric == "plateau" and switch.value <= 0.05 and machine.stage is Stage.DONE


def test_a_gail_stage_budget_brings_the_env_reward_in_without_success():
    machine = StageMachine(TaskPlan(1, gail_max_env_steps=5000, min_episodes=0))
    assert machine.observe(m(4999, 50, 0.0)) is None
    switch = machine.observe(m(5000, 60, 0.0))
    assert (switch.target, switch.metric, switch.value) == ("gail+rl", "stage budget", 5000)
    assert machine.observe(m(50_000, 100, 0.0)) is None  # the success rule alone from here


def test_a_gail_rl_stage_budget_hands_over_to_the_step_stage_below_its_threshold():
    machine = StageMachine(TaskPlan(1, gail_max_env_steps=1000, rl_success=0.9, rl_max_env_steps=4000, min_episodes=0,
                                    max_env_steps=100_000))
    assert machine.observe(m(1000, 10, 0.0)).target == "gail+rl"
    assert machine.observe(m(4999, 50, 0.5)) is None  # 3999 steps into the stage, 50% < 90%
    switch = machine.observe(m(5000, 60, 0.5))
    assert (switch.source, switch.target, switch.metric, switch.value) == ("gail+rl", "rl+step", "stage budget", 4000)


def test_budget_ends_the_task_in_any_stage():
    machine = StageMachine(PLAN)
    assert machine.observe(m(9_999, 0, 0.0)) is None
    switch = machine.observe(m(10_000, 0, 0.0))
    assert (switch.target, switch.metric) == ("done", "budget") and machine.observe(m(20_000, 0, 1.0)) is None


def test_plateau_change_is_relative_and_floored():
    assert plateau_change([(1.0, 1.0)] * 3, 2) is None
    assert plateau_change([(100, 50), (100, 50), (110, 50), (110, 50)], 2) == pytest.approx(10 / 110)
    assert plateau_change([(0.01, 0), (0.01, 0), (0.02, 0), (0.02, 0)], 2) == pytest.approx(0.01)  # floor 1


def test_schedules_fire_once_in_order_at_their_trigger():
    plan = TaskPlan(2, schedules=[Schedule("task_steps", {"collision_target": -2.0}, at=500),
                                  Schedule("first_success", {"collision_target": -10.0}),
                                  Schedule("stage", {"step": -0.5}, at="gail+rl")])
    machine = StageMachine(plan)
    assert machine.due_schedules(m(100, 10, 0.2, successes=2)) == []  # a success before the softening does not harden
    assert [s.weights for s in machine.due_schedules(m(500, 20, 0.2, successes=4))] == [{"collision_target": -2.0}]
    # the recent success rate still holds the successes from before the softening: no hardening yet
    assert machine.due_schedules(m(600, 25, 0.16, successes=4)) == []
    assert [s.weights for s in machine.due_schedules(m(700, 30, 0.17, successes=5))] == [{"collision_target": -10.0}]
    machine.stage = Stage.GAIL_RL
    assert [s.weights for s in machine.due_schedules(m(800, 0, 0.1))] == [{"step": -0.5}]
    assert machine.due_schedules(m(900, 0, 0.1)) == []


def test_an_evaluation_switched_tasks_success_schedules_read_its_evaluations_not_the_workers_episodes():
    """A worker certificate can report any episodes it likes: with `switch_on` "evaluation", a
    window full of successes fires no success trigger, the orchestrator's own evaluation does."""
    plan = TaskPlan(2, switch_on="evaluation", min_episodes=10, schedules=[
        Schedule("task_steps", {"collision_target": -2.0}, at=500),
        Schedule("first_success", {"collision_target": -10.0}),
        Schedule("success_rate", at=0.8, thresholds={"grasp_distance": 0.009})])
    machine = StageMachine(plan)
    assert len(machine.due_schedules(m(500, 20, 0.0))) == 1  # softened
    assert machine.due_schedules(m(600, 60, 1.0, successes=40)) == []  # reported successes only
    failed = replace(m(700, 60, 1.0, successes=40), evaluation=Evaluated(0.0, 150.0))
    assert machine.due_schedules(failed) == []
    one = replace(m(800, 60, 1.0, successes=40), evaluation=Evaluated(0.05, 140.0))
    assert [s.weights for s in machine.due_schedules(one)] == [{"collision_target": -10.0}]
    assert machine.due_schedules(m(900, 200, 1.0, successes=200)) == []
    good = replace(m(1000, 200, 0.0), evaluation=Evaluated(0.85, 60.0))
    assert [s.thresholds for s in machine.due_schedules(good)] == [{"grasp_distance": 0.009}]


def test_a_precision_schedule_waits_until_the_tolerance_before_it_is_mastered():
    """Each tightening needs `min_episodes` episodes since the one before it, at the success rate:
    the window right after a tightening still holds the looser tolerance's episodes."""
    plan = TaskPlan(2, min_episodes=10, schedules=[
        Schedule("success_rate", at=0.8, thresholds={"grasp_distance": 0.009}),
        Schedule("success_rate", at=0.8, thresholds={"grasp_distance": 0.006})])
    machine = StageMachine(plan)
    assert machine.due_schedules(m(100, 5, 0.9)) == []  # too few episodes
    assert machine.due_schedules(m(200, 12, 0.7)) == []  # not yet mastered
    assert [s.thresholds for s in machine.due_schedules(m(300, 14, 0.85))] == [{"grasp_distance": 0.009}]
    assert machine.due_schedules(m(400, 20, 0.9)) == []  # 6 episodes since: the window is the old tolerance's
    assert machine.due_schedules(m(500, 26, 0.6)) == []
    assert [s.thresholds for s in machine.due_schedules(m(600, 30, 0.8))] == [{"grasp_distance": 0.006}]
    back = StageMachine.from_state(plan, machine.state())
    assert back.episodes_at_fire == 30 and back.due_schedules(m(700, 60, 1.0)) == []


def test_a_resume_restarting_the_learners_counters_delays_no_rule():
    """After `--resume` the learner counts episodes and successes from 0 again: the stage's episode
    count and the schedules' success mark follow, instead of waiting for the old totals."""
    plan = TaskPlan(2, min_episodes=10, rl_success=0.5, schedules=[Schedule("task_steps", {"collision_target": -2.0}, at=500),
                                                                   Schedule("first_success", {"collision_target": -10.0})])
    machine = StageMachine(plan, stage=Stage.GAIL_RL, stage_start_episodes=400)
    assert [s.weights for s in machine.due_schedules(m(500, 420, 0.3, successes=90))] == [{"collision_target": -2.0}]
    machine = StageMachine.from_state(plan, machine.state())  # resumed: counters from 0
    assert machine.observe(m(600, 5, 0.6, successes=0)) is None  # 5 episodes since the restart
    assert machine.observe(m(700, 12, 0.6, successes=0)).target == "rl+step"
    assert [s.weights for s in machine.due_schedules(m(800, 15, 0.6, successes=1))] == [{"collision_target": -10.0}]


def test_state_round_trips():
    machine = StageMachine(PLAN)
    machine.observe(m(1000, 50, 0.5))
    machine.observe(m(1100, 55, 0.5, ret=3.0))
    back = StageMachine.from_state(PLAN, machine.state())
    assert back.state() == machine.state() and back.stage is Stage.GAIL_RL


def test_presets_load_and_bad_configs_name_the_problem():
    for name in ("smoke", "quick", "goal", "goal-precision", "paper"):
        config = OrchestratorConfig.preset_config(name)
        assert [p.task for p in config.tasks] == [1, 2, 3]
    with pytest.raises(ValueError, match="unknown preset 'fast'"):
        OrchestratorConfig.preset_config("fast")
    with pytest.raises(ValueError, match="experiment"):
        OrchestratorConfig(experiment="dagger")
    with pytest.raises(ValueError, match="trigger"):
        Schedule("sometimes", {})
    with pytest.raises(ValueError, match="changes nothing"):
        Schedule("success_rate", at=0.8)
    with pytest.raises(ValueError, match=r"only tightens: \['grasp_distance'\]"):
        Schedule("success_rate", at=0.8, thresholds={"grasp_distance": 0.02, "hold_distance": 0.02})
    with pytest.raises(ValueError, match="grasp_distanse"):
        OrchestratorConfig.from_dict({"tasks": [{"task": 1}, {"task": 3}, {"task": 2, "schedules": [
            {"when": "success_rate", "at": 0.8, "thresholds": {"grasp_distanse": 0.006}}]}]})
    with pytest.raises(ValueError, match="gail_sucess"):
        OrchestratorConfig.from_dict({"tasks": [{"task": 1, "gail_sucess": 0.3}, {"task": 2}, {"task": 3}]})
    for floors in (0.0, [0.0, 0.0], [-0.1, 0.3]):
        with pytest.raises(ValueError, match="task 3: step_min_std"):
            TaskPlan(3, step_min_std=floors)
    with pytest.raises(ValueError, match="task 2: step_max_std"):
        TaskPlan(2, step_max_std=0.0)
    with pytest.raises(ValueError, match="task 3: step_min_std lists 2 stds for 7 actions"):
        OrchestratorConfig(tasks=[TaskPlan(1), TaskPlan(2), TaskPlan(3, step_min_std=[0.0, 0.3])])


def test_train_refuses_bad_run_directories_without_touching_them(tmp_path):
    import subprocess
    import sys

    def train(*args):
        return subprocess.run([sys.executable, "-m", "orchestrator", "train", *args], capture_output=True, text=True,
                              timeout=120)

    result = train("--resume", str(tmp_path / "nothing"))
    assert result.returncode != 0 and "not a run directory" in result.stderr
    result = train("--preset", "fast", "--run-dir", str(tmp_path / "r"))
    assert result.returncode != 0 and "unknown preset 'fast'" in result.stderr
    run = tmp_path / "broken"
    run.mkdir()
    (run / "config.json").write_text(OrchestratorConfig.preset_config("smoke").to_json())
    (run / "checkpoint.pt").write_bytes(b"not a checkpoint")
    result = train("--resume", str(run))
    assert result.returncode != 0 and "not a readable checkpoint" in result.stderr
    assert (run / "checkpoint.pt").read_bytes() == b"not a checkpoint"
    result = train("--preset", "smoke", "--run-dir", str(run))
    assert result.returncode != 0 and "holds a run already" in result.stderr


EVALUATED = TaskPlan(1, gail_success=0.2, rl_success=0.8, min_episodes=10, plateau_points=1, plateau_tolerance=0.05,
                     max_env_steps=100_000, switch_on="evaluation")


def test_an_evaluation_switched_task_moves_on_the_deterministic_rate_not_the_window():
    """The window (exploring) reads 14% while the policy's mean action succeeds in 90%: the
    evaluation-switched machine moves, the window-switched one would not."""
    machine = StageMachine(EVALUATED, stage=Stage.GAIL_RL)
    assert machine.observe(m(8000, 200, 0.95)) is None, "no evaluation yet: a window of 95% moves nothing"
    assert machine.observe(Metrics(12_000, 260, 0.14, 0.0, 100.0, evaluation=Evaluated(0.79, 90.0))) is None
    switch = machine.observe(Metrics(16_000, 300, 0.14, 0.0, 100.0, evaluation=Evaluated(0.9, 80.0)))
    assert (switch.target, switch.metric, switch.value) == ("rl+step", "evaluation", 0.9)
    window = StageMachine(replace(EVALUATED, switch_on="window"), stage=Stage.GAIL_RL)
    assert window.observe(Metrics(16_000, 300, 0.14, 0.0, 100.0, evaluation=Evaluated(0.9, 80.0))) is None


def test_an_evaluation_switched_step_stage_ends_when_its_evaluations_stop_changing():
    machine = StageMachine(EVALUATED, stage=Stage.RL_STEP)
    for steps, evaluation in ((4000, Evaluated(0.9, 80.0)), (8000, Evaluated(0.95, 60.0))):
        assert machine.observe(Metrics(steps, 0, 0.1, 0.0, 100.0, evaluation=evaluation)) is None
    assert machine.observe(Metrics(10_000, 0, 0.1, 0.0, 100.0)) is None, "updates between evaluations add no point"
    switch = machine.observe(Metrics(12_000, 0, 0.1, 0.0, 100.0, evaluation=Evaluated(0.95, 58.0)))
    assert switch.metric == "plateau" and switch.target == "done"


def test_a_plateau_below_its_floor_keeps_the_task_training():
    """80 -> 85% of 20 episodes reads as a plateau (a change of 0.05); with a floor of 90% the
    task trains on until its evaluations reach it and then stop changing."""
    unfloored = StageMachine(EVALUATED, stage=Stage.RL_STEP)
    assert unfloored.observe(Metrics(4000, 0, 0.1, 0.0, 100.0, evaluation=Evaluated(0.8, 80.0))) is None
    assert unfloored.observe(Metrics(8000, 0, 0.1, 0.0, 100.0, evaluation=Evaluated(0.85, 80.0))).metric == "plateau"
    machine = StageMachine(replace(EVALUATED, plateau_min_success=0.9), stage=Stage.RL_STEP)
    for steps, rate in ((4000, 0.8), (8000, 0.85), (12_000, 0.95)):
        assert machine.observe(Metrics(steps, 0, 0.1, 0.0, 100.0, evaluation=Evaluated(rate, 80.0))) is None, rate
    assert machine.observe(Metrics(14_000, 0, 0.1, 0.0, 100.0)) is None, "no evaluation: no rate to read"
    switch = machine.observe(Metrics(16_000, 0, 0.1, 0.0, 100.0, evaluation=Evaluated(0.95, 79.0)))
    assert switch.metric == "plateau" and switch.target == "done"
    with pytest.raises(ValueError, match="plateau_min_success"):
        TaskPlan(1, plateau_min_success=1.5)


def test_evaluation_switches_need_a_progress_interval():
    config = json.loads(OrchestratorConfig.preset_config("smoke").to_json())
    config["tasks"][0]["switch_on"] = "evaluation"
    config["progress"] = {"every": 0}
    with pytest.raises(ValueError, match="progress.every"):
        OrchestratorConfig.from_dict(config)
    with pytest.raises(ValueError, match="switch_on"):
        TaskPlan(1, switch_on="deterministic")


class _Learner:
    """What `apply_phase_mix` sets on a task learner, recorded."""

    def __init__(self):
        self.mix, self.lr_factor, self.max_std = None, 1.0, None

    def set_mix(self, **mix):
        self.mix = mix

    def bound_exploration(self, min_std=None, max_std=None):
        self.max_std = max_std


def test_the_whole_stage_caps_every_policys_std_only_when_asked():
    capped, plain = {t: _Learner() for t in (1, 2, 3)}, {t: _Learner() for t in (1, 2, 3)}
    apply_phase_mix(OrchestratorConfig(whole=WholeMotionPlan(max_std=0.08, lr_factor=0.3)), Phase.WHOLE, capped)
    apply_phase_mix(OrchestratorConfig(), Phase.WHOLE, plain)
    assert all(l.max_std == 0.08 and l.lr_factor == 0.3 and l.mix["next_task"] == 1.0 for l in capped.values())
    assert all(l.max_std is None for l in plain.values())
    with pytest.raises(ValueError, match="whole: max_std"):
        WholeMotionPlan(max_std=-0.1)


def test_the_whole_stage_evaluates_at_its_own_interval_when_it_has_one():
    config = OrchestratorConfig(progress=ProgressEvaluation(every=12288), whole=WholeMotionPlan(progress_every=24576))
    assert config.progress_every(True) == 24576 and config.progress_every(False) == 12288
    assert OrchestratorConfig(progress=ProgressEvaluation(every=12288)).progress_every(True) == 12288
    assert OrchestratorConfig(whole=WholeMotionPlan(progress_every=24576)).progress_every(True) == 0  # progress off: off
    with pytest.raises(ValueError, match="whole: progress_every"):
        WholeMotionPlan(progress_every=0)


def test_the_whole_stage_evaluates_its_own_episodes_and_keeps_what_it_is_told():
    config = OrchestratorConfig(progress=ProgressEvaluation(every=12288, episodes=20), whole=WholeMotionPlan(progress_episodes=40))
    assert config.progress_episodes(True) == 40 and config.progress_episodes(False) == 20
    assert OrchestratorConfig(progress=ProgressEvaluation(every=1, episodes=20)).progress_episodes(True) == 20
    assert not WholeMotionPlan().selects_best and WholeMotionPlan(keep="best").selects_best
    assert WholeMotionPlan(patience=2).selects_best  # patience keeps the best, as it always did
    with pytest.raises(ValueError, match="whole: progress_episodes"):
        WholeMotionPlan(progress_episodes=0)
    with pytest.raises(ValueError, match='whole: keep must be "last" or "best"'):
        WholeMotionPlan(keep="first")
    with pytest.raises(ValueError, match="keeps its best"):
        OrchestratorConfig(whole=WholeMotionPlan(keep="best"))  # nothing to select on without evaluations


def test_a_task_evaluates_at_its_own_interval_in_its_phase_only():
    tasks = [TaskPlan(1), TaskPlan(2), TaskPlan(3, progress_every=4096)]
    config = OrchestratorConfig(progress=ProgressEvaluation(every=12288), tasks=tasks)
    assert [config.progress_every(False, t) for t in (1, 2, 3)] == [12288, 12288, 4096]
    assert config.progress_every(True, 3) == 12288 and config.progress_every(False) == 12288
    assert OrchestratorConfig(tasks=tasks).progress_every(False, 3) == 0  # progress off: off
    with pytest.raises(ValueError, match="task 3: progress_every"):
        TaskPlan(3, progress_every=0)
