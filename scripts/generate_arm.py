"""Generate the rcgrasp_arm URDF and SRDF from the kinematic and mass tables below.

The paper's robot is a 6-axis industrial arm (Nidec i611 class) with a hand-made parallel
two-finger gripper. We model the same class of machine from boxes and cylinders: every link's
collision is one convex primitive, and its inertia is that primitive's solid-body inertia for the
link's mass, so the numbers in the URDF are derived, not typed. Run from the repository root:

    python scripts/generate_arm.py

and commit the outputs under assets/robots/rcgrasp_arm/.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

OUT_DIR = Path(__file__).resolve().parents[1] / "assets" / "robots" / "rcgrasp_arm"

ORANGE = (0.95, 0.45, 0.05, 1.0)
WHITE = (0.92, 0.92, 0.90, 1.0)
DARK = (0.15, 0.15, 0.17, 1.0)


@dataclass(frozen=True)
class Shape:
    """A solid primitive: kind is 'box' (size = x, y, z) or 'cylinder' (size = radius, length)."""

    kind: str
    size: tuple[float, ...]
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Link:
    name: str
    mass: float
    body: Shape  # collision shape, visual shape and inertia source
    color: tuple[float, float, float, float]
    extra_visuals: tuple[Shape, ...] = ()


@dataclass(frozen=True)
class Joint:
    name: str
    kind: str  # revolute | prismatic | fixed
    parent: str
    child: str
    xyz: tuple[float, float, float]
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    lower: float = 0.0
    upper: float = 0.0
    velocity: float = 0.0  # rad/s or m/s
    effort: float = 0.0  # N m or N
    damping: float = 0.0
    friction: float = 0.0


# The forearm runs beside the upper arm (offset along the pitch axes), as on many 6-axis arms, so the
# elbow can fold past 120 degrees without the forearm hitting the upper arm.
ELBOW_OFFSET = -0.085

# Zero configuration: the arm stands straight up; all revolute axes are z (yaw / roll) or y (pitch).
# Shoulder at 0.25 m, upper arm 0.27 m, forearm 0.26 m to the wrist centre, wrist centre to TCP
# 0.17 m: 0.70 m reach from the shoulder to the TCP, 0.53 m to the wrist centre.
LINKS = (
    Link("base_link", 4.0, Shape("cylinder", (0.075, 0.10), (0, 0, 0.05)), DARK),
    Link("link1", 3.5, Shape("cylinder", (0.065, 0.15), (0, 0, 0.075)), WHITE,
         (Shape("cylinder", (0.06, 0.13), (0, 0, 0.15), (math.pi / 2, 0, 0)),)),
    Link("link2", 3.0, Shape("box", (0.08, 0.07, 0.22), (0, 0, 0.11)), ORANGE,
         (Shape("cylinder", (0.05, 0.10), (0, 0, 0.27), (math.pi / 2, 0, 0)),)),
    Link("link3", 1.8, Shape("box", (0.07, 0.155, 0.08), (0, -0.0425, 0.04)), WHITE),
    Link("link4", 1.4, Shape("cylinder", (0.038, 0.18), (0, 0, 0.09)), ORANGE,
         (Shape("cylinder", (0.034, 0.07), (0, 0, 0.18), (math.pi / 2, 0, 0)),)),
    Link("link5", 0.6, Shape("box", (0.055, 0.055, 0.07), (0, 0, 0.035)), WHITE),
    Link("link6", 0.2, Shape("cylinder", (0.032, 0.02), (0, 0, 0.01)), DARK),
    Link("gripper_base", 0.45, Shape("box", (0.05, 0.12, 0.04), (0, 0, 0.02)), DARK),
    # Fingers: inner pad faces at y = +-q (q is the joint position), 5 cm long, 2 cm wide.
    Link("left_finger", 0.05, Shape("box", (0.02, 0.01, 0.05), (0, 0.005, 0.025)), WHITE),
    Link("right_finger", 0.05, Shape("box", (0.02, 0.01, 0.05), (0, -0.005, 0.025)), WHITE),
)

# Limits in the range of a 5 kg-payload 6-axis arm; velocities in rad/s (about 210, 180, 210,
# 300, 300 and 400 deg/s), the gripper at 0.1 m/s per finger with 40 N.
JOINTS = (
    Joint("joint1", "revolute", "base_link", "link1", (0, 0, 0.10), (0, 0, 1), -2.967, 2.967, 3.66, 150, 1.0),
    Joint("joint2", "revolute", "link1", "link2", (0, 0, 0.15), (0, 1, 0), -2.094, 2.094, 3.14, 150, 1.0),
    Joint("joint3", "revolute", "link2", "link3", (0, 0, 0.27), (0, 1, 0), -2.530, 2.530, 3.66, 80, 0.5),
    Joint("joint4", "revolute", "link3", "link4", (0, ELBOW_OFFSET, 0.08), (0, 0, 1), -3.316, 3.316, 5.24, 30, 0.2),
    Joint("joint5", "revolute", "link4", "link5", (0, 0, 0.18), (0, 1, 0), -2.094, 2.094, 5.24, 30, 0.2),
    Joint("joint6", "revolute", "link5", "link6", (0, 0, 0.07), (0, 0, 1), -6.283, 6.283, 6.98, 20, 0.1),
    Joint("gripper_mount", "fixed", "link6", "gripper_base", (0, 0, 0.02)),
    Joint("left_finger_joint", "prismatic", "gripper_base", "left_finger", (0, 0, 0.04), (0, 1, 0), 0.0, 0.04, 0.10, 40, 0.0),
    Joint("right_finger_joint", "prismatic", "gripper_base", "right_finger", (0, 0, 0.04), (0, -1, 0), 0.0, 0.04, 0.10, 40, 0.0),
)

# The TCP: centre between the finger pads, 1 cm in from the fingertips.
TCP_PARENT, TCP_XYZ = "gripper_base", (0.0, 0.0, 0.08)

# Pairs that can touch in normal use without meaning anything (fingers against each other when
# closed, fingers against the wrist); parent/child pairs are excluded by the simulator already.
IGNORED_COLLISIONS = (
    ("left_finger", "right_finger"),
    ("left_finger", "link6"),
    ("right_finger", "link6"),
    ("gripper_base", "link5"),
    ("link4", "link6"),
)


def solid_inertia(shape: Shape, mass: float) -> tuple[float, float, float]:
    """Principal moments of a solid box or cylinder (axis along z before rpy)."""
    if shape.kind == "box":
        x, y, z = shape.size
        return (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12)
    r, h = shape.size
    side = mass * (3 * r * r + h * h) / 12
    return (side, side, mass * r * r / 2)


def _f(values) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def geometry_xml(shape: Shape) -> str:
    if shape.kind == "box":
        return f'<box size="{_f(shape.size)}"/>'
    return f'<cylinder radius="{shape.size[0]:.6g}" length="{shape.size[1]:.6g}"/>'


def visual_xml(shape: Shape, color, material: str) -> str:
    return (
        f'    <visual><origin xyz="{_f(shape.xyz)}" rpy="{_f(shape.rpy)}"/>'
        f"<geometry>{geometry_xml(shape)}</geometry>"
        f'<material name="{material}"><color rgba="{_f(color)}"/></material></visual>\n'
    )


def link_xml(link: Link) -> str:
    ixx, iyy, izz = solid_inertia(link.body, link.mass)
    material = {ORANGE: "orange", WHITE: "white", DARK: "dark"}[link.color]
    out = [f"  <link name={quoteattr(link.name)}>\n"]
    out.append(
        f'    <inertial><origin xyz="{_f(link.body.xyz)}" rpy="{_f(link.body.rpy)}"/><mass value="{link.mass:.6g}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>\n'
    )
    for shape in (link.body, *link.extra_visuals):
        out.append(visual_xml(shape, link.color, material))
    out.append(
        f'    <collision><origin xyz="{_f(link.body.xyz)}" rpy="{_f(link.body.rpy)}"/>'
        f"<geometry>{geometry_xml(link.body)}</geometry></collision>\n"
    )
    out.append("  </link>\n")
    return "".join(out)


def joint_xml(joint: Joint) -> str:
    out = [f'  <joint name="{joint.name}" type="{joint.kind}">\n']
    out.append(f'    <parent link="{joint.parent}"/><child link="{joint.child}"/>\n')
    out.append(f'    <origin xyz="{_f(joint.xyz)}" rpy="0 0 0"/>\n')
    if joint.kind != "fixed":
        out.append(f'    <axis xyz="{_f(joint.axis)}"/>\n')
        out.append(
            f'    <limit lower="{joint.lower:.6g}" upper="{joint.upper:.6g}" '
            f'velocity="{joint.velocity:.6g}" effort="{joint.effort:.6g}"/>\n'
        )
        out.append(f'    <dynamics damping="{joint.damping:.6g}" friction="{joint.friction:.6g}"/>\n')
    out.append("  </joint>\n")
    return "".join(out)


def urdf() -> str:
    parts = ['<?xml version="1.0"?>\n', "<!-- Generated by scripts/generate_arm.py; edit the tables there. -->\n",
             '<robot name="rcgrasp_arm">\n']
    parts += [link_xml(link) for link in LINKS]
    parts.append('  <link name="tcp"/>\n')
    parts += [joint_xml(joint) for joint in JOINTS]
    parts.append(joint_xml(Joint("tcp_joint", "fixed", TCP_PARENT, "tcp", TCP_XYZ)))
    parts.append("</robot>\n")
    return "".join(parts)


def srdf() -> str:
    rows = "".join(
        f'  <disable_collisions link1="{a}" link2="{b}" reason="Default"/>\n' for a, b in IGNORED_COLLISIONS
    )
    return f'<?xml version="1.0"?>\n<robot name="rcgrasp_arm">\n{rows}</robot>\n'


def main() -> None:
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    (OUT_DIR / "rcgrasp_arm.urdf").write_text(urdf())
    (OUT_DIR / "rcgrasp_arm.srdf").write_text(srdf())
    print(f"wrote {OUT_DIR / 'rcgrasp_arm.urdf'} and .srdf")


if __name__ == "__main__":
    main()
