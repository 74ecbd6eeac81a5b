"""The `rcgrasp` command (also `python -m orchestrator`): the curriculum's `train` and `eval` here, the
other subcommands in `commands.py`. It lives above the plugin: it composes `ms_rcgrasp`, `workers`
and the orchestrator, and nothing in `ms_rcgrasp` imports it."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from ms_rcgrasp.rl.variants import POLICY_VARIANTS
from ms_rcgrasp.transport import add_security_arguments, security_from_arguments

from .commands import TOOL_SUBCOMMANDS
from .config import EXPERIMENTS, OrchestratorConfig


def _train(args: argparse.Namespace) -> int:
    try:
        return _train_or_resume(args)
    except ValueError as exc:  # bad preset, config, checkpoint or run directory: say which, touch nothing
        raise SystemExit(f"rcgrasp train: {exc}") from None


def _train_or_resume(args: argparse.Namespace) -> int:
    from .run import Orchestrator

    if args.resume:
        if args.policy or args.seed is not None:
            raise SystemExit("rcgrasp train: a run keeps the policy variant and seed it started with; --policy and "
                             "--seed need a new --run-dir")
        orchestrator = Orchestrator.resume(args.resume, trust_checkpoint=args.trust_checkpoint, listen=args.listen,
                                           workers=args.workers, security=security_from_arguments(args))
    else:
        if not args.run_dir:
            raise SystemExit("rcgrasp train: give --run-dir DIR (or --resume DIR)")
        if (Path(args.run_dir) / "checkpoint.pt").exists():
            raise SystemExit(f"rcgrasp train: {args.run_dir} holds a run already; continue it with --resume "
                             f"{args.run_dir} or pick another --run-dir (nothing was touched)")
        orchestrator = Orchestrator(train_config(args), args.run_dir, demos=args.demos, listen=args.listen, workers=args.workers,
                                    security=security_from_arguments(args))
    report = orchestrator.run()
    print(report.read_text())
    return 0


def train_config(args: argparse.Namespace) -> OrchestratorConfig:
    """The preset or `--config` file with the command line's `--experiment`, `--policy` and `--seed`."""
    if args.seed is not None and args.seed < 0:
        raise SystemExit(f"rcgrasp train: --seed must be >= 0, got {args.seed}")
    config = OrchestratorConfig.load(args.config) if args.config else OrchestratorConfig.preset_config(args.preset)
    return config.overridden(args.experiment, args.policy, args.seed)


def add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="the paper's curriculum end to end: demos, Tasks 1-3 in stages, whole motion, "
                                     "evaluation, report (resumable)")
    p.add_argument("--preset", default="quick", help="quick (the README's main job), family (quick over the training mugs), goal (quick with a longer selected whole stage), family-goal, family-centered (family-goal with Task 3's centred-success bonus), goal-pools (goal with 4x the pools), goal-precision, paper, smoke")
    p.add_argument("--config", help="an orchestrator config JSON instead of a preset")
    p.add_argument("--run-dir", help="the run directory (checkpoints, metrics, plots, report)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint")
    p.add_argument("--experiment", choices=EXPERIMENTS, help="fused (default), or a baseline of the paper")
    p.add_argument("--policy", choices=sorted(POLICY_VARIANTS),
                   help="policy variant (default: the preset's): pose63 / pose63+rel are learned policies; hint and "
                        "residual put the teleop IK law among the inputs or in the action path (labelled helpers)")
    p.add_argument("--seed", type=int, help="the training seed (default: the preset's, 0): policies, workers' "
                                           "episodes and sampling; the demo, evaluation and test seeds stay fixed")
    p.add_argument("--workers", type=int, help="local rollout workers (default: the preset's; 0: remote only)")
    p.add_argument("--demos", help="an existing demo set (default: record the preset's with the scripted operator)")
    p.add_argument("--listen", help="learner endpoint for remote workers, e.g. tcp/0.0.0.0:7447 (default: a free "
                                    "loopback port)")
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="with --resume: read a checkpoint written before the safe format (it may run code: only a "
                        "run you made yourself)")
    add_security_arguments(p, local_workers=True)
    p.set_defaults(func=_train)


def _eval(args: argparse.Namespace) -> int:
    from ms_rcgrasp.perception.config import perceived_env_kwargs
    from ms_rcgrasp.rl.evaluation import evaluate
    from ms_rcgrasp.seeds import EVALUATION, SeedRange

    from .run_state import learned_policies

    run_dir = Path(args.dir)
    if args.processes < 1:
        raise SystemExit(f"rcgrasp eval: --processes must be >= 1, got {args.processes}")
    if args.seed_base is not None and args.seed_base < 0:
        raise SystemExit(f"rcgrasp eval: --seed-base must be a seed >= 0, got {args.seed_base}")
    try:
        config, state, policies = learned_policies(run_dir)
    except ValueError as exc:
        raise SystemExit(f"rcgrasp eval: {exc}") from None
    seeds = EVALUATION if args.seed_base is None else SeedRange(f"from {args.seed_base}", args.seed_base, args.episodes)
    out = Path(args.out) if args.out else run_dir / ("eval.json" if args.seed_base is None else f"eval_seed{args.seed_base}.json")
    env_kwargs = state.evaluation_env_kwargs(config.train)
    if args.perceived:
        try:
            env_kwargs.update(perceived_env_kwargs(args.cameras, args.every))
        except ValueError as exc:
            raise SystemExit(f"rcgrasp eval: {exc}") from None
        out = out.with_name(out.stem + "_perceived.json") if not args.out else out
    result = evaluate(policies, args.episodes, single_policy=config.experiment != "fused",
                      demo_mean_steps=state.demo_mean_steps, seeds=seeds,
                      video_dir=run_dir / "videos" if args.video else None, env_kwargs=env_kwargs,
                      processes=args.processes, records=args.records is not None)
    if args.records is not None:
        records = result.pop("records")
        Path(args.records).write_text("".join(json.dumps(r) + "\n" for r in records))
        print(f"wrote {len(records)} episode records to {args.records}", file=sys.stderr)
    print(json.dumps(result, indent=1))
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}", file=sys.stderr)
    return 0


def add_eval(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluate a run's learned chained policy on seeded episodes (needs only the run "
                                    "directory: no demo set)")
    p.add_argument("dir", help="the run directory")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed-base", type=int, default=None,
                   help="first episode seed (default: the evaluation range, the seeds the run was judged on)")
    p.add_argument("--out", help="result file (default: the run's eval.json; eval_seed<N>.json with --seed-base, "
                                 "so the run's own evaluation stays)")
    p.add_argument("--video", action="store_true", help="also write videos of the first episodes (RecordEpisode)")
    p.add_argument("--records", metavar="FILE.jsonl",
                   help="also write each episode's record, one JSON line each: seed, shape, outcome, steps per "
                        "task, the hand's speed and place at each handover, the hold test's lift and placement")
    p.add_argument("--processes", type=int, default=1,
                   help="processes sharing the episodes (each its own env; the records are the same; default 1)")
    p.add_argument("--perceived", action="store_true",
                   help="the state's target entries from the depth cameras' pose estimates, not the simulator "
                        "(until the first confident estimate: the workspace prior; counted in the result)")
    p.add_argument("--cameras", type=int, choices=(1, 2), default=2, help="with --perceived: depth cameras fused")
    p.add_argument("--every", type=int, default=10,
                   help="with --perceived: re-estimate every N steps (tracked from the last estimate; 0: at the start only)")
    p.set_defaults(func=_eval)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rcgrasp",
        description="6-DOF grasping learned from reward-consistent demonstrations (ManiSkill 3 plugin).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    add_train(sub)
    add_eval(sub)
    for add in TOOL_SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="[%(name)s] %(message)s")
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
