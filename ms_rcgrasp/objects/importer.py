"""A user's own object as a cup folder: `rcgrasp object import MESH --grasp-point ... --out DIR`.

The folder has the default cup's layout (`cup.json`, `cup_visual.obj`, `cup_collision.obj`), so it
works as `cup=DIR` in every env and command. The visual mesh is the user's, moved into the cup
frame (origin at the centre of its footprint's bounding box on the table, z up); the collision
shape is CoACD's convex decomposition (the decomposer ManiSkill's own assets use), because a
scanned or modelled object is not made of convex pieces the way the mug family is. The grasp is
given, not found: a point between the finger pads and the direction the hand approaches along.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ..agents.rcgrasp_arm import FINGER_RANGE
from .mug_family import RESTITUTION, write_obj

MESH_SUFFIXES = (".obj", ".stl", ".glb", ".gltf", ".ply")
MAX_GRASP_OFFSET = 0.01
"""how far (m) the grasp point may lie outside the surface: the fingers close around the point"""
FINGER_MARGIN = 0.01
"""the open hand must clear what it closes on by this much (m) on each side"""


@dataclass(frozen=True)
class ImportRequest:
    mesh: Path
    grasp_point: tuple[float, float, float]
    """in the mesh's own frame (after `scale`): the point midway between the finger pads at the grasp"""
    grasp_direction: tuple[float, float, float]
    """the direction the hand moves along to reach the grasp (its z axis at the grasp)"""
    out: Path
    closing_axis: tuple[float, float, float] | None = None
    """the fingers' travel; default: horizontal, perpendicular to the approach"""
    scale: float = 1.0
    """mesh units to metres (0.001 for a mesh in mm)"""
    mass: float | None = None
    density: float | None = None
    """kg/m^3 when no mass is given (default 1000)"""
    static_friction: float = 0.8
    dynamic_friction: float = 0.6
    pregrasp_distance: float = 0.10
    coacd_threshold: float = 0.05
    """CoACD's concavity threshold: lower gives more, tighter hulls"""
    name: str | None = None


def import_object(request: ImportRequest) -> dict:
    """Write the cup folder `request.out`; returns its metadata. Every problem with the mesh or
    the grasp is a ValueError that names it, before anything is written."""
    mesh = _load(request.mesh, request.scale)
    shift = _to_cup_frame(mesh)
    point = np.asarray(request.grasp_point, float) + shift
    approach = _unit(request.grasp_direction, "--grasp-direction")
    closing = _closing_axis(approach, request.closing_axis)
    scene = _raycasting(mesh)
    offset = _outside_distance(scene, point)
    if offset > MAX_GRASP_OFFSET:
        raise ValueError(f"the grasp point lies {1000 * offset:.1f} mm off the object's surface (at most "
                         f"{1000 * MAX_GRASP_OFFSET:.0f} mm): give it in the mesh's own frame and units (--scale)")
    width = _width_along(scene, point, closing)
    opening = 2 * FINGER_RANGE[1]
    if width + 2 * FINGER_MARGIN > opening:
        raise ValueError(f"the object is {1000 * width:.0f} mm wide along the closing axis at the grasp point: "
                         f"the open hand ({1000 * opening:.0f} mm) cannot pass around it")
    mass, density = _mass(mesh.volume, request.mass, request.density)
    hulls = _decompose(mesh, request.coacd_threshold)
    request.out.mkdir(parents=True, exist_ok=True)
    mesh.export(request.out / "cup_visual.obj")
    write_obj(hulls, request.out / "cup_collision.obj")
    data = _metadata(request, mesh, hulls, mass, density, point, approach, closing, width)
    (request.out / "cup.json").write_text(json.dumps(data, indent=2) + "\n")
    return data


def _load(path: Path, scale: float) -> trimesh.Trimesh:
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"{path}: not a mesh format this reads ({', '.join(MESH_SUFFIXES)})")
    if not scale > 0:
        raise ValueError(f"--scale must be positive, got {scale}")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises whatever its loaders do
        raise ValueError(f"{path}: could not read a mesh ({type(exc).__name__}: {exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{path}: holds no triangles")
    if not mesh.is_watertight:
        raise ValueError(f"{path}: the mesh is not watertight ({len(mesh.faces)} faces with open edges or "
                         "holes): its volume, mass and convex decomposition need a closed surface; close it "
                         "first (e.g. trimesh.repair.fill_holes, or a remesher)")
    mesh.apply_scale(scale)
    if mesh.volume <= 0:
        mesh.invert()  # faces wound inward
    return mesh


def _to_cup_frame(mesh: trimesh.Trimesh) -> np.ndarray:
    """Move the mesh so it stands on z = 0 centred on its footprint; returns the shift applied."""
    low, high = mesh.bounds
    shift = np.array([-(low[0] + high[0]) / 2, -(low[1] + high[1]) / 2, -low[2]])
    mesh.apply_translation(shift)
    return shift


def _unit(vector, flag: str) -> np.ndarray:
    v = np.asarray(vector, float)
    n = np.linalg.norm(v)
    if v.shape != (3,) or not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"{flag} must be three finite numbers, not all zero, got {vector}")
    return v / n


def _closing_axis(approach: np.ndarray, given) -> np.ndarray:
    if given is None:
        axis = np.cross(approach, [0.0, 0.0, 1.0])
        if np.linalg.norm(axis) < 1e-6:
            raise ValueError("a vertical grasp direction needs --closing-axis")
        return axis / np.linalg.norm(axis)
    axis = _unit(given, "--closing-axis")
    if abs(axis @ approach) > np.sin(np.deg2rad(2)):
        raise ValueError(f"--closing-axis must be perpendicular to the grasp direction (they are "
                         f"{np.rad2deg(np.arccos(abs(axis @ approach))):.1f} deg apart)")
    axis = axis - (axis @ approach) * approach
    return axis / np.linalg.norm(axis)


def _raycasting(mesh: trimesh.Trimesh):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    return scene


def _outside_distance(scene, point: np.ndarray) -> float:
    """0 inside the mesh, else the distance to its surface."""
    import open3d as o3d

    signed = scene.compute_signed_distance(o3d.core.Tensor(point[None].astype(np.float32)))
    return max(float(signed.numpy()[0]), 0.0)


def _width_along(scene, point: np.ndarray, axis: np.ndarray, reach: float = 0.1) -> float:
    """What the fingers close on: the distance between the first surfaces met coming in along
    `axis` from either side of `point` (`reach` m out), or 0 if nothing is met."""
    import open3d as o3d

    starts = np.stack([point + reach * axis, point - reach * axis])
    rays = np.concatenate([starts, np.stack([-axis, axis])], axis=1).astype(np.float32)
    t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    if not np.all(np.isfinite(t_hit)):
        return 0.0
    return float(2 * reach - t_hit.sum())


def _mass(volume: float, mass: float | None, density: float | None) -> tuple[float, float]:
    if mass is not None and density is not None:
        raise ValueError("give --mass or --density, not both")
    if mass is not None:
        if not mass > 0:
            raise ValueError(f"--mass must be positive, got {mass}")
        return mass, mass / volume
    density = 1000.0 if density is None else density
    if not density > 0:
        raise ValueError(f"--density must be positive, got {density}")
    return density * volume, density


def _decompose(mesh: trimesh.Trimesh, threshold: float) -> list[trimesh.Trimesh]:
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), threshold=threshold)
    return [trimesh.Trimesh(vertices, faces) for vertices, faces in parts]


def _metadata(request: ImportRequest, mesh: trimesh.Trimesh, hulls: list, mass: float, density: float,
              point: np.ndarray, approach: np.ndarray, closing: np.ndarray, width: float) -> dict:
    low, high = mesh.bounds
    return {
        "frame": "cup frame: origin at the centre of the footprint's bounding box on the table, z up",
        "name": request.name or request.out.name,
        "source": {"mesh": str(request.mesh), "scale": request.scale},
        "mass": mass, "density": density, "collision_volume": float(sum(h.volume for h in hulls)),
        "static_friction": request.static_friction, "dynamic_friction": request.dynamic_friction,
        "restitution": RESTITUTION, "color": [0.7, 0.7, 0.75, 1.0],
        "outer_radius": float(np.max(np.linalg.norm(mesh.vertices[:, :2], axis=1))),
        "height": float(high[2] - low[2]),
        "grasp": {"point": point.tolist(), "approach_direction": approach.tolist(), "closing_axis": closing.tolist(),
                  "pregrasp_distance": request.pregrasp_distance, "grasp_width": width,
                  "doc": "given at import (`rcgrasp object import`), in the cup frame"},
        "collision": {"parts": len(hulls), "decomposition": f"CoACD, threshold {request.coacd_threshold}"},
    }
