"""A family of mugs with handles: parameters within a real kitchen's ranges, fixed train/test splits.

Every mug is built as the default cup always was (`scripts/generate_cup.py`): trimesh primitives
whose convex pieces are the exact collision decomposition (a bottom disc, annular wall sectors,
the handle's bar and arms), the grasp frame computed from the geometry, metadata as data. The
default parameters give today's cup byte for byte, so every result on it keeps its meaning.

The splits are a rule, not a list: a mug's name is a hash of its parameters, and the hash decides
its split (`split_of`), so a shape can never be in both and anyone regenerates the same family
(`family("train")`, `family("test")`).

A mug joins the family only if the scripted expert's grasp carries it in the hold test's lift.
Geometry cannot promise that (a heavy, slippery mug on a thin bar turns out of the 40 N grasp), so
it is measured in the simulator by `scripts/measure_mug_lifts.py` and committed as data
(`LIFTS_FILE`), as the default cup's meshes are.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import asdict, dataclass, fields
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

from ..paths import ASSET_DIR

SECTIONS = 48
WALL_SECTORS = 16
RESTITUTION = 0.0
COLOR = (0.95, 0.80, 0.10, 1.0)  # the paper's yellow cup
FINGER_CLEARANCE = 0.012
"""the least gap (m) between the wall and the handle bar's inner side: a finger must pass through it"""
TEST_SHARE = 5
"""one hash in this many puts a mug in the test split"""


@dataclass(frozen=True)
class MugParameters:
    """One mug, in its frame: origin at the centre of the bottom face, z up, handle toward +x
    (turned by `handle_yaw`). Lengths in m, angles in rad."""

    outer_radius: float = 0.040
    height: float = 0.095
    wall: float = 0.004
    bottom: float = 0.006
    foot: float = 0.002
    """the wall stops this far above the table: only the bottom disc stands on it"""
    handle_radius: float = 0.006
    """the handle's tube radius (the grasp is 2x this wide)"""
    handle_offset: float = 0.028
    """the bar's axis, out from the wall's outer surface"""
    handle_low: float = 0.024
    handle_high: float = 0.076
    """heights of the handle's lower and upper arms"""
    handle_yaw: float = 0.0
    """the handle's angle about the mug's axis (0: on +x)"""
    grasp_height: float = 0.055
    """the grasp point's height on the bar"""
    grasp_tilt: float = float(np.deg2rad(30.0))
    """the approach points this far below horizontal (the hand comes from above and outside)"""
    mass: float = 0.30
    static_friction: float = 0.8
    dynamic_friction: float = 0.6

    @property
    def bar_x(self) -> float:
        return self.outer_radius + self.handle_offset

    @property
    def name(self) -> str:
        """`mug-` and 8 hex digits of the parameters' hash (the default is `default`)."""
        return "default" if self == MugParameters() else f"mug-{_digest(self)[:8]}"

    def problems(self) -> list[str]:
        """What makes these parameters not a mug the tasks can grasp ([] when they are)."""
        found = [f"{f.name} {getattr(self, f.name):.4f} outside [{lo:.4f}, {hi:.4f}]"
                 for f in fields(self) for lo, hi in [RANGES[f.name]] if not lo - 1e-9 <= getattr(self, f.name) <= hi + 1e-9]
        if self.handle_offset - self.handle_radius < FINGER_CLEARANCE:
            found.append(f"the gap between wall and bar ({self.handle_offset - self.handle_radius:.4f} m) is narrower "
                         f"than a finger ({FINGER_CLEARANCE} m)")
        if not self.bottom + self.handle_radius <= self.handle_low < self.handle_high <= self.height - self.handle_radius:
            found.append("the handle's arms must lie between the bottom and the rim")
        if not self.handle_low + 2 * self.handle_radius <= self.grasp_height <= self.handle_high - 2 * self.handle_radius:
            found.append("the grasp point must lie on the bar, clear of the arms")
        if self.dynamic_friction > self.static_friction:
            found.append("dynamic friction above static friction")
        return found


RANGES: dict[str, tuple[float, float]] = {
    "outer_radius": (0.035, 0.050),  # 7-10 cm across
    "height": (0.080, 0.115),
    "wall": (0.003, 0.006),
    "bottom": (0.005, 0.008),
    "foot": (0.001, 0.003),
    "handle_radius": (0.005, 0.008),
    "handle_offset": (0.020, 0.035),
    "handle_low": (0.015, 0.040),
    "handle_high": (0.060, 0.100),
    "handle_yaw": (float(np.deg2rad(-30.0)), float(np.deg2rad(30.0))),
    "grasp_height": (0.035, 0.080),
    "grasp_tilt": (float(np.deg2rad(20.0)), float(np.deg2rad(40.0))),
    "mass": (0.20, 0.45),  # porcelain to stoneware
    "static_friction": (0.6, 1.0),  # glazed ceramic against rubber finger pads
    "dynamic_friction": (0.45, 0.75),
}
"""each parameter's range, as a kitchen's mugs have them (the default mug lies inside every one)"""


def _digest(params: MugParameters) -> str:
    canonical = json.dumps({k: round(v, 6) for k, v in asdict(params).items()}, sort_keys=True)
    return hashlib.sha256(canonical.encode()).hexdigest()


def split_of(params: MugParameters) -> str:
    """'train' or 'test', decided by the parameters' hash alone."""
    return "test" if int(_digest(params)[:8], 16) % TEST_SHARE == 0 else "train"


def sample(rng: np.random.Generator) -> MugParameters:
    """A mug drawn uniformly within the ranges, its arm and grasp heights scaled to its height."""
    draw = {name: float(rng.uniform(lo, hi)) for name, (lo, hi) in RANGES.items()}
    height = draw["height"]
    draw["handle_low"] = float(np.clip(height * rng.uniform(0.22, 0.30), *RANGES["handle_low"]))
    draw["handle_high"] = float(np.clip(height * rng.uniform(0.75, 0.85), *RANGES["handle_high"]))
    span = draw["handle_high"] - draw["handle_low"]
    draw["grasp_height"] = float(np.clip(draw["handle_low"] + span * rng.uniform(0.45, 0.65), *RANGES["grasp_height"]))
    draw["dynamic_friction"] = float(np.clip(draw["static_friction"] * 0.75, *RANGES["dynamic_friction"]))
    return MugParameters(**draw)


FAMILY_SIZES = {"train": 64, "test": 16}
FAMILY_SEED = 20261217
LIFTS_FILE = ASSET_DIR / "objects" / "mug_family_lifts.json"
"""the expert's measured lifts of the family's candidates (`scripts/measure_mug_lifts.py`)"""


def candidates() -> Iterator[MugParameters]:
    """The geometrically valid draws of the family's fixed stream, in order (an endless stream)."""
    rng = np.random.default_rng(FAMILY_SEED)
    while True:
        params = sample(rng)
        if not params.problems():
            yield params


def family(split: str) -> list[MugParameters]:
    """The split's mugs: the candidates of that split the expert's grasp lifts, in order, until
    the split is full."""
    if split not in FAMILY_SIZES:
        raise ValueError(f"mug family split must be one of {sorted(FAMILY_SIZES)}, got {split!r}")
    found = []
    for params in candidates():
        if split_of(params) == split and lifted(params):
            found.append(params)
            if len(found) == FAMILY_SIZES[split]:
                return found


def lifted(params: MugParameters) -> bool:
    """Whether the expert's grasp lifted the mug on every measured seed (`LIFTS_FILE`)."""
    verdict = lift_measurements().get(params.name)
    if verdict is None:
        raise ValueError(f"{params.name} has no lift measurement in {LIFTS_FILE}: the ranges or the stream "
                         f"changed, so run `python scripts/measure_mug_lifts.py` and commit its output")
    return carried_every_time(verdict)


def carried_every_time(verdict: dict[str, int]) -> bool:
    """The family's rule on one measurement: every measured grasp carried the mug."""
    return verdict["held"] == verdict["episodes"]


@lru_cache(maxsize=1)
def lift_measurements() -> dict[str, dict[str, int]]:
    """Per candidate's name: how many of the measured episodes the expert grasped and carried."""
    data = json.loads(LIFTS_FILE.read_text()) if LIFTS_FILE.is_file() else {"mugs": {}}
    return data["mugs"]


# ---------------------------------------------------------------- geometry
def _cylinder_between(a, b, radius: float) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=radius, segment=np.array([a, b], dtype=float), sections=24)


def _yaw(params: MugParameters) -> np.ndarray:
    c, s = np.cos(params.handle_yaw), np.sin(params.handle_yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def handle_parts(params: MugParameters) -> list[trimesh.Trimesh]:
    """A D-shaped handle: two horizontal arms from inside the wall to the vertical outer bar."""
    p, z0, z1 = params, params.handle_low, params.handle_high
    inner_x = p.outer_radius - p.wall / 2
    parts = [
        _cylinder_between((p.bar_x, 0, z0), (p.bar_x, 0, z1), p.handle_radius),
        _cylinder_between((inner_x, 0, z0), (p.bar_x, 0, z0), p.handle_radius),
        _cylinder_between((inner_x, 0, z1), (p.bar_x, 0, z1), p.handle_radius),
    ]
    for z in (z0, z1):
        corner = trimesh.creation.icosphere(subdivisions=2, radius=p.handle_radius)
        corner.apply_translation((p.bar_x, 0, z))
        parts.append(corner)
    if p.handle_yaw:
        turn = np.eye(4)
        turn[:3, :3] = _yaw(p)
        for part in parts:
            part.apply_transform(turn)
    return parts


def _bottom_part(params: MugParameters) -> trimesh.Trimesh:
    bottom = trimesh.creation.cylinder(radius=params.outer_radius - params.wall / 2, height=params.bottom,
                                       sections=SECTIONS)
    bottom.apply_translation((0, 0, params.bottom / 2))
    return bottom


def visual_parts(params: MugParameters) -> list[trimesh.Trimesh]:
    wall_height = params.height - params.foot
    wall = trimesh.creation.annulus(r_min=params.outer_radius - params.wall, r_max=params.outer_radius,
                                    height=wall_height, sections=SECTIONS)
    wall.apply_translation((0, 0, params.foot + wall_height / 2))
    return [wall, _bottom_part(params), *handle_parts(params)]


def _wall_sector(params: MugParameters, a0: float, a1: float) -> trimesh.Trimesh:
    """Convex hull of one annular sector: the outer arc sampled, the inner arc as its chord."""
    r, inner = params.outer_radius, params.outer_radius - params.wall
    outer = [(r * np.cos(a), r * np.sin(a)) for a in np.linspace(a0, a1, 4)]
    chord = [(inner * np.cos(a), inner * np.sin(a)) for a in (a0, a1)]
    points = [(x, y, z) for x, y in outer + chord for z in (params.foot, params.height)]
    return trimesh.Trimesh(points).convex_hull


def collision_hulls(params: MugParameters) -> list[trimesh.Trimesh]:
    """Exact convex pieces: bottom disc, wall sectors, handle bar, handle arms with their corners."""
    angles = np.linspace(0, 2 * np.pi, WALL_SECTORS + 1)
    bar, arm0, arm1, corner0, corner1 = handle_parts(params)
    arms = [trimesh.util.concatenate([arm, corner]).convex_hull for arm, corner in ((arm0, corner0), (arm1, corner1))]
    return [_bottom_part(params), *[_wall_sector(params, a, b) for a, b in zip(angles[:-1], angles[1:])],
            bar.convex_hull, *arms]


def grasp_frame(params: MugParameters) -> dict:
    """The grasp on the bar: its point, where the hand points (toward the mug's axis, tilted
    down), the fingers' closing axis (along the arms' normal), all turned with the handle."""
    turn = _yaw(params)
    point = turn @ np.array([params.bar_x, 0.0, params.grasp_height])
    approach = turn @ np.array([-np.cos(params.grasp_tilt), 0.0, -np.sin(params.grasp_tilt)])
    closing = turn @ np.array([0.0, 1.0, 0.0])
    return {"point": [float(x) for x in point], "approach_direction": [float(x) for x in approach],
            "closing_axis": [float(x) for x in closing]}


def metadata(params: MugParameters, hulls: list[trimesh.Trimesh]) -> dict:
    volume = float(sum(h.volume for h in hulls))
    return {
        "frame": "cup frame: origin at the centre of the bottom face, z up, handle toward +x",
        "mass": params.mass,
        "collision_volume": volume,
        "density": params.mass / volume,
        "static_friction": params.static_friction,
        "dynamic_friction": params.dynamic_friction,
        "restitution": RESTITUTION,
        "color": list(COLOR),
        "outer_radius": params.outer_radius,
        "height": params.height,
        "handle": {"bar_x": params.bar_x, "tube_radius": params.handle_radius,
                   "z": [params.handle_low, params.handle_high]},
        "grasp": {
            **grasp_frame(params),
            "pregrasp_distance": 0.10,
            "grasp_width": 2 * params.handle_radius,
            "doc": "approach_direction is where the hand's z axis points at the grasp (toward the cup "
            "axis); closing_axis is the fingers' travel axis; the pre-grasp pose of Task 1 lies "
            "pregrasp_distance back along the approach direction from the grasp point",
        },
        "collision": {"parts": len(hulls), "wall_sectors": WALL_SECTORS, "foot": params.foot},
        **({} if params == MugParameters() else
           {"name": params.name, "split": split_of(params), "parameters": asdict(params)}),
    }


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


def write_mug(params: MugParameters, out_dir: Path) -> dict:
    """The mug's assets in `out_dir` (the layout `assets/objects/cup/` has); its metadata."""
    problems = params.problems()
    if problems:
        raise ValueError(f"not a graspable mug: {'; '.join(problems)}")
    out_dir.mkdir(parents=True, exist_ok=True)
    trimesh.util.concatenate(visual_parts(params)).export(out_dir / "cup_visual.obj")
    trimesh.util.concatenate(handle_parts(params)).export(out_dir / "handle.obj")
    hulls = collision_hulls(params)
    write_obj(hulls, out_dir / "cup_collision.obj")
    data = metadata(params, hulls)
    (out_dir / "cup.json").write_text(json.dumps(data, indent=2) + "\n")
    return data
