"""The paper's comparison: fused curriculum vs gail-only vs rl-only, same preset, budget and seeds.

Each experiment is a full orchestrator run in its own run directory (demos recorded once and
shared, or given). Every row says what produced it: the experiment, the policy variant (what the
network sees and whether a controller acts beside it), the training seed, the demo set, the
commit(s) of the run, its env steps and wall time; then the run's own evaluation (the
*evaluation* seed range, which presets may be tuned on) and the *test* evaluation (100 episodes
of the test seed range, used only here), each with the hold rate of its successes. Beside them,
as `reference`, the privileged IK expert (`ms_rcgrasp.scripted`) on the same test episodes, and
the pipeline benchmark's distributed throughput measured in the same command, so each run's
end-to-end env steps/s reads as a ratio against it.

    python benchmarks/sample_efficiency.py --preset goal --experiments fused --seed 0 --demos DEMOS [--tls DIR]
    python benchmarks/sample_efficiency.py --preset goal --from-run fused-seed0=runs/goal

writes benchmarks/results/sample_efficiency_plain.json (`--out`); the README's Results table leads
with it. Rows not run this time keep their entries from that file; a row that lacks what produced
it is refused.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import torch

from orchestrator.config import EXPERIMENTS, OrchestratorConfig
from orchestrator.provenance import commits_label, source_commit
from orchestrator.reporting import first_reaching, learning_curve, read_rows
from orchestrator.run import Orchestrator

from ms_rcgrasp.rl.evaluation import evaluate, evaluate_expert
from ms_rcgrasp.rl.variants import POLICY_VARIANTS, policy_variant, variant_label
from ms_rcgrasp.results import read_results, write_results
from ms_rcgrasp.seeds import TEST
from ms_rcgrasp.tasks import CHAINED_ENV_ID
from ms_rcgrasp.transport import RunSecurity, add_security_arguments, security_from_arguments

RESULTS = Path(__file__).resolve().parent / "results"
RESULT = RESULTS / "sample_efficiency_plain.json"
MAIN_RESULT = RESULTS / "sample_efficiency_main.json"
"""the main job's rows (the `quick` preset, issue 29): the README's Results table leads with them"""
TEST_EPISODES = 100
ROW_FIELDS = ("experiment", "policy_variant", "learned", "seed", "demos", "commit", "env_steps", "evaluation", "test")


def check_row(name: str, row: dict) -> dict:
    """A results row must say what produced it; one that does not is refused, naming what it lacks."""
    missing = [f for f in ROW_FIELDS if row.get(f) is None]
    if missing:
        raise ValueError(f"results row {name!r} lacks {missing}: every row names its experiment, policy variant, "
                         f"seed, demo set, commit, env steps and test evaluation")
    if row["policy_variant"] not in POLICY_VARIANTS:
        raise ValueError(f"results row {name!r}: unknown policy variant {row['policy_variant']!r}")
    if row["learned"] != policy_variant(row["policy_variant"]).learned:
        raise ValueError(f"results row {name!r}: 'learned' contradicts its variant {row['policy_variant']!r}")
    return row


def steps_to(rows: list[dict], phases: set[str], success: float) -> int | None:
    """First total env step count at which a chained-task training window (stochastic actions)
    reached `success`; the deterministic chained evaluation before the whole-motion stage is the
    row's `before_whole`, taken at `env_steps_before_whole`."""
    for row in rows:
        if row["phase"] in phases and row["success_rate"] != "" and float(row["success_rate"]) >= success:
            return int(row["total_steps"])
    return None


def preset_config(preset: str, experiment: str, variant: str | None, seed: int | None,
                  config_file: Path | None = None) -> OrchestratorConfig:
    base = OrchestratorConfig.load(config_file) if config_file else OrchestratorConfig.preset_config(preset)
    return base.overridden(experiment, variant, seed)


def run_experiment(config: OrchestratorConfig, run_dir: Path, demos: str | None,
                   security: RunSecurity = RunSecurity()) -> Orchestrator:
    orchestrator = Orchestrator(config, run_dir, demos=demos, security=security) \
        if not (run_dir / "checkpoint.pt").exists() \
        else Orchestrator.resume(run_dir, security=security)  # a benchmark killed mid-run continues its run
    orchestrator.run()
    return orchestrator


def figures(orchestrator: Orchestrator, run_dir: Path) -> dict:
    """A finished run's row: provenance, budget, speed and both evaluations."""
    state, config = orchestrator.state, orchestrator.config
    if state.evaluation is None:
        raise ValueError(f"{run_dir}: the run has not been evaluated (finish it with rcgrasp train --resume)")
    rows = read_rows(run_dir / "metrics.csv")
    chained = {"whole"} if config.experiment == "fused" else {"baseline"}  # where the chained grasp is trained
    policies = {t: tl.policy for t, tl in orchestrator.task_learners.items()}
    test = evaluate(policies, TEST_EPISODES, single_policy=config.experiment != "fused",
                    demo_mean_steps=state.demo_mean_steps, seeds=TEST, env_kwargs=state.evaluation_env_kwargs(config.train))
    variant = config.train.policy_variant
    wall = state.wall_s
    curve = learning_curve(state.progress, CHAINED_ENV_ID)
    return dict(
        experiment=config.experiment, policy_variant=variant, variant_label=variant_label(variant),
        learned=policy_variant(variant).learned, seed=config.train.seed, preset=config.preset,
        demos=dict(folder=state.demos, mean_episode_steps=state.demo_mean_steps),
        commit=commits_label(state.commits), launches=orchestrator.launch_count(), env_steps=state.total_steps,
        wall_s=round(wall), env_steps_per_s=state.total_steps / wall if wall > 0 else None,
        steps_to_80pct=steps_to(rows, chained, 0.8), steps_to_80pct_eval=first_reaching(curve, 0.8),
        steps_to_90pct_eval=first_reaching(curve, 0.9), curve=curve,
        env_steps_outside_batches=dict(progress_evaluation=state.eval_steps, pools=state.pool_steps),
        curve_only_env_steps=state.curve_steps,
        evaluation=_brief(state.evaluation),
        before_whole=_brief(state.evaluation_before_whole), env_steps_before_whole=state.whole_start_steps,
        test=_brief(test), run_dir=str(run_dir))


def _brief(evaluation: dict | None) -> dict | None:
    keys = ("episodes", "seed_range", "first_seed", "success_rate", "mean_steps", "mean_success_steps",
            "mean_success_task_steps", "hold_rate", "held", "hold_tested", "hold_placement", "hold_offsets",
            "task3_handover", "thresholds", "outcomes", "failures_by_task", "timeouts_by_task", "failed_seeds", "demo_mean_steps")
    return None if evaluation is None else {k: evaluation.get(k) for k in keys}


def pipeline_reference(security: RunSecurity) -> dict:
    """The pipeline benchmark's distributed run (learner + 2 workers, Task 1, 16k steps), now,
    over the same transport as the rows."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from pipeline import distributed

    return distributed(16384, 2, security)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="goal")
    parser.add_argument("--config", type=Path, help="an orchestrator config JSON instead of the preset (e.g. a preset "
                                                    "with a lever to measure; its `preset` field labels the rows)")
    parser.add_argument("--experiments", nargs="*", default=[], choices=EXPERIMENTS)
    parser.add_argument("--policy", choices=sorted(POLICY_VARIANTS), help="policy variant (default: the preset's)")
    parser.add_argument("--seed", type=int, help="training seed (default: the preset's)")
    parser.add_argument("--tag", default="", help="suffix of the rows' names, e.g. --tag=-seedB (with '=': the value starts with '-')")
    parser.add_argument("--out-dir", type=Path, default=Path("runs/sample_efficiency"))
    parser.add_argument("--demos", help="an existing demo set (default: recorded by the first experiment)")
    parser.add_argument("--from-run", action="append", default=[], metavar="NAME=DIR",
                        help="take a row from a finished run directory instead of running it")
    parser.add_argument("--no-pipeline-reference", action="store_true",
                        help="skip measuring the pipeline benchmark's throughput beside the rows")
    parser.add_argument("--out", type=Path, help=f"results file (default: {MAIN_RESULT.name} for the quick preset, "
                                                 f"{RESULT.name} otherwise)")
    add_security_arguments(parser, local_workers=True)
    args = parser.parse_args()
    args.out = args.out or (MAIN_RESULT if args.preset == "quick" else RESULT)
    earlier = read_results(args.out)
    results = {name: check_row(name, row) for name, row in earlier.get("rows", {}).items()}
    demos = args.demos
    for item in args.from_run:
        name, _, folder = item.partition("=")
        print(f"== {name}: from {folder}", flush=True)
        run = Orchestrator.resume(folder)
        results[name] = check_row(name, figures(run, Path(folder)))
        demos = demos or run.state.demos
    for experiment in args.experiments:
        config = preset_config(args.preset, experiment, args.policy, args.seed, args.config)
        name = f"{experiment}-{config.train.policy_variant}-seed{config.train.seed}{args.tag}"
        print(f"== {name} ({args.preset} preset)", flush=True)
        run_dir = args.out_dir / name
        orchestrator = run_experiment(config, run_dir, demos, security_from_arguments(args))
        results[name] = check_row(name, figures(orchestrator, run_dir))
        demos = demos or orchestrator.state.demos
        # each finished row is kept at once: a kill during the next experiment loses no measured row
        write_results(args.out, {**earlier, "preset": args.preset, "rows": results})
    for name, row in results.items():
        print(f"{name}: test success {row['test']['success_rate']:.0%} in {row['test']['mean_steps']:.1f} steps "
              f"(hold {row['test']['hold_rate']}), {row['env_steps']} env steps, commit {row['commit']}", flush=True)
    reference = dict(earlier.get("reference", {}))
    demo_mean = next((r["demos"]["mean_episode_steps"] for r in results.values() if r["demos"].get("mean_episode_steps")), 0.0)
    expert = evaluate_expert(TEST_EPISODES, demo_mean_steps=demo_mean, seeds=TEST)
    reference["ik_expert"] = dict(_brief(expert), commit=source_commit(),
                                  note="privileged scripted IK expert, no learning, on the rows' test episodes")
    if not args.no_pipeline_reference:
        t0 = time.monotonic()
        pipe = pipeline_reference(security_from_arguments(args))
        reference["pipeline"] = dict(pipe, commit=source_commit(), measured_s=round(time.monotonic() - t0))
        for row in results.values():
            if row.get("env_steps_per_s"):
                row["env_steps_per_s_vs_pipeline"] = row["env_steps_per_s"] / pipe["steps_per_s"]
    out = dict(preset=args.preset, rows=results, reference=reference,
               machine=f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}",
               command=" ".join(["python", *sys.argv]))
    write_results(args.out, out)


if __name__ == "__main__":
    main()
