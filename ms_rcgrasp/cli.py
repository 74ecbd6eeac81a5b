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
    from .pipeline import run_scripted_grasps

    summary = run_scripted_grasps(args.out, episodes=args.episodes, seed=args.seed)
    return 0 if summary["success_rate"] > 0 else 1


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="the main job: render the scene and run the scripted IK expert through "
                                   "the chained grasp (learning lands with the orchestrator)")
    p.add_argument("--out", default="runs/main", help="output folder (default: runs/main)")
    p.add_argument("--episodes", type=int, default=5, help="seeded episodes to run (default: 5)")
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


BENCHMARKS = {"env": "env_step"}


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark from benchmarks/ (results go to benchmarks/results/)")
    p.add_argument("name", choices=sorted(BENCHMARKS), help="env: env step rate against PickCube-v1")
    p.add_argument("args", nargs=argparse.REMAINDER, help="arguments passed to the benchmark script")
    p.set_defaults(func=_bench)


SUBCOMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (_add_run, _add_render, _add_bench)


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
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
