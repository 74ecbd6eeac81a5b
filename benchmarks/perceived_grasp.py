"""The learned chained grasp on perceived cup poses: the same test-seed episodes with the state's
target entries from the simulator and from the depth cameras' estimates, success and hold side by
side, per run.

The perceived target is fused from both depth cameras (`depth_cameras=2`) and re-estimated every
`--every` steps by a `CupTracker` (ICP from the last confident pose; a global registration when
that is lost). Until the episode's first confident estimate the policy sees the workspace prior
(the centre of the cup's spawn region, handle toward the robot); those steps are counted
(`unestimated_steps`, `episodes_started_unestimated`). Rewards, success and the hold test read the
simulator's truth either way: the row measures what the estimate costs the policy.

    python benchmarks/perceived_grasp.py --run NAME=RUN_DIR [--run ...] [--episodes 100] [--every 10]
    (or: rcgrasp bench perceived-grasp ...)

writes benchmarks/results/perceived_grasp.json (rows not run this time keep their entries); every
row names the run's commit, policy variant, seed and demo set, and the commit that evaluated it.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from orchestrator.provenance import commits_label, source_commit
from orchestrator.run_state import learned_policies

from ms_rcgrasp.perception.config import perceived_env_kwargs
from ms_rcgrasp.results import write_run_rows
from ms_rcgrasp.rl.evaluation import evaluate
from ms_rcgrasp.rl.variants import variant_label
from ms_rcgrasp.seeds import TEST

RESULT = Path(__file__).resolve().parent / "results" / "perceived_grasp.json"
FIGURES = ("episodes", "success_rate", "hold_rate", "held", "hold_tested", "mean_steps", "mean_success_steps",
           "outcomes", "unestimated_steps", "episodes_started_unestimated", "env_steps")


def run_row(run_dir: Path, episodes: int, cameras: int, every: int, commit: str) -> dict:
    config, state, policies = learned_policies(run_dir)
    kwargs = state.evaluation_env_kwargs(config.train)
    sources = {"sim": kwargs, "perceived": {**kwargs, **perceived_env_kwargs(cameras, every)}}
    figures, seconds = {}, {}
    for source, env_kwargs in sources.items():
        t0 = time.perf_counter()
        result = evaluate(policies, episodes, single_policy=config.experiment != "fused", env_kwargs=env_kwargs,
                          seeds=TEST)
        seconds[source] = round(time.perf_counter() - t0, 1)
        figures[source] = {k: result[k] for k in FIGURES if k in result}
        print(f"  {run_dir} target from {source}: {result['success_rate']:.0%} success, hold {result['hold_rate']} "
              f"({seconds[source]:.0f} s)", flush=True)
    sim, perceived = figures["sim"], figures["perceived"]
    return dict(run_dir=str(run_dir), experiment=config.experiment, preset=config.preset,
                policy_variant=config.train.policy_variant, variant_label=variant_label(config.train.policy_variant),
                seed=config.train.seed, demos=state.demos, commit=commits_label(state.commits),
                evaluated_at=commit, seed_range=TEST.name, cameras=cameras, every=every,
                trained_with_estimator_noise=False, sim=sim, perceived=perceived, wall_s=seconds,
                success_points_lost=round(100 * (sim["success_rate"] - perceived["success_rate"]), 1),
                hold_points_lost=(None if sim["hold_rate"] is None or perceived["hold_rate"] is None
                                  else round(100 * (sim["hold_rate"] - perceived["hold_rate"]), 1)))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", action="append", default=[], metavar="NAME=RUN_DIR", help="a run directory to evaluate")
    parser.add_argument("--episodes", type=int, default=100, help="test-seed episodes per target source")
    parser.add_argument("--cameras", type=int, choices=(1, 2), default=2)
    parser.add_argument("--every", type=int, default=10, help="re-estimate every N steps (0: at the start only)")
    parser.add_argument("--quick", action="store_true", help="2 episodes per source (tests)")
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args(argv)
    if not args.run:
        raise SystemExit("perceived_grasp: give at least one --run NAME=RUN_DIR (a trained run, e.g. make run's runs/main)")
    if args.quick:
        args.episodes = 2
    commit = source_commit()  # at the start: the code that runs is the code of this commit
    return write_run_rows(args.out, args.run, lambda run_dir: run_row(run_dir, args.episodes, args.cameras, args.every,
                                                                      commit))


if __name__ == "__main__":
    main()
