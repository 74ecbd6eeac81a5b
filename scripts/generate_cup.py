"""Generate the cup-with-handle assets: visual mesh, convex collision decomposition, metadata.

The paper grasps "a yellow cup with a handle" by its handle from one predetermined direction. We
build a mug of common proportions (8 cm across, 9.5 cm tall, a D-shaped handle whose outer bar is
the grasp target) from trimesh primitives and store the grasp frame and physical properties as
data (`ms_rcgrasp/objects/mug_family.py`: the default `MugParameters`). Because the mug is built
from convex pieces (a bottom disc, a wall ring, cylinders and spheres), its collision
decomposition is exact rather than approximated: one hull for the bottom, one per annular sector
of the wall, one per handle segment. A general decomposer (CoACD, tried first) needed 16-32 hulls
that sat on the table with the wall's whole rim and still deviated several mm; this needs 20
exact ones, and only the bottom disc touches the table (the wall starts `foot` above it, like a
mug's foot ring), which keeps contact-rich steps cheap. The default grasp tilt (30 degrees below
horizontal) keeps the wrist clear of the table at the pre-grasp pose (docs/tasks.md, "The grasp").
Run from the repository root:

    python scripts/generate_cup.py                   # the default cup -> assets/objects/cup/
    python scripts/generate_cup.py --family DIR      # the mug family's splits -> DIR/{train,test}/<name>/

and commit the default's outputs under assets/objects/cup/.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ms_rcgrasp.objects.mug_family import FAMILY_SIZES, MugParameters, family, write_mug  # noqa: E402

OUT_DIR = Path(__file__).resolve().parents[1] / "assets" / "objects" / "cup"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=OUT_DIR, help="where the default cup goes")
    parser.add_argument("--family", type=Path, help="write the mug family's train and test splits here instead")
    args = parser.parse_args()
    if args.family is None:
        data = write_mug(MugParameters(), args.out)
        print(f"wrote {args.out}: {data['collision']['parts']} convex hulls")
        return
    for split in FAMILY_SIZES:
        for params in family(split):
            write_mug(params, args.family / split / params.name)
        print(f"wrote {FAMILY_SIZES[split]} {split} mugs under {args.family / split}")


if __name__ == "__main__":
    main()
