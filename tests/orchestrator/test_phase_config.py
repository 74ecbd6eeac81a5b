"""What each phase's workers are configured with: reward weights merged, demo frames inlined."""

from __future__ import annotations

import json

import pytest

from ms_rcgrasp.rl.config import EnvConfig, TrainConfig
from orchestrator.config import OrchestratorConfig, Schedule
from orchestrator.phases import phase_config, progress_target
from orchestrator.run import Orchestrator
from orchestrator.run_state import Phase, RunState
from orchestrator.stages import Metrics


def _orchestrator(tmp_path, demos, **train) -> Orchestrator:
    data = json.loads(OrchestratorConfig.preset_config("smoke").to_json())
    data["train"].update(train)
    return Orchestrator(OrchestratorConfig.from_dict(data), tmp_path / "run", demos=demos)


def _config(orchestrator: Orchestrator, phase: str):
    return phase_config(orchestrator.config, orchestrator.state, Phase(phase), orchestrator.run_dir)


def test_a_schedule_keeps_the_presets_own_reward_weights(tmp_path, recorded_demos):
    orchestrator = _orchestrator(tmp_path, recorded_demos[0], env={"kwargs": {"reward_weights": {"1": {"position_precision": 5.0}}}})
    orchestrator._set_reward_weights(1, {"step": -0.1})
    weights = _config(orchestrator, "task1").env.kwargs["reward_weights"]["1"]
    assert weights == {"position_precision": 5.0, "step": -0.1}
    whole = _config(orchestrator, "whole").env.kwargs["reward_weights"]["1"]
    assert whole == {"position_precision": 5.0, "step": 0.0}  # the whole motion drops the step penalty
    # a task the preset gives no weights gets none of the others' (its one-task env refuses them)
    assert "reward_weights" not in _config(orchestrator, "task3").env.kwargs


def test_the_whole_stage_can_keep_a_step_penalty_of_its_own(tmp_path, recorded_demos):
    orchestrator = _orchestrator(tmp_path, recorded_demos[0])
    orchestrator.config.whole.step_penalty = -0.3
    orchestrator._set_reward_weights(1, {"step": -0.1})
    weights = _config(orchestrator, "whole").env.kwargs["reward_weights"]
    assert [weights[str(t)]["step"] for t in (1, 2, 3)] == [-0.3, -0.3, -0.3]
    with pytest.raises(ValueError, match="step_penalty"):
        OrchestratorConfig.from_dict({"whole": {"step_penalty": 0.1}})


def test_a_precision_schedule_tightens_its_tasks_envs_and_the_whole_motions(tmp_path, recorded_demos):
    from ms_rcgrasp.rl.rollout import make_env

    orchestrator = _orchestrator(tmp_path, recorded_demos[0])
    schedule = Schedule("success_rate", at=0.8, thresholds={"grasp_distance": 0.006})
    orchestrator._apply_schedule(2, schedule, Metrics(task_steps=1000, episodes=100, success_rate=0.9,
                                                      mean_return=0.0, mean_length=20.0))
    assert _config(orchestrator, "task2").env.kwargs["thresholds"] == {"grasp_distance": 0.006}
    assert "thresholds" not in _config(orchestrator, "task1").env.kwargs
    whole = _config(orchestrator, "whole").env
    assert whole.kwargs["thresholds"] == {"grasp_distance": 0.006}
    env = make_env(whole)
    try:
        assert env.unwrapped.thresholds.grasp_distance == 0.006
    finally:
        env.close()
    assert "grasp_distance" in orchestrator.state.notes[-1]
    assert orchestrator.state.trained_thresholds(range(1, 3)) == {"grasp_distance": 0.006}, "Task 3's pool"
    assert orchestrator.state.trained_thresholds((1,)) == {}
    # the run is judged where its Task 2 learned to hand over
    assert orchestrator.state.evaluation_env_kwargs(orchestrator.config.train) == {"thresholds": {"grasp_distance": 0.006}}
    assert RunState(thresholds={"2": {}}).evaluation_env_kwargs(TrainConfig()) == {}
    scene = TrainConfig(env=EnvConfig(kwargs={"cup": "mug-a49c0ad7", "target_frame": "grasp", "hold_test": {}}))
    assert RunState().evaluation_env_kwargs(scene) == {"cup": "mug-a49c0ad7", "target_frame": "grasp"}, \
        "judged on its object with its state, the training env's reward machinery left out"
    assert orchestrator.config.train.env.kwargs.get("thresholds") is None, "the preset itself is unchanged"


def test_every_phase_of_the_goal_preset_makes_its_env(tmp_path, recorded_demos):
    """The workers build each phase's env from its config: every one must construct (a Task 3 env
    handed Tasks 1-2's reward weights crashed both workers of a goal run)."""
    from ms_rcgrasp.rl.rollout import make_env

    data = json.loads(OrchestratorConfig.preset_config("goal").to_json())
    orchestrator = Orchestrator(OrchestratorConfig.from_dict(data), tmp_path / "run", demos=recorded_demos[0])
    for phase in ("task1", "task2", "task3", "whole"):
        env = make_env(_config(orchestrator, phase).env)
        env.close()


def test_a_curriculum_tasks_phase_carries_its_demo_frames_to_the_workers(tmp_path, recorded_demos):
    orchestrator = _orchestrator(tmp_path, recorded_demos[0])
    config = _config(orchestrator, "task1")
    assert set(config.demo_starts) == {"1"}  # the smoke preset's curriculum is Task 1's
    assert not _config(orchestrator, "task2").demo_starts


def test_the_learner_in_the_orchestrator_runs_on_the_configured_threads(tmp_path, recorded_demos, monkeypatch):
    """Two BLAS/OpenMP threads in the learner beside two workers on 2 cores made a PPO update 5x
    slower (36 s against 7 s); the orchestrator hosts the learner, so it sets them as the launcher does."""
    import torch

    import orchestrator.run as run_module

    class Stop(Exception):
        pass

    def no_session(*args, **kwargs):
        raise Stop

    orchestrator = _orchestrator(tmp_path, recorded_demos[0])
    threads = torch.get_num_threads()
    monkeypatch.setattr(run_module, "open_session", no_session)
    torch.set_num_threads(2)
    try:
        with pytest.raises(Stop):
            orchestrator.run()
        assert torch.get_num_threads() == orchestrator.config.train.torch_threads == 1
    finally:
        torch.set_num_threads(threads)


@pytest.mark.parametrize("experiment", ["gail-only", "rl-only"])
def test_the_baselines_learn_from_gail_alone_or_rl_alone(tmp_path, recorded_demos, experiment):
    """The paper's baselines: no behaviour cloning of the single policy (it would clone whole
    episodes, more than the fused run clones); GAIL has the demos, RL-only sees none."""
    data = json.loads(OrchestratorConfig.preset_config("smoke").to_json())
    assert data["train"]["bc"]["steps"] > 0
    orchestrator = Orchestrator(OrchestratorConfig.from_dict({**data, "experiment": experiment}), tmp_path / "run",
                                demos=recorded_demos[0])
    learner = orchestrator._new_task_learner(1)
    assert learner.warm_start() == {} and not learner.warm_started
    assert (learner.gail is not None) == (experiment == "gail-only") and learner.curriculum is None


def test_every_launch_counts_even_one_killed_before_its_first_checkpoint(tmp_path, recorded_demos, monkeypatch):
    import orchestrator.run as run_module

    class Killed(Exception):
        pass

    def killed(*args, **kwargs):
        raise Killed

    monkeypatch.setattr(run_module, "open_session", killed)
    orchestrator = _orchestrator(tmp_path, recorded_demos[0])
    for _ in range(3):  # three launches that die before any checkpoint
        with pytest.raises(Killed):
            orchestrator.run()
    assert orchestrator.launch_count() == 3 and len(orchestrator.launches.path.read_text().splitlines()) == 3


def test_a_pool_is_rolled_out_at_the_tolerances_its_tasks_learned(monkeypatch):
    """With Task 2 trained to 6 mm, its end states for Task 3 are taken where it reaches 6 mm,
    not where the env's default 12 mm would already switch to Task 3."""
    from orchestrator import pools

    made = []

    def make_env(config):
        made.append(config.kwargs)
        raise RuntimeError("stop here: only the env's config is tested")

    monkeypatch.setattr(pools, "make_env", make_env)
    for thresholds, expected in (({"grasp_distance": 0.006}, {"step_limit": 400, "thresholds": {"grasp_distance": 0.006}}),
                                 (None, {"step_limit": 400})):
        with pytest.raises(RuntimeError, match="stop here"):
            pools.end_states({}, 2, episodes=1, seed=0, thresholds=thresholds)
        assert made[-1] == expected
    scene = {"cup": "mug-a49c0ad7", "target_frame": "grasp"}
    with pytest.raises(RuntimeError, match="stop here"):
        pools.end_states({}, 2, episodes=1, seed=0, scene=scene)
    assert made[-1] == {"step_limit": 400, **scene}, "the pool's rollouts grasp the run's object with its state"


def test_a_run_on_another_object_records_its_demos_on_it(tmp_path, monkeypatch):
    from orchestrator import demo_set

    asked = {}

    def record_demos(folder, **kwargs):
        asked.update(kwargs)
        raise RuntimeError("stop here: only what is asked for is tested")

    monkeypatch.setattr(demo_set, "record_demos", record_demos)
    data = json.loads(OrchestratorConfig.preset_config("smoke").to_json())
    data["train"]["env"]["kwargs"].update(cup="mug-a49c0ad7", target_frame="grasp")
    with pytest.raises(RuntimeError, match="stop here"):
        demo_set.prepare_demo_set(tmp_path, RunState(), OrchestratorConfig.from_dict(data), recorders=1)
    assert asked["cup"] == "mug-a49c0ad7"


def test_a_progress_target_is_the_phase_env_at_the_tolerances_in_force_now(tmp_path, recorded_demos):
    """Computed from the phase's config (no pool or demo set read again), with a schedule's later
    tightening and without the reward weights."""
    orchestrator = _orchestrator(tmp_path, recorded_demos[0], env={"kwargs": {"reward_weights": {"2": {"step": -0.1}}}})
    train = _config(orchestrator, "task2")
    orchestrator._apply_schedule(2, Schedule("success_rate", at=0.8, thresholds={"grasp_distance": 0.006}),
                                 Metrics(task_steps=1000, episodes=100, success_rate=0.9, mean_return=0.0, mean_length=20.0))
    env_id, kwargs = progress_target(train, orchestrator.state, Phase.TASK2)
    assert env_id == train.env.env_id and "reward_weights" not in kwargs
    assert kwargs["thresholds"] == {"grasp_distance": 0.006} and "thresholds" not in train.env.kwargs


def test_task1s_handover_is_where_every_env_of_the_run_judges_task1(tmp_path, recorded_demos):
    """Training, progress targets, the whole stage, a baseline and the final evaluation all end
    Task 1 at the run's handover tolerance; Task 2's own env never gets it."""
    data = json.loads(OrchestratorConfig.preset_config("smoke").to_json())
    data["tasks"][0]["handover"] = {"axis_distance": 0.04}
    orchestrator = Orchestrator(OrchestratorConfig.from_dict(data), tmp_path / "run", demos=recorded_demos[0])
    assert _config(orchestrator, "task1").env.kwargs["thresholds"] == {"axis_distance": 0.04}
    assert "thresholds" not in _config(orchestrator, "task2").env.kwargs
    for phase in ("whole", "baseline"):
        assert _config(orchestrator, phase).env.kwargs["thresholds"] == {"axis_distance": 0.04}
        assert progress_target(orchestrator.config.train, orchestrator.state, Phase(phase))[1]["thresholds"] == {
            "axis_distance": 0.04}
    assert orchestrator.state.trained_thresholds(range(1, 2)) == {"axis_distance": 0.04}, "Task 2's pool"
    assert orchestrator.state.evaluation_env_kwargs(orchestrator.config.train) == {"thresholds": {"axis_distance": 0.04}}


@pytest.mark.parametrize("task, handover, match", [(2, {"axis_distance": 0.04}, "task 2: handover"),
                                                   (1, {"grasp_distance": 0.04}, "task 1: handover"),
                                                   (1, {"axis_distance": -1.0}, "finite positive")])
def test_a_handover_sets_only_task1s_own_tolerances(task, handover, match):
    from orchestrator.config import TaskPlan

    with pytest.raises(ValueError, match=match):
        TaskPlan(task, handover=handover)
