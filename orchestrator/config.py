"""The curriculum's configuration: per-task stage thresholds, the paper's adaptive reward
schedules, the whole-motion stage, budgets and intervals. Presets are JSON files in
`orchestrator/presets/` (`smoke`, `quick`, `family`, `family-goal`, `family-centered`, `goal`, `goal-pools`, `goal-precision`, `paper`; a preset
may extend another, `config_files`) read into these dataclasses; unknown keys are errors, like the
training config they embed."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ms_rcgrasp.config_dicts import strict_from_dict
from ms_rcgrasp.rl.config import TrainConfig
from ms_rcgrasp.tasks.geometry import GraspThresholds, updated_thresholds

from .config_files import PRESETS, preset_path, read_config_file

EXPERIMENTS = ("fused", "gail-only", "rl-only")


@dataclass
class Schedule:
    """One change of the paper's adaptive reward design (reward `weights`, through
    `set_reward_weights`) or of a precision curriculum (grasp `thresholds`, through
    `set_thresholds`: a task trained to a tighter tolerance hands the next task states with
    margin), applied to the running envs when its trigger first holds for its task.

    Triggers: `task_steps` (the task has trained `at` env steps), `first_success` (the task's
    recent success rate is above 0), `stage` (the task is in stage `at`), `success_rate` (the
    task's success rate is at least `at` over `min_episodes` episodes since the schedule before
    it fired, so a tightening waits for the policy to master the tolerance before it). With the
    task's `switch_on` "evaluation" the two success triggers read its progress evaluations instead
    (a success in one; its rate), so that no worker's reported episodes change the rewards. A task's
    schedules fire in the order listed: each waits for the ones before it."""

    when: str
    weights: dict[str, float] = field(default_factory=dict)
    at: float | str | None = None
    note: str = ""
    thresholds: dict[str, float] = field(default_factory=dict)
    """`GraspThresholds` fields to lower (m, rad, N), never above the env's defaults: the run's
    evaluations judge it at these (`orchestrator.run.evaluation_env_kwargs`)"""

    def __post_init__(self):
        if self.when not in SCHEDULE_TRIGGERS:
            raise ValueError(f"schedule trigger must be one of {', '.join(SCHEDULE_TRIGGERS)}, got {self.when!r}")
        if not (self.weights or self.thresholds):
            raise ValueError(f"a {self.when} schedule changes nothing: give it weights or thresholds")
        try:  # a typo is an error when the preset loads, not when the schedule fires
            updated_thresholds(GraspThresholds(), **self.thresholds)
        except KeyError as exc:
            raise ValueError(f"schedule thresholds: {exc.args[0]}") from None
        defaults = asdict(GraspThresholds())
        looser = sorted(k for k, v in self.thresholds.items() if v > defaults[k])
        if looser:  # evaluations judge a run at its trained tolerances: never easier than the task's defaults
            raise ValueError(f"a schedule only tightens: {looser} above the defaults "
                             f"{ {k: defaults[k] for k in looser} }")


SCHEDULE_TRIGGERS = ("task_steps", "first_success", "stage", "success_rate")
HANDOVER_THRESHOLDS = ("axis_distance", "facing_angle", "roll_angle")
"""the tolerances only Task 1's success reads (`GraspThresholds`)"""
SWITCH_SOURCES = ("window", "evaluation")


@dataclass
class ProgressEvaluation:
    """Deterministic episodes on the evaluation seeds while the run trains (the policy's mean
    action, as the final evaluation acts): what the stage switches read when a task's
    `switch_on` is "evaluation" (the training window acts with the exploration noise and lags the
    policy), and the run's learning curve. Episodes that steer the run count in its env steps;
    those that only draw a baseline's curve do not (`docs/orchestrator.md`)."""

    every: int = 0
    """env steps a task (or the whole stage, or a baseline) trains between two evaluations; 0: off"""
    episodes: int = 20
    """episodes per evaluation, the first ones of the evaluation seed range (the same each time)"""

    def __post_init__(self):
        if self.every < 0 or self.episodes < 1:
            raise ValueError(f"progress evaluation needs every >= 0 and episodes >= 1, got {self.every}, {self.episodes}")


@dataclass
class TaskPlan:
    task: int
    gail_success: float = 0.3
    """GAIL -> GAIL + env reward when the success rate (last 100 episodes) reaches this"""
    rl_success: float = 0.7
    """GAIL + env reward -> + step penalty when the success rate reaches this"""
    rl_max_env_steps: int | None = None
    """GAIL + env reward -> + step penalty after this many steps in that stage even below
    `rl_success` (logged as 'stage budget'): a threshold the policy never reaches otherwise keeps
    the task in the stage for its whole budget, and the step stage that shortens the motion
    never comes; None keeps the paper's rule alone"""
    gail_max_env_steps: int | None = None
    """GAIL -> GAIL + env reward after this many steps in the GAIL stage even without the success
    rate (logged as 'stage budget'): from a few human-like demos GAIL alone may never succeed
    within a short budget; None keeps the paper's rule alone"""
    min_episodes: int = 20
    """success rates count only once this many episodes of the stage are in"""
    gail_lr_factor: float = 0.1
    """the discriminator's learning rate is multiplied by this when the env reward joins"""
    rl_gail_weight: float = 0.05
    """GAIL reward weight once the env reward joins (1.0 in the GAIL stage, env 0)"""
    step_penalty: float = -0.05
    """weight of the env's `step` term in the step-penalty stage (reward units per step, before
    env_scale): small enough that over a whole episode it stays below the failure penalty plus the
    success bonus, or ending an episode by a collision would beat succeeding late"""
    step_gail_weight: float = 0.0
    """GAIL reward weight in the step-penalty stage (0: the paper's "reinforcement learning only
    optimization"): GAIL pays every step, so kept on it outweighs the step penalty"""
    step_demo_term: bool = False
    """keep the DAPG demo term (`BCConfig.demo_loss_weight`) in the step-penalty stage. Off: it
    pulls the policy toward the operator's pace, which this stage is meant to improve on"""
    step_min_std: float | list[float] | None = None
    """floor on the policy's std, one for every action or a list with one per action (0: that
    action's std stays), set once when the step-penalty stage begins (None: off): BC fits the std
    to the operator's jitter and PPO moves it slowly, so without a floor a cloned policy barely
    explores shorter motions"""
    step_max_std: float | None = None
    """ceiling on the policy's std, set once when the step-penalty stage begins (None: off), so
    training episodes do not succeed by noise where the deterministic policy stops"""
    plateau_points: int = 4
    """the plateau test compares the means of the last two windows of this many updates"""
    plateau_tolerance: float = 0.05
    """relative change of mean return and of mean steps per episode below which they stopped changing"""
    plateau_min_success: float | None = None
    """the plateau test ends the task only at or above this success rate (the one the switches read;
    None: at any): with evaluations of 20 episodes a step from 80 to 85% reads as a plateau"""
    max_env_steps: int = 500_000
    """the task moves on when its stages have taken this many env steps (logged as 'budget')"""
    schedules: list[Schedule] = field(default_factory=list)
    handover: dict[str, float] = field(default_factory=dict)
    """Task 1's own success tolerances for the run (`HANDOVER_THRESHOLDS`, looser or tighter than
    the env's defaults): where Task 1 hands over to Task 2, whose axis reward closes an offset Task
    1 leaves. Every env of the run judges Task 1 at them (training, pools, evaluations); the
    grasp's own criterion (Task 3's success and the hold test) is unchanged (docs/learning.md)"""
    progress_every: int | None = None
    """env steps between this task's progress evaluations (None: `progress.every`): a task with
    short episodes evaluates cheaply, and its plateau test needs two evaluations in its step stage"""
    switch_on: str = "window"
    """what the success thresholds and the plateau test read: "window" (the last 100 training
    episodes, acted with exploration noise: the paper's rule) or "evaluation" (the run's progress
    evaluation of this task, deterministic, computed by the orchestrator; `ProgressEvaluation`):
    the plateau test then compares the evaluations' success rate and steps per episode"""

    def __post_init__(self):
        if self.handover and (self.task != 1 or not set(self.handover) <= set(HANDOVER_THRESHOLDS)):
            raise ValueError(f"task {self.task}: handover sets Task 1's own tolerances {HANDOVER_THRESHOLDS}, got "
                             f"{sorted(self.handover)} for task {self.task}")
        updated_thresholds(GraspThresholds(), **self.handover)  # finite and positive
        if self.switch_on not in SWITCH_SOURCES:
            raise ValueError(f"task {self.task}: switch_on must be one of {SWITCH_SOURCES}, got {self.switch_on!r}")
        if self.progress_every is not None and self.progress_every < 1:
            raise ValueError(f"task {self.task}: progress_every must be a positive number of env steps or null, "
                             f"got {self.progress_every}")
        if self.plateau_min_success is not None and not 0.0 <= self.plateau_min_success <= 1.0:
            raise ValueError(f"task {self.task}: plateau_min_success must be a success rate in [0, 1] or null, "
                             f"got {self.plateau_min_success}")
        if self.step_max_std is not None and not self.step_max_std > 0:
            raise ValueError(f"task {self.task}: step_max_std must be a positive std or null, got {self.step_max_std}")
        if self.step_min_std is None:
            return
        floors = self.step_min_std if isinstance(self.step_min_std, list) else [self.step_min_std]
        if not floors or min(floors) < 0 or max(floors) <= 0:
            raise ValueError(f"task {self.task}: step_min_std must be a positive std, a list of stds >= 0 (one "
                             f"above 0) or null, got {self.step_min_std}")


@dataclass
class WholeMotionPlan:
    """The paper's last stage: every task's policy trained on the chained motion with the next task's reward."""

    env_steps: int = 200_000
    next_task_weight: float = 1.0
    gail_weight: float = 0.0
    lr_factor: float = 1.0
    """the PPO learning rate of the stage, as a factor of `train.ppo.lr`: it fine-tunes three
    policies that already chain, which the tasks' rate can unlearn"""
    keep: str = "last"
    """the policies the stage ends with: "last", or "best", those whose progress evaluation held
    the most grasps (successes whose hold test carried the cup; the later of equal ones): model
    selection on the evaluation seeds, never the test seeds"""
    patience: int = 0
    """with progress evaluation: end the stage after this many evaluations in a row that did not
    beat the best one, keeping the best (`keep` "best" implied); 0: the stage runs its budget"""
    max_std: float | None = None
    """ceiling on every policy's std in the stage (None: off), as `TaskPlan.step_max_std`: the
    chain's training episodes then stray less from the deterministic ones it is judged on"""
    step_penalty: float = 0.0
    """every task's `step` reward weight in the stage (the paper: 0, the step penalty off; the
    tasks' step stages set theirs): without it only the discount asks the chain to hurry"""
    progress_every: int | None = None
    """env steps between the stage's progress evaluations (None: `progress.every`): its chained
    episodes with the hold test are the run's dearest, and with `keep` "last" only draw the curve"""
    progress_episodes: int | None = None
    """episodes per progress evaluation in the stage (None: `progress.episodes`): what its model
    selection reads, so more than a task's switch needs"""

    @property
    def selects_best(self) -> bool:
        return self.keep == "best" or self.patience > 0

    def __post_init__(self):
        if self.keep not in ("last", "best"):
            raise ValueError(f'whole: keep must be "last" or "best", got {self.keep!r}')
        if self.progress_episodes is not None and self.progress_episodes < 1:
            raise ValueError(f"whole: progress_episodes must be >= 1 or null, got {self.progress_episodes}")
        if self.max_std is not None and not self.max_std > 0:
            raise ValueError(f"whole: max_std must be a positive std or null, got {self.max_std}")
        if not self.step_penalty <= 0:
            raise ValueError(f"whole: step_penalty must be a penalty (<= 0), got {self.step_penalty}")
        if self.progress_every is not None and self.progress_every < 1:
            raise ValueError(f"whole: progress_every must be a positive number of env steps or null, got {self.progress_every}")


@dataclass
class OrchestratorConfig:
    preset: str = "quick"
    experiment: str = "fused"
    train: TrainConfig = field(default_factory=TrainConfig)
    tasks: list[TaskPlan] = field(default_factory=lambda: [TaskPlan(1), TaskPlan(2), TaskPlan(3)])
    whole: WholeMotionPlan = field(default_factory=WholeMotionPlan)
    baseline_env_steps: int = 500_000
    """budget of the gail-only and rl-only experiments (one policy, the undivided motion)"""
    demo_episodes: int = 50
    demo_seed: int = 0
    demo_pointcloud_every: int | None = None
    """the demo recording's point-cloud interval (`TeleopConfig.pointcloud_every`; None: the
    client's default; 0: no clouds or pose estimates, which no training reads)"""
    pool_episodes: int = 48
    """rollouts of the learned previous-task policies that make the next task's initial states"""
    min_pool_states: int = 8
    workers: int = 2
    metrics_every: int = 20_000
    checkpoint_every: int = 20_000
    eval_episodes: int = 100
    eval_before_whole_episodes: int | None = None
    """chained evaluation of the per-task policies before the whole-motion stage (fused runs), on
    the first seeds of the final evaluation; None: `eval_episodes`, 0: skipped"""
    progress: ProgressEvaluation = field(default_factory=ProgressEvaluation)

    def __post_init__(self):
        if self.demo_pointcloud_every is not None and self.demo_pointcloud_every < 0:
            raise ValueError(f"demo_pointcloud_every must be >= 0 steps or null, got {self.demo_pointcloud_every}")
        if self.experiment not in EXPERIMENTS:
            raise ValueError(f"experiment must be one of {EXPERIMENTS}, got {self.experiment!r}")
        if sorted(p.task for p in self.tasks) != [1, 2, 3]:
            raise ValueError(f"the curriculum needs one plan per task 1, 2, 3, got {[p.task for p in self.tasks]}")
        actions = self.train.policy.action_dim
        evaluated = [p.task for p in self.tasks if p.switch_on == "evaluation"]
        if (evaluated or self.whole.selects_best) and not self.progress.every:
            raise ValueError(f"tasks {evaluated} switch on the progress evaluation (or the whole stage keeps its best) but "
                             "progress.every is 0: give it an interval in env steps")
        for p in self.tasks:
            if isinstance(p.step_min_std, list) and len(p.step_min_std) != actions:
                raise ValueError(f"task {p.task}: step_min_std lists {len(p.step_min_std)} stds for {actions} actions")

    def progress_every(self, phase_is_whole: bool, task: int | None = None) -> int:
        """The progress evaluation's interval in a phase (0: off): the whole stage's, `task`'s own
        in its phase, else `progress.every`."""
        own = self.whole.progress_every if phase_is_whole else (self.plan(task).progress_every if task else None)
        return own if self.progress.every and own is not None else self.progress.every

    def progress_episodes(self, phase_is_whole: bool) -> int:
        """Episodes per progress evaluation in a phase: the whole stage's own, else `progress.episodes`."""
        own = self.whole.progress_episodes if phase_is_whole else None
        return self.progress.episodes if own is None else own

    @property
    def before_whole_episodes(self) -> int:
        return self.eval_episodes if self.eval_before_whole_episodes is None else self.eval_before_whole_episodes

    def handover(self) -> dict[str, dict[str, float]]:
        """A new run's tolerances per task (as the run state keys them): Task 1's `handover`."""
        return {str(p.task): dict(p.handover) for p in self.tasks if p.handover}

    def plan(self, task: int) -> TaskPlan:
        return next(p for p in self.tasks if p.task == task)

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)

    @classmethod
    def from_dict(cls, data: dict) -> "OrchestratorConfig":
        return strict_from_dict(cls, data, "orchestrator config")

    @classmethod
    def load(cls, path: str | Path) -> "OrchestratorConfig":
        """A config file, its `extends` chain resolved (`config_files`)."""
        return cls.from_dict(read_config_file(path))

    def overridden(self, experiment: str | None = None, policy_variant: str | None = None,
                   seed: int | None = None) -> "OrchestratorConfig":
        """A copy with the command line's choices (None: keep this config's), validated as a file would be."""
        data = json.loads(self.to_json())
        data["experiment"] = experiment or data["experiment"]
        data["train"]["policy_variant"] = policy_variant or data["train"]["policy_variant"]
        data["train"]["seed"] = data["train"]["seed"] if seed is None else seed
        return OrchestratorConfig.from_dict(data)

    @classmethod
    def preset_config(cls, name: str) -> "OrchestratorConfig":
        path = preset_path(name)
        if not path.is_file():
            known = sorted(p.stem for p in PRESETS.glob("*.json"))
            raise ValueError(f"unknown preset {name!r} (known: {known})")
        return cls.load(path)
