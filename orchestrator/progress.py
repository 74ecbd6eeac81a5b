"""The run's periodic deterministic evaluation and the whole stage's model selection.

Every `progress.every` env steps the phase's policies play `progress.episodes` deterministic
episodes on the first evaluation seeds: a task phase on its own env and starts (what its stage
switches read), the whole stage and the baselines on the chained env with the hold test (the run's
learning curve). The whole stage keeps the policies whose evaluation held the most grasps.
"""

from __future__ import annotations

import json
from pathlib import Path

from tqdm import tqdm

from ms_rcgrasp.rl.evaluation import SeededEvaluation
from ms_rcgrasp.rl.policy import RecurrentPolicy

from .run_state import Phase, RunState


class ProgressEvaluator:
    """Evaluates, books the steps in the run's state, and writes `progress.jsonl`. Its evaluation
    (`SeededEvaluation`, with `processes` sharing the episodes) lives for the run and moves between
    the phases' envs, so its helper processes start once; the final evaluation uses it too."""

    def __init__(self, run_dir: Path, processes: int = 1):
        self.run_dir, self.processes = run_dir, processes
        self.evaluation: SeededEvaluation | None = None

    def on(self, target: tuple[str, dict]) -> SeededEvaluation:
        """The run's evaluation, on `target`'s env (id, kwargs)."""
        env_id, kwargs = target
        if self.evaluation is None:
            self.evaluation = SeededEvaluation(env_id, kwargs, self.processes)
        else:
            self.evaluation.retarget(env_id, kwargs)
        return self.evaluation

    def due(self, state: RunState, every: int) -> bool:
        """`every` env steps have passed since the last evaluation (the phase's interval; 0: off)."""
        return bool(every) and state.progress_clock >= every

    def __call__(self, state: RunState, phase: Phase, task: int, target: tuple[str, dict],
                 policies: dict[int, RecurrentPolicy], task_steps: int, episodes: int) -> dict:
        """One evaluation's record of `episodes` (the phase's: `OrchestratorConfig.progress_episodes`),
        also appended to `state.progress`. Steps that steer the run count in its env steps; a
        baseline's only draw its curve."""
        state.progress_clock = 0
        env_id = target[0]
        e = self.on(target)(policies, episodes, single_policy=phase is Phase.BASELINE)
        counted = phase is not Phase.BASELINE
        if counted:
            state.eval_steps += e["env_steps"]
            state.total_steps += e["env_steps"]
        else:
            state.curve_steps += e["env_steps"]
        record = dict(phase=phase.value, task=task, env=env_id, total_steps=state.total_steps, task_steps=task_steps,
                      episodes=e["episodes"], success_rate=e["success_rate"], mean_steps=e["mean_steps"],
                      hold_rate=e["hold_rate"], held=e["held"], env_steps=e["env_steps"], counted=counted)
        state.progress.append(record)
        with open(self.run_dir / "progress.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")
        held = f", hold {e['hold_rate']:.0%}" if e["hold_rate"] is not None else ""
        tqdm.write(f"[orchestrator] {phase} progress at {record['total_steps']} env steps: {e['success_rate']:.0%} of "
                   f"{e['episodes']} deterministic episodes in {e['mean_steps']:.1f} steps{held}")
        return record

    def close(self) -> None:
        if self.evaluation is not None:
            self.evaluation.close()
            self.evaluation = None


class ModelSelection:
    """The whole stage's: the policies whose evaluation held the most grasps (the later of equal
    ones: trained longer, and the stage shortens the motion); `patience` evaluations in a row
    without beating them end the stage (0: never). Its score and staleness live in
    `state.whole_best`, the policies here (the checkpoint stores them as `best_policies`)."""

    def __init__(self, patience: int, best_policies: dict[int, dict] | None = None):
        self.patience, self.best_policies = patience, best_policies

    def observe(self, state: RunState, record: dict, policies: dict[int, RecurrentPolicy]) -> bool:
        """Book one evaluation; True when the stage should end."""
        score = record["held"] / record["episodes"]
        best = state.whole_best
        if best is None or score >= best["score"]:
            state.whole_best = dict(score=score, total_steps=record["total_steps"], stale=0)
            self.best_policies = {t: {k: v.clone() for k, v in p.state_dict().items()} for t, p in policies.items()}
            return False
        best["stale"] += 1
        return 0 < self.patience <= best["stale"]

    def restore(self, state: RunState, policies: dict[int, RecurrentPolicy]) -> str:
        """Load the best policies back; the note that says which were kept."""
        for t, weights in self.best_policies.items():
            policies[t].load_state_dict(weights)
        best = state.whole_best
        return (f"whole stage: kept the policies of {best['total_steps']} env steps ({best['score']:.0%} of the "
                f"progress evaluation's episodes held)")
