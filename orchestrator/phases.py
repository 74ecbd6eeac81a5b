"""The training config of each phase, as a pure function of the run's config and state: what the
learner and every worker (local, or joining late from another machine) run in that phase."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ms_rcgrasp.rl.config import EnvConfig, TrainConfig
from ms_rcgrasp.rl.learner import Learner
from ms_rcgrasp.rl.task_learner import TaskLearner
from ms_rcgrasp.tasks import CHAINED_ENV_ID, TASK_ENV_IDS
from ms_rcgrasp.tasks.initial_states import InitialStatePool

from .config import OrchestratorConfig
from .run_state import Phase, RunState, resolved_path

RESEED = 7919
"""each launch's training seed moves by this much: a resumed run does not replay its first launch's episodes"""


def reward_weights(config: OrchestratorConfig, state: RunState, task: int) -> dict[str, float]:
    """`task`'s env reward weights now: the preset's (`train.env.kwargs`), then the run's changes."""
    preset = config.train.env.kwargs.get("reward_weights", {}).get(str(task), {})
    return {**preset, **state.reward_weights.get(str(task), {})}


def demos_path(run_dir: Path, state: RunState) -> str | None:
    return str(resolved_path(run_dir, state.demos)) if state.demos else None


def new_task_learner(config: OrchestratorConfig, demos: str | None, task: int) -> TaskLearner:
    """`task`'s learner as the experiment trains it: the fused run's with its demo starts; the paper's
    baselines without BC (a single policy would otherwise be cloned on whole episodes, more than the
    fused run clones), rl-only also without demos."""
    train = replace(config.train, demos=demos, single_policy=config.experiment != "fused")
    if config.experiment == "fused":
        return Learner(train.with_demo_starts((task,)), (task,)).task_learners[task]
    train = replace(train, bc=replace(train.bc, steps=0))
    if config.experiment == "rl-only":
        train = replace(train, demos=None)
    return Learner(train, (task,)).task_learners[task]


def phase_config(config: OrchestratorConfig, state: RunState, phase: Phase, run_dir: Path) -> TrainConfig:
    """The `TrainConfig` of `phase`. The whole stage's budget counts from `state.whole_start_steps`,
    which the orchestrator sets when the stage starts."""
    base = config.train
    seed = base.seed + RESEED * state.launches
    demos = demos_path(run_dir, state)
    if phase.task is not None:
        return _task_config(config, state, phase.task, run_dir, seed, demos)
    kwargs = dict(base.env.kwargs)
    if phase is Phase.WHOLE:  # the paper: step penalty off, next-task reward on, all three policies
        step = config.whole.step_penalty
        kwargs["reward_weights"] = {str(t): {**reward_weights(config, state, t), "step": step} for t in (1, 2, 3)}
        budget = (state.whole_start_steps or 0) + config.whole.env_steps
    else:
        budget = config.baseline_env_steps
    _add_trained_thresholds(kwargs, state, (1, 2, 3))  # a baseline's: Task 1's handover, the task the fused run learns
    return replace(base, env=EnvConfig(env_id=CHAINED_ENV_ID, kwargs=kwargs), demos=demos, total_env_steps=budget,
                   single_policy=phase is Phase.BASELINE, seed=seed)


def _task_config(config: OrchestratorConfig, state: RunState, task: int, run_dir: Path, seed: int,
                 demos: str | None) -> TrainConfig:
    base = config.train
    kwargs = dict(base.env.kwargs)
    if state.pools.get(str(task)):  # inlined: the config reaches remote workers, files do not
        pool = InitialStatePool.load(resolved_path(run_dir, state.pools[str(task)]))
        kwargs["initial_state_pool"] = pool.to_dict()
    _add_trained_thresholds(kwargs, state, (task,))
    weights = reward_weights(config, state, task)  # this task's only: a one-task env refuses the others'
    kwargs.pop("reward_weights", None)
    if weights:
        kwargs["reward_weights"] = {str(task): weights}
    budget = config.plan(task).max_env_steps + base.batch_steps  # the stage machine's budget rule fires first
    train = replace(base, env=EnvConfig(env_id=TASK_ENV_IDS[task], kwargs=kwargs), demos=demos,
                    total_env_steps=budget, seed=seed)
    return train.with_demo_starts((task,)) if config.experiment == "fused" else train


def progress_target(train: TrainConfig, state: RunState, phase: Phase) -> tuple[str, dict]:
    """The env (id, kwargs) `phase`'s progress is judged on: its training env `train` at the
    tolerances in force now (a schedule may have tightened them since the phase began), without
    the reward weights, which change nothing an evaluation reads."""
    kwargs = {k: v for k, v in train.env.kwargs.items() if k != "reward_weights"}
    _add_trained_thresholds(kwargs, state, phase.tasks)
    return train.env.env_id, kwargs


def _add_trained_thresholds(kwargs: dict, state: RunState, tasks: tuple[int, ...]) -> None:
    """Put `tasks`' tolerances in this run (Task 1's handover, what schedules tightened) over the
    preset's into `kwargs` (a copy of the preset's env kwargs) as a new `thresholds` dict: the
    preset's own must not change."""
    tightened = state.trained_thresholds(tasks)
    if tightened:
        kwargs["thresholds"] = {**kwargs.get("thresholds", {}), **tightened}
