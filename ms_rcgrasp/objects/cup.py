"""The cup with a handle and its predetermined grasp, as data in the cup's frame.

The paper grasps from one predetermined direction; that direction, the grasp point on the
handle and the physical properties come from a cup folder's `cup.json` beside its meshes (the
default cup's `assets/objects/cup/`, written by scripts/generate_cup.py; any mug of the family, or
a user's own object, has the same layout: `objects/catalog.py`), so the task code never
hard-codes them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import sapien
import torch
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.geometry.rotation_conversions import matrix_to_quaternion
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.pose import Pose

from ..paths import CUP_DIR
from ..rotations import rotate_vectors


@dataclass(frozen=True, eq=False)  # identity hash: numpy fields, and caches key on it
class CupSpec:
    """Everything the tasks need to know about the cup, in the cup frame (origin at the bottom
    centre, z up, handle toward +x)."""

    mass: float
    density: float
    static_friction: float
    dynamic_friction: float
    restitution: float
    color: tuple[float, float, float, float]
    outer_radius: float
    height: float
    grasp_point: np.ndarray
    approach_direction: np.ndarray
    """unit vector the hand's z axis points along at the grasp"""
    closing_axis: np.ndarray
    """unit vector along which the fingers travel at the grasp"""
    pregrasp_distance: float
    grasp_width: float
    folder: Path = CUP_DIR
    """where its meshes are (`cup_visual.obj`, `cup_collision.obj`)"""
    name: str = "default"
    """the catalog's name of the shape (a family mug's hash name, a folder's name)"""

    @property
    def grasp_rotation(self) -> np.ndarray:
        """Rotation matrix of the grasp frame in the cup frame, columns (x, y = closing, z = approach)."""
        return grasp_rotation(self.approach_direction, self.closing_axis)

    def grasp_record(self) -> dict[str, list[float]]:
        """The grasp frame as plain lists: stored with every demo so that a set recorded for
        another grasp (`DemoSet.require_grasp`) is refused rather than cloned into the wrong task."""
        return {"point": self.grasp_point.tolist(), "approach_direction": self.approach_direction.tolist(),
                "closing_axis": self.closing_axis.tolist()}


def grasp_rotation(approach: np.ndarray, closing: np.ndarray) -> np.ndarray:
    """The grasp frame's rotation matrix, columns (x, y = closing axis, z = approach direction)."""
    return np.stack([np.cross(closing, approach), closing, approach], axis=1)


def grasp_in_cup_frame(grasp: dict[str, list[float]]) -> tuple[torch.Tensor, torch.Tensor]:
    """A grasp record (`CupSpec.grasp_record`, stored with every demo) as the grasp frame's
    position [3] and wxyz quaternion [4] in the cup frame: what turns a cup pose into the grasp pose."""
    rotation = grasp_rotation(np.asarray(grasp["approach_direction"], dtype=np.float64),
                              np.asarray(grasp["closing_axis"], dtype=np.float64))
    quaternion = matrix_to_quaternion(torch.as_tensor(rotation, dtype=torch.float32))
    return torch.as_tensor(grasp["point"], dtype=torch.float32), quaternion


@lru_cache(maxsize=256)
def spec_grasp_in_cup_frame(spec: CupSpec) -> tuple[torch.Tensor, torch.Tensor]:
    """`grasp_in_cup_frame` of a spec's own grasp, computed once per spec (the envs' per-step state)."""
    return grasp_in_cup_frame(spec.grasp_record())


@lru_cache(maxsize=8)
def grasp_at_origin(spec: CupSpec) -> CupSpec:
    """`spec` with its grasp frame at the cup frame's origin: what grasp-relative inputs compose with
    a target pose that is already the grasp pose (the envs' `target_frame="grasp"`). One object per
    spec, since specs hash by identity."""
    return replace(spec, grasp_point=np.zeros(3), approach_direction=np.array([0.0, 0.0, 1.0]),
                   closing_axis=np.array([0.0, 1.0, 0.0]))


def load_cup_spec(folder: Path | str = CUP_DIR) -> CupSpec:
    """The spec of the cup in `folder` (default: the default cup); read once per folder, so every
    caller holds the same object (specs hash by identity)."""
    return _load_cup_spec(Path(folder).resolve())


@lru_cache(maxsize=256)
def _load_cup_spec(folder: Path) -> CupSpec:
    try:
        data = json.loads((folder / "cup.json").read_text())
        grasp = data["grasp"]
        return CupSpec(
            mass=data["mass"],
            density=data["density"],
            static_friction=data["static_friction"],
            dynamic_friction=data["dynamic_friction"],
            restitution=data["restitution"],
            color=tuple(data["color"]),
            outer_radius=data["outer_radius"],
            height=data["height"],
            grasp_point=np.asarray(grasp["point"], dtype=np.float64),
            approach_direction=np.asarray(grasp["approach_direction"], dtype=np.float64),
            closing_axis=np.asarray(grasp["closing_axis"], dtype=np.float64),
            pregrasp_distance=grasp["pregrasp_distance"],
            grasp_width=grasp["grasp_width"],
            folder=folder,
            name="default" if folder == CUP_DIR.resolve() else data.get("name", folder.name),
        )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{folder} is not a cup folder (cup.json with the grasp and physical properties): "
                         f"{type(exc).__name__}: {exc}") from None


def build_cup(scene: ManiSkillScene, spec: CupSpec | None = None, name: str = "cup",
              initial_pose: sapien.Pose | None = None) -> Actor:
    """A dynamic cup actor: visual mesh plus its exact convex decomposition for collisions."""
    spec = spec or load_cup_spec()
    builder = scene.create_actor_builder()
    material = sapien.pysapien.physx.PhysxMaterial(spec.static_friction, spec.dynamic_friction, spec.restitution)
    builder.add_multiple_convex_collisions_from_file(
        str(spec.folder / "cup_collision.obj"), material=material, density=spec.density
    )
    builder.add_visual_from_file(
        str(spec.folder / "cup_visual.obj"), material=sapien.render.RenderMaterial(base_color=list(spec.color))
    )
    builder.initial_pose = initial_pose or sapien.Pose(p=[0, 0, 0.0])
    cup = builder.build(name=name)
    _set_mass(cup, spec.mass)
    return cup


def _set_mass(cup: Actor, mass: float) -> None:
    """Scale mass and inertia to the spec: PhysX cooks slightly different hulls than trimesh, so a
    density derived offline lands a few percent off the mug's real mass."""
    for obj in cup._objs:
        body = obj.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        ratio = mass / body.mass
        body.set_mass(mass)
        body.set_inertia(body.inertia * ratio)


def grasp_frame_world(cup_pose: Pose, spec: CupSpec | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The grasp point, approach direction and closing axis in the world frame, batched.

    Returns (point [B, 3], approach [B, 3], closing [B, 3]) for a batched ManiSkill `Pose`.
    """
    return grasp_frame(cup_pose.p, cup_pose.q, spec)


def grasp_frame(position: torch.Tensor, quaternion: torch.Tensor, spec: CupSpec | None = None):
    """`grasp_frame_world` for a cup pose given as position [..., 3] and wxyz quaternion [..., 4]
    in any frame and batch shape (the policy's grasp-relative inputs use the pose state's)."""
    spec = spec or load_cup_spec()
    point, approach, closing = rotate_vectors(quaternion, _grasp_vectors(spec, quaternion.device, quaternion.dtype)).unbind(-2)
    return position + point, approach, closing


@lru_cache(maxsize=8)
def _grasp_vectors(spec: CupSpec, device, dtype) -> torch.Tensor:
    """The grasp point, approach and closing axis as one [3, 3] tensor (built once, used every step)."""
    return torch.as_tensor(np.stack([spec.grasp_point, spec.approach_direction, spec.closing_axis]),
                           dtype=dtype, device=device)


def grasp_pose_world(cup_pose: Pose, spec: CupSpec | None = None) -> Pose:
    """The TCP pose that grasps the handle (z along the approach, y along the closing axis)."""
    spec = spec or load_cup_spec()
    local = np.eye(4)
    local[:3, :3] = spec.grasp_rotation
    local[:3, 3] = spec.grasp_point
    return cup_pose * Pose.create(sapien.Pose(local), device=cup_pose.device)


def nearest_equivalent_grasp(grasp: np.ndarray, hand: np.ndarray) -> np.ndarray:
    """The grasp pose (4x4) equivalent to `grasp` that is closest in roll to the hand pose `hand`.

    A parallel gripper is symmetric under a half turn about its approach axis, so the grasp with
    the closing axis flipped is the same grasp; IK and the scripted operator aim for the nearer one.
    """
    if grasp[:3, 1] @ hand[:3, 1] >= 0:
        return grasp
    flipped = grasp.copy()
    flipped[:3, 0] *= -1
    flipped[:3, 1] *= -1
    return flipped
