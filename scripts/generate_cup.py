"""Generate the cup-with-handle assets: visual mesh, convex collision decomposition, metadata.

The paper grasps "a yellow cup with a handle" by its handle from one predetermined direction. We
build a mug of common proportions (8 cm across, 9.5 cm tall, a D-shaped handle whose outer bar is
the grasp target) from trimesh primitives and store the grasp frame and physical properties as
data. Because the mug is built from convex pieces (a bottom disc, a wall ring, cylinders and
spheres), its collision decomposition is exact rather than approximated: one hull for the bottom,
one per annular sector of the wall, one per handle segment. A general decomposer (CoACD, tried
first) needed 16-32 hulls that sat on the table with the wall's whole rim and still deviated
several mm; this needs 20 exact ones, and only the bottom disc touches the table (the wall starts
`FOOT` above it, like a mug's foot ring), which keeps contact-rich steps cheap. Run from the
repository root:

    python scripts/generate_cup.py

and commit the outputs under ms_rcgrasp/assets/objects/cup/.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

OUT_DIR = Path(__file__).resolve().parents[1] / "ms_rcgrasp" / "assets" / "objects" / "cup"

# Cup frame: origin at the centre of the bottom face, z up, handle on +x.
OUTER_RADIUS = 0.040
WALL = 0.004
HEIGHT = 0.095
BOTTOM = 0.006
HANDLE_RADIUS = 0.006  # tube radius of the handle
HANDLE_BAR_X = 0.068  # axis of the outer vertical bar, from the cup axis
HANDLE_Z = (0.024, 0.076)  # heights of the handle's lower and upper arms
GRASP_Z = 0.055  # the grasp point on the bar, in its upper half
GRASP_TILT = np.deg2rad(30.0)
"""the approach points this far below horizontal (the hand comes from above and outside): at a
horizontal approach to the bar's middle the wrist (link6, radius 3.2 cm) and the gripper base
(2.5 cm below the TCP) passed the pre-grasp pose 1-2 cm above the table, and 70% of the
BC-cloned Task 1 rollouts ended touching it; tilted, the pre-grasp is 10.5 cm high and the wrist
8.5 cm above the TCP (docs/tasks.md, "The grasp")"""
SECTIONS = 48
FOOT = 0.002  # the wall stops this far above the table: only the bottom disc stands on it
WALL_SECTORS = 16  # convex hulls in the wall ring

MASS = 0.30  # kg, a ceramic mug
STATIC_FRICTION = 0.8
DYNAMIC_FRICTION = 0.6
RESTITUTION = 0.0
COLOR = (0.95, 0.80, 0.10, 1.0)  # the paper's yellow cup



def cylinder_between(a, b, radius: float) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=radius, segment=np.array([a, b], dtype=float), sections=24)


def handle_parts() -> list[trimesh.Trimesh]:
    """A D-shaped handle: two horizontal arms from inside the wall to the vertical outer bar."""
    z0, z1 = HANDLE_Z
    inner_x = OUTER_RADIUS - WALL / 2
    parts = [
        cylinder_between((HANDLE_BAR_X, 0, z0), (HANDLE_BAR_X, 0, z1), HANDLE_RADIUS),
        cylinder_between((inner_x, 0, z0), (HANDLE_BAR_X, 0, z0), HANDLE_RADIUS),
        cylinder_between((inner_x, 0, z1), (HANDLE_BAR_X, 0, z1), HANDLE_RADIUS),
    ]
    for z in (z0, z1):
        corner = trimesh.creation.icosphere(subdivisions=2, radius=HANDLE_RADIUS)
        corner.apply_translation((HANDLE_BAR_X, 0, z))
        parts.append(corner)
    return parts


def bottom_part() -> trimesh.Trimesh:
    bottom = trimesh.creation.cylinder(radius=OUTER_RADIUS - WALL / 2, height=BOTTOM, sections=SECTIONS)
    bottom.apply_translation((0, 0, BOTTOM / 2))
    return bottom


def cup_parts() -> list[trimesh.Trimesh]:
    wall_height = HEIGHT - FOOT
    wall = trimesh.creation.annulus(r_min=OUTER_RADIUS - WALL, r_max=OUTER_RADIUS, height=wall_height,
                                    sections=SECTIONS)
    wall.apply_translation((0, 0, FOOT + wall_height / 2))
    return [wall, bottom_part(), *handle_parts()]


def wall_sector(a0: float, a1: float) -> trimesh.Trimesh:
    """Convex hull of one annular sector: the outer arc sampled, the inner arc as its chord."""
    outer = [(OUTER_RADIUS * np.cos(a), OUTER_RADIUS * np.sin(a)) for a in np.linspace(a0, a1, 4)]
    inner = [((OUTER_RADIUS - WALL) * np.cos(a), (OUTER_RADIUS - WALL) * np.sin(a)) for a in (a0, a1)]
    points = [(x, y, z) for x, y in outer + inner for z in (FOOT, HEIGHT)]
    return trimesh.Trimesh(points).convex_hull


def decompose() -> list[trimesh.Trimesh]:
    """Exact convex pieces: bottom disc, wall sectors, handle bar, handle arms with their corners."""
    angles = np.linspace(0, 2 * np.pi, WALL_SECTORS + 1)
    bar, arm0, arm1, corner0, corner1 = handle_parts()
    arms = [trimesh.util.concatenate([arm, corner]).convex_hull for arm, corner in ((arm0, corner0), (arm1, corner1))]
    return [bottom_part(), *[wall_sector(a, b) for a, b in zip(angles[:-1], angles[1:])], bar.convex_hull, *arms]


def write_obj(parts: list[trimesh.Trimesh], path: Path) -> None:
    """One OBJ, one object per convex hull, so SAPIEN loads each as its own convex shape."""
    lines = [f"# generated by scripts/generate_cup.py ({len(parts)} parts)"]
    offset = 1
    for i, part in enumerate(parts):
        lines.append(f"o part_{i}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in part.vertices]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in part.faces]
        offset += len(part.vertices)
    path.write_text("\n".join(lines) + "\n")


def metadata(hulls: list[trimesh.Trimesh]) -> dict:
    volume = float(sum(h.volume for h in hulls))
    return {
        "frame": "cup frame: origin at the centre of the bottom face, z up, handle toward +x",
        "mass": MASS,
        "collision_volume": volume,
        "density": MASS / volume,
        "static_friction": STATIC_FRICTION,
        "dynamic_friction": DYNAMIC_FRICTION,
        "restitution": RESTITUTION,
        "color": list(COLOR),
        "outer_radius": OUTER_RADIUS,
        "height": HEIGHT,
        "handle": {"bar_x": HANDLE_BAR_X, "tube_radius": HANDLE_RADIUS, "z": list(HANDLE_Z)},
        "grasp": {
            "point": [HANDLE_BAR_X, 0.0, GRASP_Z],
            "approach_direction": [-float(np.cos(GRASP_TILT)), 0.0, -float(np.sin(GRASP_TILT))],
            "closing_axis": [0.0, 1.0, 0.0],
            "pregrasp_distance": 0.10,
            "grasp_width": 2 * HANDLE_RADIUS,
            "doc": "approach_direction is where the hand's z axis points at the grasp (toward the cup "
            "axis); closing_axis is the fingers' travel axis; the pre-grasp pose of Task 1 lies "
            "pregrasp_distance back along the approach direction from the grasp point",
        },
        "collision": {"parts": len(hulls), "wall_sectors": WALL_SECTORS, "foot": FOOT},
    }


def main() -> None:
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    visual = trimesh.util.concatenate(cup_parts())
    visual.export(OUT_DIR / "cup_visual.obj")
    handle = trimesh.util.concatenate(handle_parts())
    handle.export(OUT_DIR / "handle.obj")
    hulls = decompose()
    write_obj(hulls, OUT_DIR / "cup_collision.obj")
    (OUT_DIR / "cup.json").write_text(json.dumps(metadata(hulls), indent=2) + "\n")
    print(f"wrote {OUT_DIR}: visual {len(visual.faces)} faces, {len(hulls)} convex hulls")


if __name__ == "__main__":
    main()
