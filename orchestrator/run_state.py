"""What a run has done so far, typed: the phases, the state a checkpoint carries besides the
learners and the stage machines, and a run directory read back (config, state, policies).

The checkpoint stores `RunState.to_dict()` (plain values, `weights_only`-loadable) with its
`version`; `RunState.from_dict` reads every version through `migrate`, so a run started by an
older commit resumes on a newer one, and a key nobody knows is an error rather than a silent loss.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from enum import StrEnum
from pathlib import Path

from ms_rcgrasp.rl.config import TrainConfig
from ms_rcgrasp.rl.policy import RecurrentPolicy

from . import checkpoints
from .config import OrchestratorConfig

RUN_STATE_VERSION = 2
"""1: the untyped dict of the first orchestrator (no `version` key); 2: this dataclass"""


class Phase(StrEnum):
    """One step of a run, in the order `FUSED_PHASES` / `BASELINE_PHASES` take them. A `str`, so a
    checkpoint, a progress record or a log line holds the same name it always did."""

    DEMOS = "demos"
    TASK1 = "task1"
    TASK2 = "task2"
    TASK3 = "task3"
    EVAL_BEFORE_WHOLE = "eval-before-whole"
    WHOLE = "whole"
    BASELINE = "baseline"
    EVAL = "eval"
    DONE = "done"

    @property
    def task(self) -> int | None:
        """the task a per-task phase trains (None for the others)"""
        return {Phase.TASK1: 1, Phase.TASK2: 2, Phase.TASK3: 3}.get(self)

    @property
    def tasks(self) -> tuple[int, ...]:
        """the policies the phase trains"""
        if self.task is not None:
            return (self.task,)
        return {Phase.WHOLE: (1, 2, 3), Phase.BASELINE: (1,)}.get(self, ())

    @property
    def trains(self) -> bool:
        return bool(self.tasks)


FUSED_PHASES = (Phase.DEMOS, Phase.TASK1, Phase.TASK2, Phase.TASK3, Phase.EVAL_BEFORE_WHOLE, Phase.WHOLE, Phase.EVAL,
                Phase.DONE)
BASELINE_PHASES = (Phase.DEMOS, Phase.BASELINE, Phase.EVAL, Phase.DONE)


@dataclass
class RunState:
    """A run's progress and bookkeeping; the env overrides (reward weights, tolerances) live here
    and only here, and reach the learner and its workers from it."""

    phase: Phase = Phase.DEMOS
    total_steps: int = 0
    """env steps counted against the budget: learners' batches, progress evaluations, pools"""
    launches: int = 0
    commits: list[str] = field(default_factory=list)
    """the source commit of every launch"""
    wall_s: float = 0.0
    """wall time up to the last checkpoint"""
    demos: str | None = None
    """the demo set's folder, relative to the run directory when inside it"""
    demo_mean_steps: float = 0.0
    switches: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    pools: dict[str, str | None] = field(default_factory=dict)
    """per task (as a string): its initial-state pool's file, None where the env's starts were kept"""
    reward_weights: dict[str, dict[str, float]] = field(default_factory=dict)
    """per task: the weights the schedules and stages changed (over the preset's)"""
    thresholds: dict[str, dict[str, float]] = field(default_factory=dict)
    """per task: its tolerances in this run (Task 1's `handover`, then what its precision schedules tightened)"""
    evaluation: dict | None = None
    evaluation_before_whole: dict | None = None
    learner_episodes: dict | None = None
    """the learner's episode window mid-phase (the stage rules read it), with its phase"""
    stats_bytes: int | None = None
    """the length of the learner's stats file at the checkpoint (lines after it are redone)"""
    progress: list[dict] = field(default_factory=list)
    """every progress evaluation's record"""
    progress_phase: str | None = None
    progress_clock: int = 0
    """env steps since the last progress evaluation"""
    eval_steps: int = 0
    pool_steps: int = 0
    curve_steps: int = 0
    """env steps of the baselines' progress evaluations: measured, outside their budget"""
    whole_start_steps: int | None = None
    """the task learners' env steps when the whole stage began (its budget counts from there)"""
    whole_best: dict | None = None
    """the whole stage's model selection: the best evaluation's score, env steps and staleness"""

    def to_dict(self) -> dict:
        return dict(checkpoints.plain(asdict(self)), version=RUN_STATE_VERSION)

    @classmethod
    def from_dict(cls, data: dict) -> "RunState":
        data = migrate(data)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"run state has keys this version does not know: {unknown} (a newer commit's run?)")
        try:
            return cls(**{**data, "phase": Phase(data.get("phase", Phase.DEMOS.value))})
        except ValueError as exc:
            raise ValueError(f"run state: {exc}") from None

    def trained_thresholds(self, tasks=(1, 2, 3)) -> dict[str, float]:
        """The tolerances the precision schedules set for `tasks`, merged for one chained env (a
        later task's value wins where two set the same one); {} without schedules."""
        return {k: v for t in tasks for k, v in self.thresholds.get(str(t), {}).items()}

    def evaluation_env_kwargs(self, train: TrainConfig) -> dict:
        """A run's chained evaluations judge the task it trained: on its object with its state
        (`TrainConfig.scene_kwargs`), at its tolerances (a schedule only tightens; Task 1's handover
        moves where Task 2 begins, not what a grasp is)."""
        thresholds = self.trained_thresholds()
        return {**train.scene_kwargs, **({"thresholds": thresholds} if thresholds else {})}


def migrate(data: dict) -> dict:
    """Any stored version's dict in this version's keys. Version 1 had no `version` key, lacked the
    keys added since (they take their defaults) and counted a missing `whole_start_steps` as
    "not started", which None now says."""
    data = dict(data)
    version = data.pop("version", 1)
    if not isinstance(version, int) or not 1 <= version <= RUN_STATE_VERSION:
        raise ValueError(f"run state version {version!r}: this commit reads versions 1 to {RUN_STATE_VERSION}")
    return data


def stored_path(run_dir: Path, path: str | Path) -> str:
    """How a path goes into the run's state: relative to the run directory when inside it (the
    directory can be moved or copied and still finds its demos and pools), absolute otherwise."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(run_dir.resolve()))
    except ValueError:
        return str(path)


def resolved_path(run_dir: Path, stored: str) -> Path:
    """A path from the run's state. Runs from before paths were stored this way kept them
    relative to the directory they were started from, which is tried when the run's own is not there."""
    path = Path(stored)
    if path.is_absolute():
        return path
    inside = run_dir / path
    return inside if inside.exists() or not path.exists() else path.resolve()


def read_run(run_dir: Path, trust: bool = False) -> tuple[OrchestratorConfig, dict | None]:
    """A run directory's config and checkpoint (None before the first one), from any working
    directory; a missing or broken one is a ValueError that names the file and touches nothing.
    `trust`: see `checkpoints.load`."""
    if not (run_dir / "config.json").is_file():
        raise ValueError(f"{run_dir} is not a run directory (no config.json)")
    return OrchestratorConfig.load(run_dir / "config.json"), checkpoints.load(run_dir, trust)


def learned_policies(run_dir: str | Path) -> tuple[OrchestratorConfig, RunState, dict[int, RecurrentPolicy]]:
    """A run's config, state and learned policies from its directory alone: evaluation needs no
    demo set, no pools and no Zenoh, so a run directory copied anywhere can be evaluated."""
    run_dir = Path(run_dir)
    config, data = read_run(run_dir)
    if data is None or not data["task_learners"]:
        raise ValueError(f"{run_dir} has no learned policies yet (no checkpoint with a task learner)")
    train = replace(config.train, single_policy=config.experiment != "fused")
    policies = {}
    for task, state in data["task_learners"].items():
        policies[task] = RecurrentPolicy(train.policy_for(task))
        policies[task].load_state_dict(state["policy"])
    return config, RunState.from_dict(data["state"]), policies
