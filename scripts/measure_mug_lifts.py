"""Measure which of the mug family's candidates the scripted expert's grasp can lift.

A two-finger grasp on a handle carries a mug only when the pads' friction holds the torque of its
weight, which acts beside the bar: heavy, slippery mugs with thin bars and shallow approaches turn
out of the grasp. No rule on the parameters separates them cleanly (docs/tasks.md, *Which mugs a
handle grasp carries*), so the family keeps the mugs that lift in the simulator: the privileged
IK expert grasps each candidate on the first `--episodes` evaluation seeds (never the test seeds)
and the hold test lifts it. The verdicts go to `assets/objects/mug_family_lifts.json`, which
`mug_family.family` reads; commit it. Candidates already measured are kept unless `--again`.
Run from the repository root (about 2 s a mug):

    python scripts/measure_mug_lifts.py
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ms_rcgrasp.hold import HoldTest  # noqa: E402
from ms_rcgrasp.objects.mug_family import (FAMILY_SIZES, LIFTS_FILE, MugParameters, candidates,  # noqa: E402
                                           carried_every_time, lift_measurements, split_of, write_mug)
from ms_rcgrasp.rl.evaluation import evaluate_expert  # noqa: E402

FORMAT = 1


def measure(params: MugParameters, episodes: int) -> dict[str, int]:
    """The expert's grasps and held lifts of one mug on the first `episodes` evaluation seeds."""
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch) / params.name
        write_mug(params, folder)
        result = evaluate_expert(episodes, env_kwargs={"cup": str(folder), "target_frame": "grasp"}, hold=HoldTest())
    return {"episodes": episodes, "grasped": result["outcomes"]["success"], "held": result["held"]}


def save(mugs: dict[str, dict[str, int]], episodes: int) -> None:
    data = {"format": FORMAT, "episodes": episodes, "hold_test": asdict(HoldTest()),
            "doc": "per candidate mug of the family's stream: of `episodes` expert grasps on the first evaluation "
                   "seeds, how many closed on the handle (grasped) and carried it in the hold test (held); a mug "
                   "is in the family when held == episodes (scripts/measure_mug_lifts.py)",
            "mugs": mugs}
    scratch = LIFTS_FILE.with_suffix(".json.tmp")
    scratch.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(scratch, LIFTS_FILE)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=3, help="expert grasps per mug (evaluation seeds 0..N-1)")
    parser.add_argument("--again", action="store_true", help="measure every candidate, even those on record")
    args = parser.parse_args()
    known = {} if args.again else lift_measurements()
    mugs, full = {}, {split: 0 for split in FAMILY_SIZES}
    for params in candidates():
        if all(full[split] >= size for split, size in FAMILY_SIZES.items()):
            break
        split = split_of(params)
        if full[split] >= FAMILY_SIZES[split]:
            continue
        verdict = known.get(params.name) or measure(params, args.episodes)
        mugs[params.name] = verdict
        full[split] += carried_every_time(verdict)
        print(f"{params.name} ({split}): held {verdict['held']} of {verdict['episodes']}  "
              f"[train {full['train']}/{FAMILY_SIZES['train']}, test {full['test']}/{FAMILY_SIZES['test']}]", flush=True)
        save(mugs, args.episodes)
    print(f"wrote {LIFTS_FILE}: {len(mugs)} candidates, {sum(full.values())} in the family")


if __name__ == "__main__":
    main()
