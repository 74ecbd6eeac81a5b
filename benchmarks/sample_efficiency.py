"""The paper's comparison: fused curriculum vs gail-only vs rl-only, same preset, budget and seeds.

Each experiment is a full orchestrator run in its own run directory (demos recorded once and
shared). For each: the final evaluation's success rate and mean steps per episode on the same
seeded episodes, the env steps it used, the env steps at which the chained grasp first reached
80% success over the last 100 episodes (None if never), and the demos' mean episode length. Beside
them, as `reference`, the privileged IK expert (`ms_rcgrasp.scripted`: true grasp pose, Jacobian
IK, no learning) on the same episodes: what the task asks of a controller that knows the grasp.

    python benchmarks/sample_efficiency.py [--preset quick] [--out-dir runs/sample_efficiency]

writes benchmarks/results/sample_efficiency.json; the README's table quotes it. Experiments not
run this time (`--experiments`) keep their rows from that file when it holds the same preset; each
row names the commit it was measured on.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import torch

from orchestrator.config import EXPERIMENTS, OrchestratorConfig
from orchestrator.provenance import commits_label, source_commit
from orchestrator.reporting import read_rows
from orchestrator.run import Orchestrator

from ms_rcgrasp.rl.evaluation import evaluate_expert

RESULT = Path(__file__).resolve().parent / "results" / "sample_efficiency.json"
COMMIT = source_commit()


def steps_to(rows: list[dict], phases: set[str], success: float) -> int | None:
    """First total env step count at which a chained-task row reached `success`."""
    for row in rows:
        if row["phase"] in phases and row["success_rate"] != "" and float(row["success_rate"]) >= success:
            return int(row["total_steps"])
    return None


def run_experiment(preset: str, experiment: str, run_dir: Path, demos: str | None) -> dict:
    config = OrchestratorConfig.from_dict({**json.loads(OrchestratorConfig.preset_config(preset).to_json()),
                                           "experiment": experiment})
    t0 = time.monotonic()
    orchestrator = Orchestrator(config, run_dir, demos=demos)
    orchestrator.run()
    return {**figures(experiment, orchestrator, run_dir), "wall_s": round(time.monotonic() - t0)}


def figures(experiment: str, orchestrator: Orchestrator, run_dir: Path) -> dict:
    evaluation = orchestrator.state["evaluation"]
    if evaluation is None:
        raise ValueError(f"{run_dir}: the run has not been evaluated (finish it with rcgrasp train --resume)")
    rows = read_rows(run_dir / "metrics.csv")
    # the fused run's chained grasp is trained (and measured) in its whole-motion phase
    chained = {"whole"} if experiment == "fused" else {"baseline"}
    return dict(success_rate=evaluation["success_rate"], env_steps=orchestrator.state["total_steps"],
                steps_to_80pct=steps_to(rows, chained, 0.8), mean_episode_steps=evaluation["mean_steps"],
                demo_mean_episode_steps=evaluation["demo_mean_steps"], run_dir=str(run_dir),
                demos=orchestrator.state["demos"],
                success_rate_before_whole=(orchestrator.state.get("evaluation_before_whole") or {}).get("success_rate"))


def kept_rows(out: Path, preset: str, running: list[str]) -> dict:
    """The rows of an earlier results file of the same preset for the experiments not run now."""
    if not out.exists():
        return {}
    earlier = json.loads(out.read_text())
    if earlier.get("preset") != preset:
        return {}
    # rows written before they carried their own commit take the file's
    return {name: {"commit": earlier.get("commit", "unknown"), **row}
            for name, row in earlier.get("experiments", {}).items() if name not in running}


def expert_reference(preset: str, results: dict) -> dict:
    """The IK expert on the final evaluation's seeded episodes, in the experiments' figures."""
    config = OrchestratorConfig.preset_config(preset)
    demo_mean = next(iter(results.values()))["demo_mean_episode_steps"] if results else 0.0
    r = evaluate_expert(config.eval_episodes, demo_mean_steps=demo_mean)
    return dict(success_rate=r["success_rate"], env_steps=0, mean_episode_steps=r["mean_steps"],
                demo_mean_episode_steps=demo_mean, outcomes=r["outcomes"], episodes=r["episodes"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--experiments", nargs="+", default=list(EXPERIMENTS), choices=EXPERIMENTS)
    parser.add_argument("--out-dir", type=Path, default=Path("runs/sample_efficiency"))
    parser.add_argument("--demos", help="an existing demo set (default: recorded by the first experiment)")
    parser.add_argument("--from-run", action="append", default=[], metavar="EXPERIMENT=DIR",
                        help="take an experiment's figures from a finished run of the same preset (e.g. the "
                             "main job's fused run) instead of running it again")
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args()
    results, demos = kept_rows(args.out, args.preset, args.experiments), args.demos
    finished = dict(item.split("=", 1) for item in args.from_run)
    for experiment in args.experiments:
        print(f"== {experiment} ({args.preset} preset)", flush=True)
        if experiment in finished:
            run = Orchestrator.resume(finished[experiment])
            results[experiment] = figures(experiment, run, Path(finished[experiment]))
            # the run's own record; runs from before it was kept have none (and no wall time)
            results[experiment]["commit"] = commits_label(run.state["commits"])
            if run.state["commits"]:
                results[experiment]["wall_s"] = round(run.state["wall_s"])
        else:
            results[experiment] = run_experiment(args.preset, experiment, args.out_dir / experiment, demos)
            results[experiment]["commit"] = COMMIT
        demos = results[experiment]["demos"]
        r = results[experiment]
        print(f"{experiment}: success {r['success_rate']:.1%} after {r['env_steps']} env steps, "
              f"80% at {r['steps_to_80pct']}, {r['mean_episode_steps']:.1f} steps per episode "
              f"(demos {r['demo_mean_episode_steps']:.1f})", flush=True)
    reference = expert_reference(args.preset, results) | {"commit": COMMIT}
    print(f"IK expert (privileged, no learning): success {reference['success_rate']:.1%}, "
          f"{reference['mean_episode_steps']:.1f} steps per episode", flush=True)
    out = dict(preset=args.preset, experiments=results, reference={"ik_expert": reference},
               machine=f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}",
               command=" ".join(["python", *sys.argv]))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
