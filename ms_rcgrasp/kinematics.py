"""Forward kinematics of a URDF serial chain, computed from the file with numpy alone.

SAPIEN's own kinematics answers the simulator's questions; this module is the independent check
(and a dependency-free FK for tools that run without a simulator): it reads joint origins and
axes straight from the URDF and composes the homogeneous transforms by hand.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class ChainJoint:
    name: str
    kind: str  # revolute | continuous | prismatic | fixed
    origin: np.ndarray  # 4x4 parent-link -> joint frame at q = 0
    axis: np.ndarray  # unit axis in the joint frame
    lower: float
    upper: float
    velocity: float


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' formula."""
    x, y, z = axis
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


class UrdfChain:
    """The serial chain from the URDF's root link to `tip_link`."""

    def __init__(self, urdf_path: str | Path, tip_link: str):
        root = ET.parse(urdf_path).getroot()
        by_child = {j.find("child").attrib["link"]: j for j in root.findall("joint")}
        chain: list[ChainJoint] = []
        link = tip_link
        while link in by_child:
            element = by_child[link]
            chain.append(self._parse_joint(element))
            link = element.find("parent").attrib["link"]
        if not chain:
            raise ValueError(f"{urdf_path}: no joint chain leads to link {tip_link!r}")
        self.joints = list(reversed(chain))
        self.root_link = link
        self.tip_link = tip_link

    @staticmethod
    def _parse_joint(element: ET.Element) -> ChainJoint:
        origin = element.find("origin")
        xyz = np.array(origin.attrib.get("xyz", "0 0 0").split(), dtype=float) if origin is not None else np.zeros(3)
        rpy = np.array(origin.attrib.get("rpy", "0 0 0").split(), dtype=float) if origin is not None else np.zeros(3)
        transform = np.eye(4)
        transform[:3, :3] = rpy_matrix(*rpy)
        transform[:3, 3] = xyz
        axis_el = element.find("axis")
        axis = np.array(axis_el.attrib["xyz"].split(), dtype=float) if axis_el is not None else np.array([1.0, 0, 0])
        limit = element.find("limit")
        get = (lambda k: float(limit.attrib.get(k, 0.0))) if limit is not None else (lambda k: 0.0)
        return ChainJoint(element.attrib["name"], element.attrib["type"], transform, axis / np.linalg.norm(axis),
                          get("lower"), get("upper"), get("velocity"))

    @property
    def active_joints(self) -> list[ChainJoint]:
        return [j for j in self.joints if j.kind != "fixed"]

    def forward(self, q: np.ndarray) -> np.ndarray:
        """4x4 pose of the tip link in the root link's frame for active-joint positions `q`."""
        return self.frames(q)[-1]

    def frames(self, q: np.ndarray) -> list[np.ndarray]:
        """4x4 pose of every joint's child link along the chain, root side first (the last is the tip)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (len(self.active_joints),):
            raise ValueError(f"expected {len(self.active_joints)} joint positions, got shape {q.shape}")
        pose, values, frames = np.eye(4), iter(q), []
        for joint in self.joints:
            pose = pose @ joint.origin
            if joint.kind != "fixed":
                motion = np.eye(4)
                if joint.kind == "prismatic":
                    motion[:3, 3] = joint.axis * next(values)
                else:
                    motion[:3, :3] = axis_angle_matrix(joint.axis, next(values))
                pose = pose @ motion
            frames.append(pose)
        return frames
