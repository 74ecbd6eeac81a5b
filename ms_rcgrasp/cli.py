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


SUBCOMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (_add_render,)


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
