"""The `rcgrasp` command: one subcommand per job, each module owning its own arguments."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence


def _render(args: argparse.Namespace) -> int:
    from .render import render_scene

    path = render_scene(args.out, seed=args.seed, env_id=args.env)
    print(f"wrote {path}")
    return 0


def _add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="render the arm, table, cup and grasp axis to a PNG (SAPIEN CPU renderer)")
    p.add_argument("--out", default="scene.png", help="output PNG path (default: scene.png)")
    p.add_argument("--seed", type=int, default=0, help="episode seed: cup position and yaw, arm noise")
    p.add_argument("--env", default=None, help="environment id to render (default: the shared scene)")
    p.set_defaults(func=_render)


def _run(args: argparse.Namespace) -> int:
    from .pipeline import run_pipeline

    summary = run_pipeline(args.out, episodes=args.episodes, demos=args.demos, seed=args.seed)
    return 0 if summary["success_rate"] > 0 else 1


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="the main job: render, scripted IK grasps, a recorded demo set "
                                   "(learning lands with the orchestrator)")
    p.add_argument("--out", default="runs/main", help="output folder (default: runs/main)")
    p.add_argument("--episodes", type=int, default=5, help="seeded expert episodes to run (default: 5)")
    p.add_argument("--demos", type=int, default=10, help="demonstrations to record (default: 10; 0 skips)")
    p.add_argument("--seed", type=int, default=0, help="first episode seed")
    p.set_defaults(func=_run)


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


BENCHMARKS = {"env": "env_step", "teleop": "teleop"}


def _zenoh_args(p: argparse.ArgumentParser, default_role: str) -> None:
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to, e.g. tcp/HOST:7447 (repeatable)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    p.add_argument("--mode", choices=["peer", "client"], default="peer", help="Zenoh mode (client: via a router)")
    p.set_defaults(zenoh_role=default_role)


def _zenoh_config(args: argparse.Namespace):
    from .transport import DEFAULT_ENDPOINT, ZenohConfig

    connect, listen = args.connect or [], args.listen or []
    if not connect and not listen:
        (listen if args.zenoh_role == "listen" else connect).append(DEFAULT_ENDPOINT)
    return ZenohConfig(mode=args.mode, connect=connect, listen=listen)


def _teleop(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .teleop.client import TeleopClient, TeleopConfig

    config = TeleopConfig(session=args.session, out=Path(args.out), seed=args.seed, lockstep=args.lockstep,
                          max_episodes=args.episodes, zenoh=_zenoh_config(args), operator_id=args.operator_id)
    finished = TeleopClient(config).run()
    print(f"{len(finished)} episodes recorded, {sum(f['success'] for f in finished)} successful, in {args.out}")
    return 0


def _add_teleop(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("teleop", help="headless teleop client: follows operator targets from Zenoh, records MCAP demos")
    p.add_argument("--session", default="default", help="session name in the Zenoh keys rcgrasp/teleop/<session>/...")
    p.add_argument("--out", default="demos", help="folder for episode_*.mcap recordings")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode (then +1 per episode)")
    p.add_argument("--episodes", type=int, default=None, help="stop after this many episodes (default: serve forever)")
    p.add_argument("--lockstep", action="store_true",
                   help="wait for the operator's answer to every state instead of running in real time")
    p.add_argument("--operator-id", default="unknown", help="who operates, stored in each episode's metadata")
    _zenoh_args(p, "listen")
    p.set_defaults(func=_teleop)


def _operator(args: argparse.Namespace) -> int:
    from .teleop.operator import OperatorConfig, run_operator

    ended = run_operator(OperatorConfig(session=args.session, episodes=args.episodes, seed=args.seed,
                                        zenoh=_zenoh_config(args)))
    print(f"operator done: {ended} episodes")
    return 0


def _add_operator(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("operator", help="scripted human-like operator: sees the state topic, publishes targets")
    p.add_argument("--session", default="default")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--seed", type=int, default=0, help="seed of the operator's noise")
    _zenoh_args(p, "connect")
    p.set_defaults(func=_operator)


def _demos(args: argparse.Namespace) -> int:
    import json

    from .teleop import demos

    if args.action == "record":
        summary = demos.record_demos(args.dir, episodes=args.episodes, seed=args.seed, endpoint=args.endpoint)
        print(demos.format_summary(summary))
        return 0 if summary["successful"] > 0 else 1
    if args.action == "info":
        summary = demos.DemoSet(args.dir).summary()
        print(json.dumps(summary, indent=2) if args.json else demos.format_summary(summary))
        return 0
    path = demos.export_maniskill(args.dir, args.out)
    print(f"wrote {path} and its .json")
    return 0


def _add_demos(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demos", help="demonstration sets: record (client + scripted operator), info, export")
    p.add_argument("action", choices=["record", "info", "export"])
    p.add_argument("dir", nargs="?", default="demos", help="the set's folder (default: demos)")
    p.add_argument("--episodes", type=int, default=50, help="record: episodes (the paper's set has 50)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447", help="record: the client's Zenoh listen endpoint")
    p.add_argument("--format", choices=["maniskill"], default="maniskill", help="export: the target format")
    p.add_argument("--out", default=None,
                   help="record: the set's folder (same as DIR); export: output folder (default: DIR/maniskill)")
    p.add_argument("--json", action="store_true", help="info: print JSON")
    p.set_defaults(func=_demos)


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark from benchmarks/ (results go to benchmarks/results/)")
    p.add_argument("name", choices=sorted(BENCHMARKS),
                   help="env: env step rate against PickCube-v1; teleop: loop rate and latency against the bare env")
    p.add_argument("args", nargs=argparse.REMAINDER, help="arguments passed to the benchmark script")
    p.set_defaults(func=_bench)


SUBCOMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    _add_run, _add_render, _add_teleop, _add_operator, _add_demos, _add_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rcgrasp",
        description="6-DOF grasping learned from reward-consistent demonstrations (ManiSkill 3 plugin).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    import logging

    logging.basicConfig(level=logging.INFO, format="[%(name)s] %(message)s")
    args = build_parser().parse_args(argv)
    if getattr(args, "action", None) == "record" and args.out is not None:
        args.dir = args.out
    elif getattr(args, "action", None) == "export" and args.out is None:
        from pathlib import Path

        args.out = str(Path(args.dir) / "maniskill")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
