"""Measure how precisely each mug must be grasped: its grasp window along the approach and the bar.

The family keeps mugs the expert's exact grasp carries (`scripts/measure_mug_lifts.py`), but a
learned hand closes some millimetres off the point, and how far off a mug still lifts depends on
its shape (docs/tasks.md, *How precisely each mug must be grasped*). The expert's Task 3 closes
with its goal moved along the grasp frame's approach axis (`depth`) and its third axis (`normal`,
mostly along the bar), on the first `--seeds` evaluation seeds (never the test seeds), and the
judge's hold test lifts each grasp. A mug's window on an axis is the largest offset within which every grasp held (`hold.grasp_window`).
Run from the repository root:

    python scripts/measure_grasp_windows.py --cups test --out benchmarks/results/grasp_windows.json
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym  # noqa: E402

import ms_rcgrasp  # noqa: E402,F401  (registers the envs)
from ms_rcgrasp.hold import HoldTest, close_expert_grasp, grasp_window, lift_and_check  # noqa: E402
from ms_rcgrasp.objects.mug_family import family  # noqa: E402
from ms_rcgrasp.results import write_results  # noqa: E402
from ms_rcgrasp.seeds import EVALUATION  # noqa: E402
from orchestrator.provenance import source_commit  # noqa: E402

FORMAT = 1
AXES = {"normal": 0, "depth": 2}
"""the grasp frame's axes an offset moves along (`close_expert_grasp`'s offset: x, y, z)"""


def measure(cup: str, offsets_mm: list[float], seeds: int) -> dict:
    """Held grasps of one mug at each signed offset along each axis, and its window per axis."""
    env = gym.make("RCGrasp-CloseHand-v1", cup=cup, target_frame="grasp")
    try:
        result = {}
        for axis, index in AXES.items():
            held = {}
            for mm in sorted({0.0, *offsets_mm, *(-o for o in offsets_mm)}):
                offset = [0.0, 0.0, 0.0]
                offset[index] = mm / 1000
                held[mm] = [_held(env, EVALUATION.seed(i), tuple(offset)) for i in range(seeds)]
            result[axis] = dict(window_mm=grasp_window(held), held={f"{mm:+g}": sum(h) for mm, h in held.items()})
        return result
    finally:
        env.close()


def _held(env, seed: int, offset: tuple[float, float, float]) -> bool:
    close_expert_grasp(env, seed, offset)
    return bool(lift_and_check(env, HoldTest())["held"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cups", default="test", help="comma-separated: 'test' / 'train' (a split's mugs), mug names, 'default'")
    parser.add_argument("--seeds", type=int, default=3, help="expert grasps per offset (evaluation seeds 0..N-1)")
    parser.add_argument("--offsets", default="3,6,9", help="offsets to try on both sides of the point, mm")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    try:
        offsets = [float(o) for o in args.offsets.split(",")]
    except ValueError:
        parser.error(f"--offsets must be comma-separated numbers of mm, got {args.offsets!r}")
    if args.seeds < 1 or not all(o > 0 for o in offsets):
        parser.error(f"--seeds must be >= 1 and --offsets positive, got {args.seeds} and {args.offsets!r}")
    names = [name for item in args.cups.split(",")
             for name in ([p.name for p in family(item)] if item in ("train", "test") else [item])]
    mugs = {}
    for name in names:
        mugs[name] = measure(name, offsets, args.seeds)
        print(f"{name}: window {mugs[name]['depth']['window_mm']:.0f} mm along the approach, "
              f"{mugs[name]['normal']['window_mm']:.0f} mm along the bar", flush=True)
    data = dict(format=FORMAT, cups=args.cups, seeds=args.seeds, seed_range=EVALUATION.name, offsets_mm=offsets,
                hold_test=asdict(HoldTest()), commit=source_commit(),
                doc="per mug and grasp-frame axis: of `seeds` expert grasps moved by each signed offset (mm), how many "
                    "the hold test carried (held), and the largest offset within which all did (window_mm)",
                mugs=mugs)
    write_results(args.out, data)


if __name__ == "__main__":
    main()
