"""The orchestrator: demonstrations -> Task 1 -> Task 2 -> Task 3 -> whole motion -> evaluation.

One run directory holds everything: `config.json`, `checkpoint.pt` (resume from it), `metrics.csv`,
`switches.jsonl`, `tensorboard/`, `pools/`, the plots and `report.md`. The learner runs in this
process on one Zenoh session that stays up across phases; the local workers are spawned once
and re-read the run config at each phase change (a `stop` with `restart`), so workers started by
hand elsewhere (`python -m workers.rollout --connect ... --run NAME`) follow the curriculum too.

Per task the stage machine (`stages.py`) decides when GAIL gets the env reward and a lowered
discriminator learning rate, when RL alone with the step penalty takes over (the paper's last
stage), and when the task is done; adaptive schedules (`config.Schedule`) change the running envs.
A checkpoint (every task learner's full state, the stage machines, counters, RNG states) every
`checkpoint_every` env steps and at each phase end lets `--resume` go on in the same phase and stage.
"""

from __future__ import annotations

import json
import logging
import time
from contextlib import nullcontext
from multiprocessing.process import BaseProcess
from pathlib import Path

import torch
from tqdm import tqdm

from ms_rcgrasp.messages import EnvOverride, SetRewardWeights, SetThresholds
from ms_rcgrasp.rl.config import TrainConfig
from ms_rcgrasp.tasks import CHAINED_ENV_ID
from ms_rcgrasp.rl.learner import Learner
from ms_rcgrasp.rl.task_learner import TaskLearner
from ms_rcgrasp.transport import RunSecurity, free_loopback_endpoint, open_session
from workers.launcher import start_worker, stop_processes
from workers.learner import STATS_FILE, LearnerNode, LearnerNodeConfig

from . import checkpoints
from .config import OrchestratorConfig, Schedule
from .demo_set import prepare_demo_set
from .phases import demos_path, new_task_learner, phase_config, progress_target
from .pools import next_task_pool
from .progress import ModelSelection, ProgressEvaluator
from .provenance import LaunchLog, commits_label, source_commit
from .reporting import MetricsLog, truncate_after, write_run_report
from .run_state import BASELINE_PHASES, FUSED_PHASES, Phase, RunState, read_run, stored_path
from .stages import Evaluated, Metrics, Stage, StageMachine, apply_phase_mix, apply_stage, switch_row

log = logging.getLogger("rcgrasp.orchestrator")
RUN_NAME = "orchestrator"
"""the Zenoh run name of every phase (remote workers: `python -m workers.rollout --run orchestrator`)"""


class Orchestrator:
    def __init__(self, config: OrchestratorConfig, run_dir: str | Path, demos: str | Path | None = None,
                 listen: str | None = None, workers: int | None = None, security: RunSecurity = RunSecurity()):
        self.config, self.run_dir, self.security = config, Path(run_dir), security
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.listen = listen or free_loopback_endpoint()
        self.n_workers = config.workers if workers is None else workers
        self.phases = FUSED_PHASES if config.experiment == "fused" else BASELINE_PHASES
        self.state = RunState(demos=stored_path(self.run_dir, demos) if demos else None, thresholds=config.handover())
        self.machines = {p.task: StageMachine(p) for p in config.tasks}
        self.task_learners: dict[int, TaskLearner] = {}
        self.next_checkpoint = config.checkpoint_every
        self.node: LearnerNode | None = None
        self.train_config: TrainConfig | None = None
        """the current phase's training config (`phase_config`, computed once when the phase starts)"""
        self.workers: list[BaseProcess] = []
        """the rollout worker processes this run spawned (`--workers`)"""
        self.progress = ProgressEvaluator(self.run_dir, processes=max(1, self.n_workers))
        """evaluations run while the workers are paused, or after they are gone: their cores share the episodes"""
        self.selection = ModelSelection(config.whole.patience)
        self._wall_mark = time.monotonic()
        """when the wall time last went into `state.wall_s` (at each checkpoint)"""
        self.launches = LaunchLog(self.run_dir)
        (self.run_dir / "config.json").write_text(config.to_json())

    @property
    def demos_path(self) -> str | None:
        return demos_path(self.run_dir, self.state)

    # ------------------------------------------------------------------ checkpoints
    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / checkpoints.CHECKPOINT

    def save_checkpoint(self) -> None:
        """Atomic (`checkpoints.save`). Wall time counts up to here: after a kill, the time since
        the last checkpoint is lost with its work, and the redone work counts once."""
        now = time.monotonic()
        self.state.wall_s += now - self._wall_mark
        self._wall_mark = now
        # mid-phase, the learner's episode window; at a phase's end the next phase counts anew
        self.state.learner_episodes = dict(phase=self.state.phase, **self.node.learner.episode_state()) if self.node else None
        self.state.stats_bytes = self.stats_path.stat().st_size if self.stats_path.exists() else 0
        data = dict(state=self.state.to_dict(),
                    machines={t: checkpoints.plain(m.state()) for t, m in self.machines.items()},
                    task_learners={t: tl.state_dict() for t, tl in self.task_learners.items()},
                    best_policies=self.selection.best_policies, rng=checkpoints.rng_state())
        checkpoints.save(self.run_dir, data)
        log.info("checkpoint at %d env steps (%s)", self.state.total_steps, self.state.phase)

    @property
    def stats_path(self) -> Path:  # the learner's per-update stats (`LearnerNode` appends one line per update)
        return self.run_dir / STATS_FILE

    @classmethod
    def resume(cls, run_dir: str | Path, trust_checkpoint: bool = False, **kwargs) -> "Orchestrator":
        run_dir = Path(run_dir)
        config, data = read_run(run_dir, trust_checkpoint)
        orchestrator = cls(config, run_dir, **kwargs)
        if data is None:
            log.info("%s has no checkpoint yet: starting from the beginning", run_dir)
            return orchestrator
        orchestrator.state = RunState.from_dict(data["state"])
        demos = orchestrator.demos_path
        if demos and config.experiment != "rl-only" and not Path(demos).is_dir():
            raise ValueError(f"{run_dir}: its demo set {demos} is not there; put the set back (or copy it into the "
                             f"run directory as demos/) to resume; evaluating needs no demos")
        orchestrator.machines = {t: StageMachine.from_state(config.plan(t), s) for t, s in data["machines"].items()}
        for task, state in data["task_learners"].items():
            orchestrator.task_learners[task] = orchestrator._new_task_learner(task)
            orchestrator.task_learners[task].load_state_dict(state)
        orchestrator.selection.best_policies = data.get("best_policies")
        checkpoints.set_rng_state(data["rng"])
        total = orchestrator.state.total_steps
        orchestrator.next_checkpoint = (total // config.checkpoint_every + 1) * config.checkpoint_every
        log.info("resuming %s at %d env steps, phase %s, stages %s", run_dir, total, orchestrator.state.phase,
                 {t: m.stage.value for t, m in orchestrator.machines.items()})
        return orchestrator

    # ------------------------------------------------------------------ the run
    def run(self) -> Path:
        # the learner lives in this process: one thread, as the launcher gives it, or its BLAS/OpenMP
        # pools spin against the two workers' (updates took 10-50 s instead of 3-5 on 2 cores)
        torch.set_num_threads(self.config.train.torch_threads)
        self.state.launches += 1
        self.state.commits.append(source_commit())
        self.launches.append(self.state.commits[-1], self.state.phase, self.state.total_steps)
        self._wall_mark = time.monotonic()
        self.metrics = MetricsLog(self.run_dir, self.config.metrics_every)
        self.metrics.truncate(self.state.total_steps)  # rows, stats and switches after the checkpoint are redone
        truncate_after(self.stats_path, self.state.stats_bytes)  # its lines after the checkpoint are redone
        (self.run_dir / "switches.jsonl").write_text("".join(json.dumps(row) + "\n" for row in self.state.switches))
        session = open_session(self.security.learner([self.listen]))
        self.workers = []
        try:
            for phase in self.phases[self.phases.index(self.state.phase):]:
                self.state.phase = phase
                if phase.trains and not self.workers:
                    local = self.listen.replace("0.0.0.0", "127.0.0.1")
                    self.workers = [start_worker(RUN_NAME, local, f"worker-{i}", self.security) for i in range(self.n_workers)]
                self._dispatch(phase, session)
        finally:
            stop_processes(self.workers)
            session.close()
            self.metrics.close()
            self.progress.close()
        return self.run_dir / "report.md"

    def launch_count(self) -> int:
        return self.launches.count(without_log=self.state.launches)

    def _dispatch(self, phase: Phase, session) -> None:
        if phase is Phase.DEMOS:
            self._note(prepare_demo_set(self.run_dir, self.state, self.config, self.n_workers))
        elif phase.trains:
            self._train(phase, session)
            if phase.task in (1, 2):
                self._pool(phase.task)
        elif phase is Phase.EVAL_BEFORE_WHOLE:
            self._evaluate_before_whole()
        elif phase is Phase.EVAL:
            self._evaluate()
        elif phase is Phase.DONE:
            self._report()
            return
        self.state.phase = self.phases[self.phases.index(phase) + 1]
        self.save_checkpoint()

    # ------------------------------------------------------------------ phases
    def _new_task_learner(self, task: int) -> TaskLearner:
        return new_task_learner(self.config, self.demos_path, task)

    def _train(self, phase: Phase, session) -> None:
        tasks = phase.tasks
        if phase is Phase.WHOLE and self.state.whole_start_steps is None:
            self.state.whole_start_steps = sum(tl.env_steps for tl in self.task_learners.values())
        config = self.train_config = phase_config(self.config, self.state, phase, self.run_dir)
        for task in tasks:
            if task not in self.task_learners:
                self.task_learners[task] = self._new_task_learner(task)
                if phase.task is not None:
                    self._apply_stage(task, self.machines[task].stage, node=None)
        apply_phase_mix(self.config, phase, {t: self.task_learners[t] for t in tasks})
        learner = Learner(config, tasks, task_learners=self.task_learners)
        saved = self.state.learner_episodes
        if saved and saved["phase"] == phase:
            learner.load_episode_state(saved)
        if self.state.progress_phase != phase:  # a new phase, not a resume inside it
            self.state.progress_phase, self.state.progress_clock = phase.value, 0
        node_config = LearnerNodeConfig(run=RUN_NAME, zenoh=self.security.learner([self.listen]),
                                        out=str(self.run_dir), log_updates=False)
        self.node = LearnerNode(config, node_config, learner=learner, session=session)
        if phase is Phase.WHOLE and self.config.whole.selects_best and self.state.whole_best is None:
            self._whole_start_evaluation()
        if learner.done:
            log.info("%s: budget already learned", phase)
        total = config.total_env_steps - learner.env_steps
        with tqdm(total=max(total, 0), desc=phase, unit="step", dynamic_ncols=True) as bar:
            self._bar = bar
            try:
                more = any(p.trains for p in self.phases[self.phases.index(phase) + 1:])
                self.node.run(on_update=lambda task, stats: self._on_update(phase, task, stats), restart_workers=more,
                              local_workers=self.workers)
            finally:
                self.node.close()
                self.node = None
        if phase is Phase.WHOLE and self.selection.best_policies is not None:
            self._note(self.selection.restore(self.state, {t: tl.policy for t, tl in self.task_learners.items()}))

    def _on_update(self, phase: Phase, task: int, stats: dict) -> None:
        self.state.total_steps += self.config.train.batch_steps
        self.state.progress_clock += self.config.train.batch_steps
        tl = self.task_learners[task]
        every = self.config.progress_every(phase is Phase.WHOLE, phase.task)
        evaluated = self._progress_evaluation(phase, task) if self.progress.due(self.state, every) else None
        m = Metrics.from_stats(tl.env_steps, stats, evaluated)
        per_task = phase.task is not None
        stage_label = self.machines[task].stage.value if per_task else (
            "whole" if phase is Phase.WHOLE else self.config.experiment)
        switched = self._task_rules(phase, task, m) if per_task else False
        # a row at every switch, under the stage that just ended, so each stage's curve has its end point
        self.metrics.record(self.state.total_steps, phase, task, stage_label, tl.env_steps, stats, force=switched)
        self._bar.update(self.config.train.batch_steps)
        self._bar.set_postfix(task=task, stage=stage_label, success=f"{m.success_rate:.2f}", ret=f"{m.mean_return:.1f}")
        if self.state.total_steps >= self.next_checkpoint:
            self.next_checkpoint += self.config.checkpoint_every
            self.save_checkpoint()

    # ------------------------------------------------------------------ progress evaluation
    def _progress_evaluation(self, phase: Phase, task: int) -> Evaluated:
        target = progress_target(self.train_config, self.state, phase)  # no pool or demo set read again
        tasks = (task,) if phase.task is not None else tuple(self.task_learners)
        policies = {t: self.task_learners[t].policy for t in tasks}
        with self.node.workers_paused("progress evaluation") if self.node else nullcontext():  # its CPU, no stale chunks
            record = self.progress(self.state, phase, task, target, policies, self.task_learners[task].env_steps,
                                   self.config.progress_episodes(phase is Phase.WHOLE))
        if phase is Phase.WHOLE and self.config.whole.selects_best:
            policies = {t: tl.policy for t, tl in self.task_learners.items()}
            if self.selection.observe(self.state, record, policies) and self.node is not None:
                best = self.state.whole_best
                self._note(f"whole stage: {best['stale']} evaluations without beating {best['score']:.0%} held grasps "
                           f"(at {best['total_steps']} env steps): the stage ends")
                self.node.stop()
        return Evaluated(record["success_rate"], record["mean_steps"])

    def _whole_start_evaluation(self) -> None:
        """The chained per-task policies before the whole stage moves them: its selection's first candidate."""
        self._progress_evaluation(Phase.WHOLE, 3)
        if self.state.evaluation_before_whole is None:
            record = self.state.progress[-1]
            self.state.evaluation_before_whole = dict(record, note="the whole stage's first progress evaluation")

    def _task_rules(self, phase: Phase, task: int, m: Metrics) -> bool:
        """Schedules and the stage machine for one update; True if the stage switched."""
        machine = self.machines[task]
        for schedule in machine.due_schedules(m):
            self._apply_schedule(task, schedule, m)
        switch = machine.observe(m)
        if switch is None:
            return False
        row = switch_row(switch, self.state.total_steps, phase)
        self.state.switches.append(row)
        with open(self.run_dir / "switches.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
        tqdm.write(f"[orchestrator] task {task}: {switch.source} -> {switch.target} at {switch.task_steps} task steps "
                   f"({switch.metric} {switch.value:.3f} vs {switch.threshold:.3f})")
        self._apply_stage(task, machine.stage, self.node)
        plan = self.config.plan(task)
        bounds = plan.step_min_std, plan.step_max_std
        if machine.stage is Stage.RL_STEP and bounds != (None, None):  # once, here: not again at a resume
            std = self.task_learners[task].bound_exploration(*bounds)
            self._note(f"task {task} at {m.task_steps} steps: policy std bounded to [{bounds[0]}, {bounds[1]}] "
                       f"(mean {std:.3f}) for the step-penalty stage")
        for schedule in machine.due_schedules(m):  # `stage` schedules of the new stage
            self._apply_schedule(task, schedule, m)
        return True

    def _apply_schedule(self, task: int, schedule: Schedule, m: Metrics) -> None:
        if schedule.weights:
            self._set_reward_weights(task, schedule.weights)
        if schedule.thresholds:
            self.state.thresholds.setdefault(str(task), {}).update(schedule.thresholds)
            self._override_env(SetThresholds(dict(schedule.thresholds)))
        changes = {k: v for k, v in dict(weights=schedule.weights, thresholds=schedule.thresholds).items() if v}
        self._note(f"task {task} at {m.task_steps} steps: {schedule.when} schedule {changes} {schedule.note}".rstrip())

    def _apply_stage(self, task: int, stage: Stage, node: LearnerNode | None) -> None:
        weights = apply_stage(stage, self.config.plan(task), self.task_learners[task], self.config.train.gail.lr)
        if weights:
            self._set_reward_weights(task, weights)
        if stage is Stage.DONE and node is not None:
            node.stop()

    def _set_reward_weights(self, task: int, weights: dict[str, float]) -> None:
        self.state.reward_weights.setdefault(str(task), {}).update(weights)
        self._override_env(SetRewardWeights(task, dict(weights)))

    def _override_env(self, message: EnvOverride) -> None:
        """Tell the workers of a change the run state (the owner) holds; late joiners get its config."""
        if self.node is not None:
            self.node.override_env(message, phase_config(self.config, self.state, self.state.phase, self.run_dir))

    def _pool(self, task: int) -> None:
        """Roll out the learned policies of tasks 1..`task` for Task `task + 1`'s initial states."""
        policies = {t: self.task_learners[t].policy for t in range(1, task + 1)}
        path, note, steps = next_task_pool(policies, task, self.config, self.state.trained_thresholds(range(1, task + 1)),
                                           self.run_dir / "pools")
        self.state.pool_steps += steps
        self.state.total_steps += steps
        self.state.pools[str(task + 1)] = stored_path(self.run_dir, path) if path else None
        self._note(note)

    def _evaluate_before_whole(self) -> None:
        """The chained grasp from the per-task stages alone, on the first seeds of the final
        evaluation: the whole-motion stage's effect is measured on paired episodes."""
        if self.config.before_whole_episodes > 0:
            self.state.evaluation_before_whole = self._chained_evaluation(self.config.before_whole_episodes, "before the whole-motion stage")

    def _evaluate(self) -> None:
        self.state.evaluation = self._chained_evaluation(self.config.eval_episodes, "evaluation")

    def _chained_evaluation(self, episodes: int, label: str) -> dict:
        evaluation = self.progress.on((CHAINED_ENV_ID, self.state.evaluation_env_kwargs(self.config.train)))
        e = evaluation({t: tl.policy for t, tl in self.task_learners.items()}, episodes,
                       single_policy=self.config.experiment != "fused", demo_mean_steps=self.state.demo_mean_steps)
        self._note(f"{label}: {e['success_rate']:.1%} success over {e['episodes']} seeded episodes, "
                   f"{e['mean_steps']:.1f} steps per episode (demos: {e['demo_mean_steps']:.1f})")
        return e

    def _report(self) -> None:
        provenance = (f"code: {commits_label(self.state.commits)}; {self.launch_count()} launch(es), "
                      f"{self.state.wall_s / 60:.1f} min of wall time up to the last checkpoint")
        path = write_run_report(self.run_dir, self.config, self.state, provenance)
        tqdm.write(f"[orchestrator] report: {path}")

    def _note(self, text: str) -> None:
        self.state.notes.append(text)
        tqdm.write(f"[orchestrator] {text}")
