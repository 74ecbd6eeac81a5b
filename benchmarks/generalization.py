"""Beyond one cup: a learned chained policy and the privileged IK expert on the mug family's 16
held-out shapes (`cup="test"`: each test-seed episode's mug drawn by its seed) beside the default
mug, on the same 100 test seeds, hold test on.

    python benchmarks/generalization.py --run NAME=RUN_DIR [--run ...] [--episodes 100]   (or: rcgrasp bench generalization)

writes benchmarks/results/generalization.json (rows not run this time keep their entries); every
row names the run's commit, policy variant, seed and demo set. A run trained on the default mug
(issue 33's row a) sees other mugs through the default mug's grasp frame wherever its inputs use
one (`pose63+rel`'s grasp features): what such a row measures is that policy on shapes it was
never told about.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from orchestrator.provenance import commits_label, source_commit
from orchestrator.run_state import learned_policies

from ms_rcgrasp.objects.mug_family import family
from ms_rcgrasp.rl.evaluation import evaluate, evaluate_expert
from ms_rcgrasp.rl.variants import variant_label
from ms_rcgrasp.results import write_results, write_run_rows
from ms_rcgrasp.seeds import TEST

RESULT = Path(__file__).resolve().parent / "results" / "generalization.json"
CUPS = ("default", "test")


def _held_out() -> list[str]:
    """The test split's mugs a row was measured on: the split follows the committed lift measurements."""
    return [params.name for params in family("test")]


def _figures(e: dict) -> dict:
    return {k: e[k] for k in ("episodes", "success_rate", "hold_rate", "held", "hold_tested", "mean_steps",
                              "mean_success_steps", "mean_success_task_steps", "outcomes", "failures_by_task", "timeouts_by_task", "failed_seeds",
                              "dropped_seeds", "hold_placement", "hold_offsets", "task3_handover", "by_cup")}


def run_row(run_dir: Path, episodes: int) -> dict:
    config, state, policies = learned_policies(run_dir)
    kwargs = state.evaluation_env_kwargs(config.train)
    on = {cup: _figures(evaluate(policies, episodes, single_policy=config.experiment != "fused",
                                 env_kwargs={**kwargs, "cup": cup}, seeds=TEST)) for cup in CUPS}
    for cup, figures in on.items():
        print(f"  {run_dir} on cup={cup}: {figures['success_rate']:.0%} success, hold {figures['hold_rate']}", flush=True)
    return dict(kind="learned policy", run_dir=str(run_dir), experiment=config.experiment, preset=config.preset,
                policy_variant=config.train.policy_variant, variant_label=variant_label(config.train.policy_variant),
                seed=config.train.seed, demos=state.demos, trained_on=config.train.env.kwargs.get("cup", "default"), commit=commits_label(state.commits),
                env_steps=state.total_steps, held_out_mugs=_held_out(), cups=on)


def expert_row(episodes: int) -> dict:
    on = {cup: _figures(evaluate_expert(episodes, env_kwargs={"cup": cup}, seeds=TEST)) for cup in CUPS}
    return dict(kind="reference: the privileged IK expert, no learning", commit=source_commit(),
                held_out_mugs=_held_out(), cups=on)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", action="append", default=[], metavar="NAME=RUN_DIR", help="a run directory to evaluate")
    parser.add_argument("--episodes", type=int, default=100, help="test-seed episodes per cup set")
    parser.add_argument("--no-expert", action="store_true", help="leave the expert's row as it is")
    parser.add_argument("--quick", action="store_true", help="2 episodes per cup set (tests)")
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args(argv)
    if args.quick:
        args.episodes = 2
    result = write_run_rows(args.out, args.run, lambda run_dir: run_row(run_dir, args.episodes))
    if not args.no_expert:
        result.setdefault("rows", {})["expert"] = expert_row(args.episodes)
        write_results(args.out, result)
    return result


if __name__ == "__main__":
    main()
