"""The orchestrator: demonstrations -> Task 1 -> Task 2 -> Task 3 -> whole motion -> evaluation.

One run directory holds everything: `config.json`, `checkpoint.pt` (resume from it), `metrics.csv`,
`switches.jsonl`, `tensorboard/`, `pools/`, the plots and `report.md`. The learner runs in this
process on one Zenoh session that stays up across phases; the local workers are spawned once
and re-read the run config at each phase change (a `stop` with `restart`), so workers started by
hand elsewhere (`python -m workers.rollout --connect ... --run NAME`) follow the curriculum too.

Per task the stage machine (`stages.py`) decides when GAIL gets the env reward and a lowered
discriminator learning rate, when RL alone with the per-step penalty takes over (GAIL and the
demo term off, as the paper's last stage), and when the task is done; the
paper's adaptive reward schedules (`config.Schedule`) change reward weights on the running envs.
A checkpoint (every task learner's full state, the stage machines, counters, RNG states) is
written atomically every `checkpoint_every` env steps and at every phase end; `--resume`
continues from it in the same phase and stage.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import replace
from multiprocessing.process import BaseProcess
from pathlib import Path

import torch
from tqdm import tqdm

from ms_rcgrasp.rl.config import EnvConfig, TrainConfig
from ms_rcgrasp.rl.evaluation import SeededEvaluation, evaluate
from ms_rcgrasp.rl.learner import Learner
from ms_rcgrasp.rl.policy import RecurrentPolicy
from ms_rcgrasp.rl.task_learner import TaskLearner
from ms_rcgrasp.rl.variants import variant_label
from ms_rcgrasp.tasks import CHAINED_ENV_ID, TASK_ENV_IDS
from ms_rcgrasp.tasks.initial_states import InitialStatePool
from ms_rcgrasp.demos.dataset import DemoSet, set_aside_unreadable
from ms_rcgrasp.teleop.record import record_demos
from ms_rcgrasp.transport import RunSecurity, free_loopback_endpoint, open_session
from workers.launcher import start_worker, stop_processes
from workers.learner import STATS_FILE, LearnerNode, LearnerNodeConfig

from . import checkpoints
from .config import OrchestratorConfig, Schedule
from .pools import end_states
from .provenance import commits_label, source_commit
from .reporting import MetricsLog, learning_curve, plot, plot_curves, write_report
from .stages import Evaluated, Metrics, Stage, StageMachine, switch_row

log = logging.getLogger("rcgrasp.orchestrator")
FUSED_PHASES = ("demos", "task1", "task2", "task3", "eval-before-whole", "whole", "eval", "done")
BASELINE_PHASES = ("demos", "baseline", "eval", "done")
RUN_NAME = "orchestrator"
"""the Zenoh run name of every phase (remote workers: `python -m workers.rollout --run orchestrator`)"""


def read_run(run_dir: Path, trust: bool = False) -> tuple[OrchestratorConfig, dict | None]:
    """A run directory's config and checkpoint (None before the first one), from any working
    directory; a missing or broken one is a ValueError that names the file and touches nothing.
    `trust`: see `checkpoints.load`."""
    if not (run_dir / "config.json").is_file():
        raise ValueError(f"{run_dir} is not a run directory (no config.json)")
    return OrchestratorConfig.load(run_dir / "config.json"), checkpoints.load(run_dir, trust)


def learned_policies(run_dir: str | Path) -> tuple[OrchestratorConfig, dict, dict[int, RecurrentPolicy]]:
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
    return config, data["state"], policies


def trained_thresholds(state: dict, tasks=(1, 2, 3)) -> dict[str, float]:
    """The tolerances a run's precision schedules set for `tasks`, merged for one chained env (a
    later task's value wins where two set the same one); {} without schedules."""
    return {k: v for t in tasks for k, v in state.get("thresholds", {}).get(str(t), {}).items()}


def evaluation_env_kwargs(state: dict) -> dict:
    """A run's chained evaluations judge the task it trained: at its tightened tolerances (a
    schedule only tightens, so this is never easier than the defaults), handing over between the
    tasks where its policies learned to."""
    thresholds = trained_thresholds(state)
    return {"thresholds": thresholds} if thresholds else {}


class Orchestrator:
    def __init__(self, config: OrchestratorConfig, run_dir: str | Path, demos: str | Path | None = None,
                 listen: str | None = None, workers: int | None = None, security: RunSecurity = RunSecurity()):
        self.config, self.run_dir, self.security = config, Path(run_dir), security
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.listen = listen or free_loopback_endpoint()
        self.n_workers = config.workers if workers is None else workers
        self.phases = FUSED_PHASES if config.experiment == "fused" else BASELINE_PHASES
        self.state: dict = dict(phase="demos", total_steps=0, launches=0, switches=[], notes=[], pools={},
                                reward_weights={}, thresholds={}, demos=self._stored(demos) if demos else None,
                                evaluation=None, evaluation_before_whole=None, commits=[], wall_s=0.0,
                                learner_episodes=None, stats_bytes=None, progress=[], progress_clock=0,
                                eval_steps=0, pool_steps=0, curve_steps=0, whole_best=None)
        self.machines = {p.task: StageMachine(p) for p in config.tasks}
        self.task_learners: dict[int, TaskLearner] = {}
        self.next_checkpoint = config.checkpoint_every
        self.node: LearnerNode | None = None
        self.workers: list[BaseProcess] = []
        """the rollout worker processes this run spawned (`--workers`)"""
        self.progress_env: SeededEvaluation | None = None
        """the current phase's progress-evaluation env (`ProgressEvaluation`), kept across its evaluations"""
        self.best_policies: dict[int, dict] | None = None
        """the whole stage's best evaluated policies (`WholeMotionPlan.patience`), restored at its end"""
        self._wall_mark = time.monotonic()
        """when the wall time last went into `state["wall_s"]` (at each checkpoint)"""
        (self.run_dir / "config.json").write_text(config.to_json())

    # ------------------------------------------------------------------ paths
    def _stored(self, path: str | Path) -> str:
        """How a path goes into the run's state: relative to the run directory when inside it (the
        directory can be moved or copied and still finds its demos and pools), absolute otherwise."""
        path = Path(path).resolve()
        try:
            return str(path.relative_to(self.run_dir.resolve()))
        except ValueError:
            return str(path)

    def _path(self, stored: str) -> Path:
        """A path from the run's state. Runs from before paths were stored this way kept them
        relative to the directory they were started from, which is tried when the run's own is not there."""
        path = Path(stored)
        if path.is_absolute():
            return path
        inside = self.run_dir / path
        return inside if inside.exists() or not path.exists() else path.resolve()

    @property
    def demos_path(self) -> str | None:
        return str(self._path(self.state["demos"])) if self.state["demos"] else None

    # ------------------------------------------------------------------ checkpoints
    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / checkpoints.CHECKPOINT

    def save_checkpoint(self) -> None:
        """Atomic (`checkpoints.save`): a kill mid-write leaves the previous one intact.
        The run's wall time counts up to here: after a kill, the time since the last checkpoint
        is lost with its work, and the redone work counts once."""
        now = time.monotonic()
        self.state["wall_s"] += now - self._wall_mark
        self._wall_mark = now
        # mid-phase, the learner's episode window; at a phase's end the next phase counts anew
        self.state["learner_episodes"] = dict(phase=self.state["phase"], **self.node.learner.episode_state()) if self.node else None
        self.state["stats_bytes"] = self.stats_path.stat().st_size if self.stats_path.exists() else 0
        data = dict(state=checkpoints.plain(self.state),
                    machines={t: checkpoints.plain(m.state()) for t, m in self.machines.items()},
                    task_learners={t: tl.state_dict() for t, tl in self.task_learners.items()},
                    best_policies=self.best_policies, rng=checkpoints.rng_state())
        checkpoints.save(self.run_dir, data)
        log.info("checkpoint at %d env steps (%s)", self.state["total_steps"], self.state["phase"])

    @property
    def stats_path(self) -> Path:
        """the learner's per-update stats (`LearnerNode` appends one line per update)"""
        return self.run_dir / STATS_FILE

    def _truncate_stats(self) -> None:
        """Drop the stats lines written after the checkpoint: that work is redone, and its lines
        would otherwise appear twice. A checkpoint older than this rule (None) leaves the file."""
        keep = self.state["stats_bytes"]
        if keep is not None and self.stats_path.exists() and self.stats_path.stat().st_size > keep:
            os.truncate(self.stats_path, keep)

    @classmethod
    def resume(cls, run_dir: str | Path, trust_checkpoint: bool = False, **kwargs) -> "Orchestrator":
        run_dir = Path(run_dir)
        config, data = read_run(run_dir, trust_checkpoint)
        orchestrator = cls(config, run_dir, **kwargs)
        if data is None:
            log.info("%s has no checkpoint yet: starting from the beginning", run_dir)
            return orchestrator
        orchestrator.state = {**orchestrator.state, **data["state"]}  # keys newer than the checkpoint at their start values
        demos = orchestrator.demos_path
        if demos and config.experiment != "rl-only" and not Path(demos).is_dir():
            raise ValueError(f"{run_dir}: its demo set {demos} is not there; put the set back (or copy it into the "
                             f"run directory as demos/) to resume; evaluating needs no demos")
        orchestrator.machines = {t: StageMachine.from_state(config.plan(t), s) for t, s in data["machines"].items()}
        for task, state in data["task_learners"].items():
            orchestrator.task_learners[task] = orchestrator._new_task_learner(task)
            orchestrator.task_learners[task].load_state_dict(state)
        orchestrator.best_policies = data.get("best_policies")
        checkpoints.set_rng_state(data["rng"])
        total = orchestrator.state["total_steps"]
        orchestrator.next_checkpoint = (total // config.checkpoint_every + 1) * config.checkpoint_every
        log.info("resuming %s at %d env steps, phase %s, stages %s", run_dir, total, orchestrator.state["phase"],
                 {t: m.stage.value for t, m in orchestrator.machines.items()})
        return orchestrator

    # ------------------------------------------------------------------ the run
    def run(self) -> Path:
        # the learner lives in this process: one thread, as the launcher gives it, or its BLAS/OpenMP
        # pools spin against the two workers' (updates took 10-50 s instead of 3-5 on 2 cores)
        torch.set_num_threads(self.config.train.torch_threads)
        self.state["launches"] += 1
        self.state["commits"].append(source_commit())
        self._log_launch()
        self._wall_mark = time.monotonic()
        self.metrics = MetricsLog(self.run_dir, self.config.metrics_every)
        self.metrics.truncate(self.state["total_steps"])  # rows, stats and switches after the checkpoint are redone
        self._truncate_stats()
        (self.run_dir / "switches.jsonl").write_text("".join(json.dumps(row) + "\n" for row in self.state["switches"]))
        session = open_session(self.security.learner([self.listen]))
        self.workers = []
        try:
            for phase in self.phases[self.phases.index(self.state["phase"]):]:
                self.state["phase"] = phase
                if phase in ("task1", "task2", "task3", "whole", "baseline") and not self.workers:
                    local = self.listen.replace("0.0.0.0", "127.0.0.1")
                    self.workers = [start_worker(RUN_NAME, local, f"worker-{i}", self.security) for i in range(self.n_workers)]
                self._dispatch(phase, session)
        finally:
            stop_processes(self.workers)
            session.close()
            self.metrics.close()
            self._close_progress_env()
        return self.run_dir / "report.md"

    @property
    def launches_path(self) -> Path:
        """one line per launch, written when it starts: a launch killed before its first
        checkpoint still counts (the checkpoint's counter would forget it)"""
        return self.run_dir / "launches.jsonl"

    def _log_launch(self) -> None:
        with open(self.launches_path, "a") as f:
            f.write(json.dumps({"commit": self.state["commits"][-1], "phase": self.state["phase"],
                                "total_steps": self.state["total_steps"], "time": time.time()}) + "\n")

    def launch_count(self) -> int:
        if not self.launches_path.exists():
            return self.state["launches"]
        return sum(1 for line in self.launches_path.read_text().splitlines() if line.strip())

    def _dispatch(self, phase: str, session) -> None:
        if phase == "demos":
            self._demos()
        elif phase.startswith("task"):
            self._train(phase, (int(phase[-1]),), session)
            if int(phase[-1]) < 3:
                self._pool(int(phase[-1]))
        elif phase in ("whole", "baseline"):
            self._train(phase, (1, 2, 3) if phase == "whole" else (1,), session)
        elif phase == "eval-before-whole":
            self._evaluate_before_whole()
        elif phase == "eval":
            self._evaluate()
        elif phase == "done":
            self._report()
            return
        self.state["phase"] = self.phases[self.phases.index(phase) + 1]
        self.save_checkpoint()

    # ------------------------------------------------------------------ phases
    def _demos(self) -> None:
        if self.state["demos"] is None:
            folder = self.run_dir / "demos"
            # a run killed while recording resumes after its last complete episode (env seeds go on
            # from there; the operator's noise stream starts anew, so those episodes differ from an
            # uninterrupted run's)
            have = set_aside_unreadable(folder)
            missing = self.config.demo_episodes - have
            if missing > 0:
                log.info("recording %d demonstrations with the scripted operator -> %s%s", missing, folder,
                         f" ({have} recorded before the restart)" if have else "")
                record_demos(folder, episodes=missing, seed=self.config.demo_seed + have,
                             endpoint=free_loopback_endpoint(), parallel=max(1, self.n_workers))
            self.state["demos"] = self._stored(folder)
        demos = DemoSet(self.demos_path)
        demos.require_grasp()  # a set given for another grasp fails here, not in phase 1
        summary = demos.summary()
        self.state["demo_mean_steps"] = summary["mean_episode_steps"]
        self._note(f"demos: {summary['successful']} successful of {summary['episodes']} in {self.state['demos']}, "
                   f"{summary['mean_episode_steps']:.0f} steps per successful episode")

    def _new_task_learner(self, task: int) -> TaskLearner:
        config = replace(self.config.train, demos=self.demos_path, single_policy=self.config.experiment != "fused")
        if self.config.experiment == "fused":
            return Learner(config.with_demo_starts((task,)), (task,)).task_learners[task]
        # the paper's baselines: GAIL alone from the demos, RL alone without them; a single policy
        # would otherwise be cloned on whole episodes, more than the fused run clones (Task 3 only)
        config = replace(config, bc=replace(config.bc, steps=0))
        if self.config.experiment == "rl-only":
            config = replace(config, demos=None)
        return Learner(config, (task,)).task_learners[task]

    def _phase_config(self, phase: str) -> TrainConfig:
        base = self.config.train
        if phase.startswith("task"):
            task = int(phase[-1])
            kwargs = dict(base.env.kwargs)
            if self.state["pools"].get(str(task)):  # inlined: the config reaches remote workers, files do not
                pool = InitialStatePool.load(self._path(self.state["pools"][str(task)]))
                kwargs["initial_state_pool"] = {"qpos": pool.qpos.tolist(), "cup_pose": pool.cup_pose.tolist()}
            self._add_trained_thresholds(kwargs, (task,))
            weights = self._reward_weights(task)  # this task's only: a one-task env refuses the others'
            kwargs.pop("reward_weights", None)
            if weights:
                kwargs["reward_weights"] = {str(task): weights}
            env = EnvConfig(env_id=TASK_ENV_IDS[task], kwargs=kwargs)
            budget = self.config.plan(task).max_env_steps + base.batch_steps  # the stage machine's budget rule fires first
            config = replace(base, env=env, demos=self.demos_path, total_env_steps=budget,
                             seed=base.seed + 7919 * self.state["launches"])
            return config.with_demo_starts((task,)) if self.config.experiment == "fused" else config
        budget = self._whole_base() + self.config.whole.env_steps if phase == "whole" else self.config.baseline_env_steps
        kwargs = dict(base.env.kwargs)
        if phase == "whole":  # the paper: step penalty off, next-task reward on, all three policies
            kwargs["reward_weights"] = {str(t): {**self._reward_weights(t), "step": 0.0} for t in (1, 2, 3)}
            self._add_trained_thresholds(kwargs, (1, 2, 3))
        return replace(base, env=EnvConfig(env_id=CHAINED_ENV_ID, kwargs=kwargs), demos=self.demos_path,
                       total_env_steps=budget, single_policy=phase == "baseline",
                       seed=base.seed + 7919 * self.state["launches"])

    def _add_trained_thresholds(self, kwargs: dict, tasks: tuple[int, ...]) -> None:
        """Put `tasks`' tightened tolerances over the preset's into `kwargs` (a copy of the
        preset's env kwargs) as a new `thresholds` dict: the preset's own must not change."""
        tightened = trained_thresholds(self.state, tasks)
        if tightened:
            kwargs["thresholds"] = {**kwargs.get("thresholds", {}), **tightened}

    def _whole_base(self) -> int:
        if "whole_start_steps" not in self.state:
            self.state["whole_start_steps"] = sum(tl.env_steps for tl in self.task_learners.values())
        return self.state["whole_start_steps"]

    def _train(self, phase: str, tasks: tuple[int, ...], session) -> None:
        config = self._phase_config(phase)
        for task in tasks:
            if task not in self.task_learners:
                self.task_learners[task] = self._new_task_learner(task)
                if phase.startswith("task"):
                    self._apply_stage(task, self.machines[task].stage, node=None)
        if phase == "whole":
            for task in tasks:
                self.task_learners[task].set_mix(env=1.0, gail=self.config.whole.gail_weight,
                                                 next_task=self.config.whole.next_task_weight)
                self.task_learners[task].lr_factor = self.config.whole.lr_factor
        elif phase == "baseline":
            gail = self.config.experiment == "gail-only"
            self.task_learners[1].set_mix(env=0.0 if gail else 1.0, gail=1.0 if gail else 0.0)
        learner = Learner(config, tasks, task_learners=self.task_learners)
        saved = self.state["learner_episodes"]
        if saved and saved["phase"] == phase:
            learner.load_episode_state(saved)
        if self.state.get("progress_phase") != phase:  # a new phase, not a resume inside it
            self.state["progress_phase"], self.state["progress_clock"] = phase, 0
        node_config = LearnerNodeConfig(run=RUN_NAME, zenoh=self.security.learner([self.listen]),
                                        out=str(self.run_dir), log_updates=False)
        self.node = LearnerNode(config, node_config, learner=learner, session=session)
        if phase == "whole" and self.config.whole.patience and self.state["whole_best"] is None:
            self._whole_start_evaluation()
        if learner.done:
            log.info("%s: budget already learned", phase)
        total = config.total_env_steps - learner.env_steps
        with tqdm(total=max(total, 0), desc=phase, unit="step", dynamic_ncols=True) as bar:
            self._bar = bar
            try:
                more = any(p.startswith(("task", "whole")) for p in self.phases[self.phases.index(phase) + 1:])
                self.node.run(on_update=lambda task, stats: self._on_update(phase, task, stats), restart_workers=more,
                              local_workers=self.workers)
            finally:
                self.node.close()
                self.node = None
        self._close_progress_env()
        if phase == "whole" and self.best_policies is not None:
            self._keep_best_policies()

    def _on_update(self, phase: str, task: int, stats: dict) -> None:
        self.state["total_steps"] += self.config.train.batch_steps
        self.state["progress_clock"] += self.config.train.batch_steps
        tl = self.task_learners[task]
        evaluated = self._progress_evaluation(phase, task) if self._progress_due() else None
        m = Metrics(task_steps=tl.env_steps, episodes=int(stats.get("episodes", 0)),
                    success_rate=float(stats.get("episode/success_rate", 0.0)),
                    mean_return=float(stats.get("episode/return", 0.0)), mean_length=float(stats.get("episode/length", 0.0)),
                    successes=int(stats.get("successes", 0)), evaluation=evaluated)
        stage_label = self.machines[task].stage.value if phase.startswith("task") else (
            "whole" if phase == "whole" else self.config.experiment)
        switched = self._task_rules(phase, task, m) if phase.startswith("task") else False
        # a row at every switch, under the stage that just ended, so each stage's curve has its end point
        self.metrics.record(self.state["total_steps"], phase, task, stage_label, tl.env_steps, stats, force=switched)
        self._bar.update(self.config.train.batch_steps)
        self._bar.set_postfix(task=task, stage=stage_label, success=f"{m.success_rate:.2f}", ret=f"{m.mean_return:.1f}")
        if self.state["total_steps"] >= self.next_checkpoint:
            self.next_checkpoint += self.config.checkpoint_every
            self.save_checkpoint()

    # ------------------------------------------------------------------ progress evaluation
    def _progress_due(self) -> bool:
        every = self.config.progress.every
        return bool(every) and self.state["progress_clock"] >= every

    def _progress_evaluation(self, phase: str, task: int) -> Evaluated:
        """Deterministic episodes of the phase's policies on the first evaluation seeds: a task
        phase on its own env and starts (what its stage switches read), the whole stage and the
        baselines on the chained env with the hold test (the run's learning curve). Steps that
        steer the run count in its env steps; a baseline's only draw its curve."""
        self.state["progress_clock"] = 0
        env_id, kwargs = self._progress_target(phase)
        if self.progress_env is None or (self.progress_env.env_id, self.progress_env.env_kwargs) != (env_id, kwargs):
            self._close_progress_env()
            self.progress_env = SeededEvaluation(env_id, kwargs)
        tasks = (task,) if phase.startswith("task") else tuple(self.task_learners)
        policies = {t: self.task_learners[t].policy for t in tasks}
        e = self.progress_env(policies, self.config.progress.episodes, single_policy=phase == "baseline")
        counted = phase != "baseline"
        self._count_steps(e["env_steps"], "eval_steps" if counted else "curve_steps", counted)
        record = dict(phase=phase, task=task, env=env_id, total_steps=self.state["total_steps"],
                      task_steps=self.task_learners[task].env_steps, episodes=e["episodes"],
                      success_rate=e["success_rate"], mean_steps=e["mean_steps"], hold_rate=e["hold_rate"],
                      held=e["held"], env_steps=e["env_steps"], counted=counted)
        self.state["progress"].append(record)
        with open(self.run_dir / "progress.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")
        held = f", hold {e['hold_rate']:.0%}" if e["hold_rate"] is not None else ""
        tqdm.write(f"[orchestrator] {phase} progress at {record['total_steps']} env steps: {e['success_rate']:.0%} of "
                   f"{e['episodes']} deterministic episodes in {e['mean_steps']:.1f} steps{held}")
        if phase == "whole" and self.config.whole.patience:
            self._track_best(record)
        return Evaluated(e["success_rate"], e["mean_steps"])

    def _progress_target(self, phase: str) -> tuple[str, dict]:
        """The env (id, kwargs) a phase's progress is judged on: its training env without the
        reward weights, which change nothing an evaluation reads."""
        env = self._phase_config(phase).env
        return env.env_id, {k: v for k, v in env.kwargs.items() if k != "reward_weights"}

    def _close_progress_env(self) -> None:
        if self.progress_env is not None:
            self.progress_env.close()
            self.progress_env = None

    def _count_steps(self, steps: int, counter: str, in_budget: bool = True) -> None:
        """Env steps the run took outside its learners' batches (evaluations, pools)."""
        self.state[counter] = self.state.get(counter, 0) + steps
        if in_budget:
            self.state["total_steps"] += steps

    def _track_best(self, record: dict) -> None:
        """The whole stage's model selection: the policies whose evaluation held the most grasps;
        `patience` evaluations in a row without beating them end the stage."""
        score = record["held"] / record["episodes"]
        best = self.state["whole_best"]
        if best is None or score > best["score"]:
            self.state["whole_best"] = dict(score=score, total_steps=record["total_steps"], stale=0)
            self.best_policies = {t: {k: v.clone() for k, v in tl.policy.state_dict().items()}
                                  for t, tl in self.task_learners.items()}
            return
        best["stale"] += 1
        if best["stale"] >= self.config.whole.patience and self.node is not None:
            self._note(f"whole stage: {best['stale']} evaluations without beating {best['score']:.0%} held grasps "
                       f"(at {best['total_steps']} env steps): the stage ends")
            self.node.stop()

    def _whole_start_evaluation(self) -> None:
        """The per-task policies chained, before the whole stage moves them: the first candidate
        of its model selection (and, without a separate before-whole evaluation, that one)."""
        self._progress_evaluation("whole", 3)
        if self.state["evaluation_before_whole"] is None:
            record = self.state["progress"][-1]
            self.state["evaluation_before_whole"] = dict(record, note="the whole stage's first progress evaluation")

    def _keep_best_policies(self) -> None:
        best = self.state["whole_best"]
        for t, state in self.best_policies.items():
            self.task_learners[t].policy.load_state_dict(state)
        self._note(f"whole stage: kept the policies of {best['total_steps']} env steps ({best['score']:.0%} of the "
                   f"progress evaluation's episodes held)")

    def _task_rules(self, phase: str, task: int, m: Metrics) -> bool:
        """Schedules and the stage machine for one update; True if the stage switched."""
        machine = self.machines[task]
        for schedule in machine.due_schedules(m):
            self._apply_schedule(task, schedule, m)
        switch = machine.observe(m)
        if switch is None:
            return False
        row = switch_row(switch, self.state["total_steps"], phase)
        self.state["switches"].append(row)
        with open(self.run_dir / "switches.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
        tqdm.write(f"[orchestrator] task {task}: {switch.source} -> {switch.target} at {switch.task_steps} task steps "
                   f"({switch.metric} {switch.value:.3f} vs {switch.threshold:.3f})")
        self._apply_stage(task, machine.stage, self.node)
        plan = self.config.plan(task)
        if machine.stage is Stage.RL_STEP and plan.step_min_std is not None:  # once, here: not again at a resume
            std = self.task_learners[task].widen_exploration(plan.step_min_std)
            self._note(f"task {task} at {m.task_steps} steps: policy std raised to at least {plan.step_min_std} "
                       f"(mean {std:.3f}) for the step-penalty stage")
        for schedule in machine.due_schedules(m):  # `stage` schedules of the new stage
            self._apply_schedule(task, schedule, m)
        return True

    def _apply_schedule(self, task: int, schedule: Schedule, m: Metrics) -> None:
        if schedule.weights:
            self._set_reward_weights(task, schedule.weights)
        if schedule.thresholds:
            self.state["thresholds"].setdefault(str(task), {}).update(schedule.thresholds)
            if self.node is not None:
                self.node.set_thresholds(**schedule.thresholds)
        changes = {k: v for k, v in dict(weights=schedule.weights, thresholds=schedule.thresholds).items() if v}
        self._note(f"task {task} at {m.task_steps} steps: {schedule.when} schedule {changes} {schedule.note}".rstrip())

    def _apply_stage(self, task: int, stage: Stage, node: LearnerNode | None) -> None:
        plan, tl = self.config.plan(task), self.task_learners[task]
        if stage is Stage.GAIL:
            tl.set_mix(env=0.0, gail=1.0)
        elif stage is Stage.GAIL_RL:
            tl.set_mix(env=1.0, gail=plan.rl_gail_weight)
            tl.set_gail_lr(self.config.train.gail.lr * plan.gail_lr_factor)
        elif stage is Stage.RL_STEP:
            self._set_reward_weights(task, {"step": plan.step_penalty})
            tl.set_mix(env=1.0, gail=plan.step_gail_weight)
            tl.restart_critic()
            if not plan.step_demo_term:
                tl.end_demo_term()
        elif stage is Stage.DONE and node is not None:
            node.stop()

    def _reward_weights(self, task: int) -> dict[str, float]:
        """`task`'s env reward weights now: the preset's (`train.env.kwargs`), then what the
        schedules and stages changed."""
        preset = self.config.train.env.kwargs.get("reward_weights", {}).get(str(task), {})
        return {**preset, **self.state["reward_weights"].get(str(task), {})}

    def _set_reward_weights(self, task: int, weights: dict[str, float]) -> None:
        self.state["reward_weights"].setdefault(str(task), {}).update(weights)
        if self.node is not None:
            self.node.set_reward_weights(task, **weights)

    def _pool(self, task: int) -> None:
        """Roll out the learned policies of tasks 1..`task` for Task `task + 1`'s initial states."""
        policies = {t: self.task_learners[t].policy for t in range(1, task + 1)}
        pool, reached, steps = end_states(policies, task, self.config.pool_episodes, seed=50_000 + 1000 * task,
                                          thresholds=trained_thresholds(self.state, range(1, task + 1)))
        self._count_steps(steps, "pool_steps")
        if pool is None or reached < self.config.min_pool_states:
            self.state["pools"][str(task + 1)] = None
            self._note(f"task {task + 1} initial states: the learned policies reached the end of task {task} in "
                       f"{reached} of {self.config.pool_episodes} rollouts (< {self.config.min_pool_states}); "
                       f"task {task + 1} starts from the env's scripted IK starts instead")
            return
        path = self.run_dir / "pools" / f"task{task + 1}.npz"
        path.parent.mkdir(exist_ok=True)
        pool.save(path)
        self.state["pools"][str(task + 1)] = self._stored(path)
        self._note(f"task {task + 1} initial states: {reached} of {self.config.pool_episodes} rollouts of the learned "
                   f"policies -> {path.name}")

    def _evaluate_before_whole(self) -> None:
        """The chained grasp from the per-task stages alone, on the first seeds of the final
        evaluation: the whole-motion stage's effect is measured on paired episodes."""
        episodes = self.config.eval_before_whole_episodes
        if episodes is None:
            episodes = self.config.eval_episodes
        if episodes > 0:
            self.state["evaluation_before_whole"] = self._chained_evaluation(episodes, "before the whole-motion stage")

    def _evaluate(self) -> None:
        self.state["evaluation"] = self._chained_evaluation(self.config.eval_episodes, "evaluation")

    def _chained_evaluation(self, episodes: int, label: str) -> dict:
        policies = {t: tl.policy for t, tl in self.task_learners.items()}
        e = evaluate(policies, episodes, single_policy=self.config.experiment != "fused",
                     demo_mean_steps=self.state.get("demo_mean_steps", 0.0), env_kwargs=evaluation_env_kwargs(self.state))
        self._note(f"{label}: {e['success_rate']:.1%} success over {e['episodes']} seeded episodes, "
                   f"{e['mean_steps']:.1f} steps per episode (demos: {e['demo_mean_steps']:.1f})")
        return e

    def _report(self) -> None:
        wall_min = self.state["wall_s"] / 60
        provenance = (f"code: {commits_label(self.state['commits'])}; {self.launch_count()} launch(es), "
                      f"{wall_min:.1f} min of wall time up to the last checkpoint")
        plots = plot(self.run_dir)
        curve = learning_curve(self.state["progress"], CHAINED_ENV_ID)
        if curve:
            plots.append(plot_curves({self.config.experiment: curve}, self.run_dir / "curve.png"))
        title = f"ms_rcgrasp run: preset {self.config.preset}, experiment {self.config.experiment}"
        path = write_report(self.run_dir, title, self.state["switches"], self.state["evaluation"],
                            [*self.state["notes"], provenance], plots, before_whole=self.state.get("evaluation_before_whole"),
                            variant=variant_label(self.config.train.policy_variant))
        tqdm.write(f"[orchestrator] report: {path}")

    def _note(self, text: str) -> None:
        self.state["notes"].append(text)
        tqdm.write(f"[orchestrator] {text}")
