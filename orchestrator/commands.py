"""The `rcgrasp` subcommands around the curriculum: the tour, rendering, one task's learning,
benchmarks and certificates, and (from `data_commands.py`) teleoperation, demo sets and objects;
`train` and `eval` are in `cli.py`, which builds the command."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from .data_commands import DATA_SUBCOMMANDS

def _render(args: argparse.Namespace) -> int:
    from ms_rcgrasp.render import render_scene

    path = render_scene(args.out, seed=args.seed, env_id=args.env)
    print(f"wrote {path}")
    return 0


def _add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="render the arm, table, cup and grasp axis to a PNG (SAPIEN CPU renderer)")
    p.add_argument("--out", default="scene.png", help="output PNG path (default: scene.png)")
    p.add_argument("--seed", type=int, default=0, help="episode seed: cup position and yaw, arm noise")
    p.add_argument("--env", default=None, help="environment id to render (default: the shared scene)")
    p.set_defaults(func=_render)


def _tour(args: argparse.Namespace) -> int:
    from .tour import run_pipeline

    summary = run_pipeline(args.out, episodes=args.episodes, demos=args.demos, seed=args.seed,
                           learn_steps=args.learn_steps if args.demos > 0 else 0)
    return 0 if summary["success_rate"] > 0 else 1


def _add_tour(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tour", help="a short tour of the parts: render, scripted IK grasps, a recorded demo set, "
                                    "Task 1 learned from it by the learner and 2 workers over Zenoh")
    p.add_argument("--out", default="runs/main", help="output folder (default: runs/main)")
    p.add_argument("--episodes", type=int, default=5, help="seeded expert episodes to run (default: 5)")
    p.add_argument("--demos", type=int, default=10, help="demonstrations to record (default: 10; 0 skips)")
    p.add_argument("--seed", type=int, default=0, help="first episode seed")
    p.add_argument("--learn-steps", type=int, default=20480, help="env steps of Task 1 learning (default 20480; 0 skips)")
    p.set_defaults(func=_tour)


def _learn_task(args: argparse.Namespace) -> int:
    import json
    from dataclasses import replace

    from workers.launcher import train_distributed

    from ms_rcgrasp.rl.config import TrainConfig
    from ms_rcgrasp.tasks import TASK_ENV_IDS
    from ms_rcgrasp.transport import security_from_arguments

    config = TrainConfig.load(args.config) if args.config else TrainConfig()
    overrides = {k: v for k, v in dict(total_env_steps=args.steps, demos=args.demos, seed=args.seed).items() if v is not None}
    config = replace(config, **overrides)
    if args.env:
        config = replace(config, env=replace(config.env, env_id=args.env))
    if args.policy:
        config = replace(config, policy_variant=args.policy)
    if args.bc_steps is not None:
        config = replace(config, bc=replace(config.bc, steps=args.bc_steps))
    if args.gail is not None or args.env_weight is not None:
        mix = {k: v for k, v in dict(gail=args.gail, env=args.env_weight).items() if v is not None}
        config = replace(config, mix=replace(config.mix, **mix))
    config = TrainConfig.from_dict(config.to_dict())  # validate the combination
    config = config.with_demo_starts(tuple(t for t, env_id in TASK_ENV_IDS.items() if env_id == config.env.env_id))
    try:
        summary = train_distributed(config, workers=args.workers, out=args.out, run=args.run, listen=args.listen,
                                    security=security_from_arguments(args))
    except ValueError as exc:  # a refused endpoint, a missing certificate: one line, nothing started
        raise SystemExit(f"rcgrasp learn-task: {exc}") from None
    print(json.dumps({k: v for k, v in summary.items() if not isinstance(v, dict)}, indent=1))
    if args.eval_episodes > 0:
        _evaluate_learned(config, Path(args.out), args.eval_episodes)
    return 0 if summary["env_steps"] >= config.total_env_steps else 1


def _evaluate_learned(config, out: Path, episodes: int) -> None:
    """Seeded deterministic episodes of the policies `rcgrasp learn-task` saved, on its own env."""
    import json

    import torch

    from ms_rcgrasp.rl.evaluation import evaluate
    from ms_rcgrasp.rl.policy import RecurrentPolicy

    policies = {}
    for task, state in torch.load(out / "learner.pt", weights_only=True).items():
        policies[task] = RecurrentPolicy(config.policy_for(task))
        policies[task].load_state_dict(state["policy"])
    print(f"evaluating on {episodes} seeded episodes of {config.env.env_id} ...", flush=True)
    result = evaluate(policies, episodes, single_policy=config.single_policy, env_id=config.env.env_id,
                      env_kwargs=config.env.kwargs)
    (out / "evaluation.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


def _add_learn_task(sub: argparse._SubParsersAction) -> None:
    from ms_rcgrasp.transport import DEFAULT_ENDPOINT, add_security_arguments

    p = sub.add_parser("learn-task", help="one task's recurrent PPO (+ GAIL, BC warm start): the learner here, N local rollout "
                                     "workers over Zenoh (more can join: python -m workers.rollout --connect EP)")
    p.add_argument("--config", help="TrainConfig JSON (default: built-in defaults); the flags below override it")
    p.add_argument("--env", help="env id (default: RCGrasp-FaceGraspDirection-v1)")
    p.add_argument("--steps", type=int, help="env steps to learn from")
    p.add_argument("--workers", type=int, default=2, help="local worker processes (default 2; 0: remote only)")
    p.add_argument("--demos", help="demo set folder (for GAIL and BC)")
    p.add_argument("--bc-steps", type=int, help="behaviour-cloning warm start steps")
    p.add_argument("--policy", help="policy variant: pose63, pose63+rel (learned), hint, residual (helpers)")
    p.add_argument("--gail", type=float, help="GAIL reward weight")
    p.add_argument("--env-weight", type=float, help="env reward weight")
    p.add_argument("--seed", type=int)
    p.add_argument("--out", default="runs/learn", help="stats.jsonl, summary.json, config.json, learner.pt")
    p.add_argument("--eval-episodes", type=int, default=0,
                   help="afterwards, evaluate the learned policy deterministically on this many seeded episodes "
                        "(the same seeds every run: for comparing runs) -> evaluation.json (default 0: skip)")
    p.add_argument("--run", default="main", help="run name (Zenoh keys rcgrasp/<run>/...)")
    p.add_argument("--listen", default=DEFAULT_ENDPOINT, help=f"learner endpoint (default {DEFAULT_ENDPOINT})")
    add_security_arguments(p, local_workers=True)
    p.set_defaults(func=_learn_task)


def _bench(args: argparse.Namespace) -> int:
    import runpy
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / f"{BENCHMARKS[args.name]}.py"
    if not script.is_file():
        print(f"rcgrasp bench: {script} not found; benchmarks ship with the source tree, run from a checkout",
              file=sys.stderr)
        return 2
    sys.argv = [str(script), *args.args]
    runpy.run_path(str(script), run_name="__main__")
    return 0


BENCHMARKS = {"env": "env_step", "teleop": "teleop", "pipeline": "pipeline", "sample-efficiency": "sample_efficiency",
              "perception": "perception", "faults": "faults", "generalization": "generalization",
              "perceived-grasp": "perceived_grasp"}


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark from benchmarks/ (results go to benchmarks/results/)")
    p.add_argument("name", choices=sorted(BENCHMARKS),
                   help="env: env step rate against PickCube-v1; teleop: loop rate and latency against the bare env; "
                        "pipeline: learner + 2 workers against the sync trainer and sb3-contrib RecurrentPPO")
    p.add_argument("args", nargs=argparse.REMAINDER, help="arguments passed to the benchmark script")
    p.set_defaults(func=_bench)


def _certs(args: argparse.Namespace) -> int:
    from ms_rcgrasp import certs

    try:
        if args.action == "init":
            print(f"created the lab CA {certs.init_ca(args.dir)}; keep {args.dir}/{certs.CA_KEY} on this machine only")
        else:
            if not args.role or not args.name:
                raise ValueError("issue needs --role and --name")
            me = certs.issue(args.dir, args.role, args.name, tuple(args.host or ()))
            print(f"issued {me.common_name}: {me.cert} and {me.key} (hosts {[*certs.LOOPBACK_HOSTS, *(args.host or [])]}); "
                  f"copy them, {certs.CA_CERT} and {certs.REGISTRY} to the machine that runs it")
    except ValueError as exc:
        raise SystemExit(f"rcgrasp certs: {exc}") from None
    return 0


def _add_certs(sub: argparse._SubParsersAction) -> None:
    from ms_rcgrasp.certs import ROLES

    p = sub.add_parser("certs", help="a lab CA and per-process certificates for TLS runs across machines "
                                     "(docs/security.md)")
    p.add_argument("action", choices=["init", "issue"])
    p.add_argument("dir", help="the lab's certificate folder")
    p.add_argument("--role", choices=ROLES, help="issue: the process's role")
    p.add_argument("--name", help="issue: the process's name (letters, digits, '_', '-')")
    p.add_argument("--host", action="append", metavar="HOST",
                   help="issue: a host name or IP address peers reach it by (repeatable; localhost and 127.0.0.1 always)")
    p.set_defaults(func=_certs)


TOOL_SUBCOMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    _add_tour, _add_render, *DATA_SUBCOMMANDS, _add_learn_task, _add_bench, _add_certs)
"""the subcommands beside the curriculum (`train`, `eval` in orchestrator/cli.py), in --help's order"""
