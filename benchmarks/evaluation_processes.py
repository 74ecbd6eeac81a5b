"""What sharing a run's evaluations with a helper process buys: the same seeded chained episodes
played by one process and by two (`SeededEvaluation(processes=2)`), side by side in one command.

The orchestrator evaluates while its rollout workers are paused (the progress evaluations that
switch the stages and draw the learning curve) and after they are done (the final 100 episodes):
in one process that left one of this machine's two cores idle for about 4 of a quick run's 25
minutes. The helper's start (its imports and env, paid once per run) is timed on its own; the two
timings are taken after it is ready, on the same policies and seeds. The figures of the two are
compared too: a CPU PhysX scene carries solver state from one episode into the next, so an
episode played after different ones may differ in its last digits (and a borderline hold test flip).

    python benchmarks/evaluation_processes.py --run runs/main [--episodes 40]

Without `--run`, untrained policies play episodes cut at `--step-limit` steps (the tests' mode,
with `--quick`: a few short episodes).

writes benchmarks/results/evaluation_processes.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import torch

from ms_rcgrasp.results import write_results
from ms_rcgrasp.rl.evaluation import SeededEvaluation
from ms_rcgrasp.rl.policy import PolicyConfig, RecurrentPolicy
from ms_rcgrasp.tasks import CHAINED_ENV_ID
from orchestrator.provenance import source_commit
from orchestrator.run import Orchestrator

RESULT = Path(__file__).resolve().parent / "results" / "evaluation_processes.json"


def timed(evaluation: SeededEvaluation, policies: dict, episodes: int) -> tuple[float, dict]:
    start = time.perf_counter()
    result = evaluation(policies, episodes)
    return time.perf_counter() - start, result


def wait_ready(evaluation: SeededEvaluation, timeout_s: float = 120.0) -> float:
    """Seconds until every helper has said it is ready."""
    start = time.perf_counter()
    for helper in evaluation.helpers:
        while not helper.ready:
            if not helper.conn.poll(timeout_s):
                raise RuntimeError(f"the evaluation helper did not start within {timeout_s:.0f} s")
            helper.collect(block=False)
    return time.perf_counter() - start


def run_policies(run_dir: Path) -> tuple[dict, dict]:
    """A run's three task policies and the env kwargs its evaluations use."""
    run = Orchestrator.resume(run_dir)
    policies = {t: tl.policy for t, tl in run.task_learners.items()}
    if sorted(policies) != [1, 2, 3]:
        raise SystemExit(f"{run_dir}: no trained policies for all three tasks yet ({sorted(policies)})")
    return policies, run.state.evaluation_env_kwargs(run.config.train)


def untrained_policies(step_limit: int) -> tuple[dict, dict]:
    torch.manual_seed(0)
    return {t: RecurrentPolicy(PolicyConfig()) for t in (1, 2, 3)}, {"step_limit": step_limit}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, help="a run directory whose policies play the episodes (default: "
                        "untrained policies)")
    parser.add_argument("--episodes", type=int, default=40, help="chained episodes per timing")
    parser.add_argument("--step-limit", type=int, default=100, help="without --run: the episodes' step limit")
    parser.add_argument("--quick", action="store_true", help="6 episodes of at most 20 steps (the tests' mode)")
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args()
    if args.quick:
        args.episodes, args.step_limit = 6, 20
    torch.set_num_threads(1)  # as the orchestrator's process runs
    policies, kwargs = run_policies(args.run) if args.run else untrained_policies(args.step_limit)
    one, two = SeededEvaluation(CHAINED_ENV_ID, kwargs), SeededEvaluation(CHAINED_ENV_ID, kwargs, processes=2)
    try:
        startup = wait_ready(two)
        alone_s, alone = timed(one, policies, args.episodes)
        shared_s, shared = timed(two, policies, args.episodes)
        helper_share = two.helpers[0].played / args.episodes
    finally:
        one.close()
        two.close()
    same = json.dumps(alone, sort_keys=True) == json.dumps(shared, sort_keys=True)
    figures = {key: (alone[key], shared[key]) for key in ("success_rate", "held", "mean_steps")}
    print(f"{args.episodes} chained episodes: {alone_s:.1f} s in one process, {shared_s:.1f} s shared with a helper "
          f"({alone_s / shared_s:.2f}x; the helper played {helper_share:.0%}, its start took {startup:.1f} s); "
          f"records {'identical' if same else 'not identical'}: {figures}", flush=True)
    write_results(args.out, dict(
        episodes=args.episodes, run=str(args.run) if args.run else None,
        one_process_s=round(alone_s, 2), two_processes_s=round(shared_s, 2), speedup=round(alone_s / shared_s, 3),
        helper_share=round(helper_share, 3), helper_startup_s=round(startup, 2), records_identical=same,
        one_process=dict(zip(figures, (v[0] for v in figures.values()))),
        two_processes=dict(zip(figures, (v[1] for v in figures.values()))),
        commit=source_commit(), machine=f"{platform.machine()}, torch {torch.__version__}, 1 thread per process",
        command=" ".join(["python", *sys.argv])))


if __name__ == "__main__":
    main()
