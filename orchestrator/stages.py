"""The paper's per-task stage machine, as pure logic over a stream of learner metrics.

GAIL -> (success rate >= gail_success) GAIL with a lowered discriminator learning rate plus env
reward -> (success rate >= rl_success) plus the per-step penalty -> (mean return and mean steps per
episode stop changing, by a windowed test) done, next task. A task also moves on when its budget
is spent. The success rate is the training window's (the paper's) or, with `switch_on`
"evaluation", the orchestrator's deterministic progress evaluation, whose success rate and steps
per episode then also feed the plateau test. Nothing here touches a learner: `observe` returns the `Switch` to apply, so every rule
is testable with synthetic metrics.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from .config import OrchestratorConfig, Schedule, TaskPlan
from .run_state import Phase

if TYPE_CHECKING:
    from ms_rcgrasp.rl.task_learner import TaskLearner


class Stage(str, Enum):
    GAIL = "gail"
    GAIL_RL = "gail+rl"
    RL_STEP = "rl+step"
    DONE = "done"


@dataclass(frozen=True)
class Metrics:
    """One update's view of a task: its env steps so far, its episode and success counts since the
    learner started (they restart from 0 with each phase and each resume), and the last-100-episode
    figures."""

    task_steps: int
    episodes: int
    success_rate: float
    mean_return: float
    mean_length: float
    successes: int = 0
    evaluation: Evaluated | None = None
    """the progress evaluation run after this update, if one was"""

    @classmethod
    def from_stats(cls, task_steps: int, stats: dict, evaluation: Evaluated | None = None) -> "Metrics":
        """From one update's learner stats (`LearnerNode`'s keys)."""
        return cls(task_steps=task_steps, episodes=int(stats.get("episodes", 0)),
                   success_rate=float(stats.get("episode/success_rate", 0.0)),
                   mean_return=float(stats.get("episode/return", 0.0)),
                   mean_length=float(stats.get("episode/length", 0.0)), successes=int(stats.get("successes", 0)),
                   evaluation=evaluation)


@dataclass(frozen=True)
class Evaluated:
    """A deterministic progress evaluation of the task: success rate and mean steps per episode."""

    success_rate: float
    mean_steps: float


@dataclass(frozen=True)
class Switch:
    task: int
    source: str
    target: str
    task_steps: int
    metric: str
    value: float
    threshold: float


@dataclass
class StageMachine:
    plan: TaskPlan
    stage: Stage = Stage.GAIL
    stage_start_steps: int = 0
    stage_start_episodes: int = 0
    points: list[tuple[float, float]] = field(default_factory=list)
    """(mean return, mean length) at each update of the current stage: the plateau test's input"""
    fired: list[int] = field(default_factory=list)
    """indices of `plan.schedules` already applied"""
    successes_at_fire: int = 0
    """the success count when the last schedule fired: `first_success` waits for one after it"""
    episodes_at_fire: int = 0
    """the episode count when the last schedule fired: `success_rate` counts episodes after it"""

    def observe(self, m: Metrics) -> Switch | None:
        """Feed one update's metrics; returns the switch it triggers, already applied to `stage`."""
        if self.stage is Stage.DONE:
            return None
        self._follow_counter_restart(m)
        if self.plan.switch_on == "window":
            self.points.append((m.mean_return, m.mean_length))
        elif m.evaluation is not None:
            self.points.append((m.evaluation.success_rate, m.evaluation.mean_steps))
        switch = self._rule(m)
        if switch is not None:
            self.stage = Stage(switch.target)
            self.stage_start_steps, self.stage_start_episodes, self.points = m.task_steps, m.episodes, []
        return switch

    def _rule(self, m: Metrics) -> Switch | None:
        p = self.plan
        if m.task_steps >= p.max_env_steps:
            return self._switch(Stage.DONE, m, "budget", m.task_steps, p.max_env_steps)
        if p.switch_on == "evaluation":
            enough, rate, metric = m.evaluation is not None, m.evaluation and m.evaluation.success_rate, "evaluation"
        else:
            enough, rate, metric = m.episodes - self.stage_start_episodes >= p.min_episodes, m.success_rate, "success_rate"
        if self.stage is Stage.GAIL and enough and rate >= p.gail_success:
            return self._switch(Stage.GAIL_RL, m, metric, rate, p.gail_success)
        in_stage = m.task_steps - self.stage_start_steps
        if self.stage is Stage.GAIL and p.gail_max_env_steps is not None and in_stage >= p.gail_max_env_steps:
            return self._switch(Stage.GAIL_RL, m, "stage budget", in_stage, p.gail_max_env_steps)
        if self.stage is Stage.GAIL_RL and enough and rate >= p.rl_success:
            return self._switch(Stage.RL_STEP, m, metric, rate, p.rl_success)
        if self.stage is Stage.GAIL_RL and p.rl_max_env_steps is not None and in_stage >= p.rl_max_env_steps:
            return self._switch(Stage.RL_STEP, m, "stage budget", in_stage, p.rl_max_env_steps)
        if self.stage is Stage.RL_STEP and self._plateau_floor_reached(rate):
            change = plateau_change(self.points, p.plateau_points)
            if change is not None and change <= p.plateau_tolerance:
                return self._switch(Stage.DONE, m, "plateau", change, p.plateau_tolerance)
        return None

    def _plateau_floor_reached(self, rate: float | None) -> bool:
        """Whether the plateau test may end the task: its success (None: not read this update) is at
        least `plateau_min_success`, where one is set."""
        floor = self.plan.plateau_min_success
        return floor is None or (rate is not None and rate >= floor)

    def _switch(self, target: Stage, m: Metrics, metric: str, value: float, threshold: float) -> Switch:
        return Switch(self.plan.task, self.stage.value, target.value, m.task_steps, metric, float(value), float(threshold))

    def due_schedules(self, m: Metrics) -> list[Schedule]:
        """Schedules that fire now (marked fired). They fire in the order listed, as the paper's
        lists read: one waits until those before it have fired, so Task 2's "harden the collision
        penalty when Task 2 succeeds" comes after "soften it after N steps", never before, and
        needs a success after the softening (a policy warm-started on the demos succeeds from the
        start, and a recent success rate above 0 would harden it again at once)."""
        self._follow_counter_restart(m)
        due = []
        for i, schedule in enumerate(self.plan.schedules):
            if i in self.fired:
                continue
            if not self._triggered(schedule, m):
                break
            self.fired.append(i)
            self.successes_at_fire, self.episodes_at_fire = m.successes, m.episodes
            due.append(schedule)
        return due

    def _triggered(self, schedule: Schedule, m: Metrics) -> bool:
        if schedule.when == "task_steps":
            return m.task_steps >= float(schedule.at)
        if schedule.when == "stage":
            return self.stage.value == schedule.at
        if self.plan.switch_on == "evaluation":  # the success triggers read what switches read, never a worker's word
            return m.evaluation is not None and _evaluation_triggers(schedule, m.evaluation)
        if schedule.when == "first_success":
            return m.successes > self.successes_at_fire
        return m.episodes - self.episodes_at_fire >= self.plan.min_episodes and m.success_rate >= float(schedule.at)

    def _follow_counter_restart(self, m: Metrics) -> None:
        """A run resumed from a checkpoint without the learner's episode counts (written before
        they were kept, or by hand) counts from 0 again: marks above its counts are from before
        it, so count from the restart."""
        if m.episodes < self.stage_start_episodes:
            self.stage_start_episodes = 0
        if m.successes < self.successes_at_fire:
            self.successes_at_fire = 0
        if m.episodes < self.episodes_at_fire:
            self.episodes_at_fire = 0

    def state(self) -> dict:
        return dict(stage=self.stage.value, stage_start_steps=self.stage_start_steps,
                    stage_start_episodes=self.stage_start_episodes, points=self.points, fired=self.fired,
                    successes_at_fire=self.successes_at_fire, episodes_at_fire=self.episodes_at_fire)

    @classmethod
    def from_state(cls, plan: TaskPlan, state: dict) -> "StageMachine":
        return cls(plan, Stage(state["stage"]), state["stage_start_steps"], state["stage_start_episodes"],
                   [tuple(p) for p in state["points"]], list(state["fired"]), state.get("successes_at_fire", 0),
                   state.get("episodes_at_fire", 0))


def _evaluation_triggers(schedule: Schedule, evaluation: Evaluated) -> bool:
    """A success trigger on a progress evaluation (each one is run after the last schedule fired):
    `first_success` on any success in it, `success_rate` on its rate."""
    if schedule.when == "first_success":
        return evaluation.success_rate > 0
    return evaluation.success_rate >= float(schedule.at)


def plateau_change(points: list[tuple[float, float]], window: int) -> float | None:
    """Largest relative change, over (mean return, mean length), between the means of the last
    `window` points and the `window` before them; None until there are 2 x `window` points.
    Changes are relative to the larger magnitude of the two means, floored at 1 (a return near 0
    should not make noise look like change)."""
    if len(points) < 2 * window:
        return None
    recent, before = np.asarray(points[-window:]), np.asarray(points[-2 * window:-window])
    a, b = recent.mean(0), before.mean(0)
    scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), 1.0)
    return float(np.max(np.abs(a - b) / scale))


def switch_row(switch: Switch, total_steps: int, phase: str) -> dict:
    return {**asdict(switch), "total_steps": total_steps, "phase": phase}


def apply_stage(stage: Stage, plan: TaskPlan, learner: TaskLearner, gail_lr: float) -> dict[str, float]:
    """What entering `stage` changes in its task's learner (reward mix, discriminator rate, critic,
    demo term); the env reward weights it sets, which the caller hands to the envs ({} for none)."""
    if stage is Stage.GAIL:
        learner.set_mix(env=0.0, gail=1.0)
    elif stage is Stage.GAIL_RL:
        learner.set_mix(env=1.0, gail=plan.rl_gail_weight)
        learner.set_gail_lr(gail_lr * plan.gail_lr_factor)
    elif stage is Stage.RL_STEP:
        learner.set_mix(env=1.0, gail=plan.step_gail_weight)
        learner.restart_critic()
        if not plan.step_demo_term:
            learner.end_demo_term()
        return {"step": plan.step_penalty}
    return {}


def apply_phase_mix(config: OrchestratorConfig, phase: Phase, learners: dict[int, TaskLearner]) -> None:
    """The reward mix of the phases without a stage machine: the whole motion (env reward, the
    next-task reward, its GAIL weight, learning rate factor and std ceiling) and the paper's baselines."""
    if phase is Phase.WHOLE:
        for learner in learners.values():
            learner.set_mix(env=1.0, gail=config.whole.gail_weight, next_task=config.whole.next_task_weight)
            learner.lr_factor = config.whole.lr_factor
            if config.whole.max_std is not None:  # a ceiling: at a resume it only clamps again
                learner.bound_exploration(max_std=config.whole.max_std)
    elif phase is Phase.BASELINE:
        gail = config.experiment == "gail-only"
        learners[1].set_mix(env=0.0 if gail else 1.0, gail=1.0 if gail else 0.0)
