"""The paper's robot: a 6-axis industrial arm with a 1-DOF parallel two-finger gripper.

Seven controllable DOF as in the paper (six arm joints plus the hand). The second finger is its
own prismatic joint, kept coupled to the first by ManiSkill's mimic controller, so one action
dimension drives the hand in every control mode.
"""

from __future__ import annotations


import numpy as np
import sapien
import torch
from mani_skill.agents.base_agent import BaseAgent, Keyframe
from mani_skill.agents.controllers import (
    PDEEPoseControllerConfig,
    PDJointPosControllerConfig,
    PDJointPosMimicControllerConfig,
    PDJointVelControllerConfig,
    deepcopy_dict,
)
from mani_skill.agents.registration import register_agent
from mani_skill.utils import sapien_utils
from mani_skill.utils.structs.actor import Actor

from ..paths import ARM_URDF
from ..rotations import rotate
from .controllers import PDGripperVelMimicControllerConfig

# Joint velocity limits from the URDF (rad/s); the velocity controller's action 1.0 maps to a
# fraction of them, a speed a human operator and a learning policy can both still control.
ARM_VELOCITY_LIMITS = np.array([3.66, 3.14, 3.66, 5.24, 5.24, 6.98])
ARM_EFFORT_LIMITS = np.array([150.0, 150.0, 80.0, 30.0, 30.0, 20.0])
FINGER_RANGE = (0.0, 0.04)
HAND_AXES = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # the TCP's closing (y) and pointing (z) axes


@register_agent()
class RCGraspArm(BaseAgent):
    uid = "rcgrasp_arm"
    urdf_path = str(ARM_URDF)
    urdf_config = dict(
        _materials=dict(finger=dict(static_friction=1.5, dynamic_friction=1.2, restitution=0.0)),
        link=dict(
            left_finger=dict(material="finger", patch_radius=0.05, min_patch_radius=0.02),
            right_finger=dict(material="finger", patch_radius=0.05, min_patch_radius=0.02),
        ),
    )

    # `rest`: hand pointing straight down 0.32 m in front of the base and 0.23 m above it, open.
    keyframes = dict(
        rest=Keyframe(
            qpos=np.array([0.0, 0.30, 1.70, 0.0, np.pi - 2.0, 0.0, 0.04, 0.04]),
            pose=sapien.Pose(),
        )
    )

    arm_joint_names = ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6"]
    gripper_joint_names = ["left_finger_joint", "right_finger_joint"]
    ee_link_name = "tcp"

    velocity_action_fraction = 0.25
    """pd_joint_vel: action 1.0 = this fraction of each joint's velocity limit"""
    arm_stiffness = np.array([4000.0, 4000.0, 2000.0, 500.0, 500.0, 300.0])
    arm_damping = np.array([400.0, 400.0, 200.0, 50.0, 50.0, 30.0])
    gripper_stiffness = 1500.0
    gripper_damping = 100.0
    gripper_force_limit = 40.0
    gripper_squeeze = 0.004
    """the closed target goes this far past the fingers' lower limit so a grasp keeps pressing"""

    @property
    def _controller_configs(self):
        effort = ARM_EFFORT_LIMITS
        vmax = ARM_VELOCITY_LIMITS * self.velocity_action_fraction
        arm_vel = PDJointVelControllerConfig(self.arm_joint_names, -vmax, vmax, self.arm_damping, effort)
        arm_pos = PDJointPosControllerConfig(
            self.arm_joint_names, None, None, self.arm_stiffness, self.arm_damping, effort,
            normalize_action=False,
        )
        arm_delta_pos = PDJointPosControllerConfig(
            self.arm_joint_names, -0.1, 0.1, self.arm_stiffness, self.arm_damping, effort, use_delta=True,
        )
        arm_ee_delta_pose = PDEEPoseControllerConfig(
            joint_names=self.arm_joint_names, pos_lower=-0.1, pos_upper=0.1, rot_lower=-0.1, rot_upper=0.1,
            stiffness=self.arm_stiffness, damping=self.arm_damping, force_limit=effort,
            ee_link=self.ee_link_name, urdf_path=self.urdf_path,
        )
        mimic = {"right_finger_joint": {"joint": "left_finger_joint"}}
        gripper_pos = PDJointPosMimicControllerConfig(
            self.gripper_joint_names, FINGER_RANGE[0] - self.gripper_squeeze, FINGER_RANGE[1],
            self.gripper_stiffness, self.gripper_damping, self.gripper_force_limit, mimic=mimic,
        )
        gripper_vel = PDGripperVelMimicControllerConfig(
            self.gripper_joint_names, None, None, self.gripper_stiffness, self.gripper_damping,
            self.gripper_force_limit, mimic=mimic, max_velocity=0.1, squeeze=self.gripper_squeeze,
        )
        configs = dict(
            pd_joint_vel=dict(arm=arm_vel, gripper=gripper_vel),
            pd_joint_delta_pos=dict(arm=arm_delta_pos, gripper=gripper_pos),
            pd_joint_pos=dict(arm=arm_pos, gripper=gripper_pos),
            pd_ee_delta_pose=dict(arm=arm_ee_delta_pose, gripper=gripper_pos),
        )
        return deepcopy_dict(configs)

    def _after_init(self):
        links = self.robot.get_links()
        self.finger1_link = sapien_utils.get_obj_by_name(links, "left_finger")
        self.finger2_link = sapien_utils.get_obj_by_name(links, "right_finger")
        self.tcp = sapien_utils.get_obj_by_name(links, self.ee_link_name)
        self.hand_link = sapien_utils.get_obj_by_name(links, "gripper_base")

    def is_grasping(self, object: Actor, min_force: float = 0.5, max_angle: float = 85) -> torch.Tensor:
        """Both fingers press on `object`, each roughly along its own closing direction."""
        forces = torch.stack([self.scene.get_pairwise_contact_forces(link, object)
                              for link in (self.finger1_link, self.finger2_link)], dim=1)
        return self.grasp_test(forces, min_force, max_angle)

    def grasp_test(self, finger_forces: torch.Tensor, min_force: float = 0.5, max_angle: float = 85) -> torch.Tensor:
        """ManiSkill's grasp criterion on contact forces [B, 2, 3] acting on (left, right) finger:
        each at least `min_force` and within `max_angle` of that finger's opening direction."""
        norms = torch.linalg.norm(finger_forces, dim=-1)
        pressing = (norms >= min_force).all(dim=1)
        if not bool(pressing.any()):
            return pressing
        # opening directions: +y of the left finger, -y of the right finger
        y = torch.tensor([0.0, 1.0, 0.0], device=finger_forces.device).expand(finger_forces.shape[0], 3)
        opening = torch.stack([rotate(self.finger1_link.pose.q, y),
                               -rotate(self.finger2_link.pose.q, y)], dim=1)
        cos = (opening * finger_forces).sum(-1) / norms.clamp_min(1e-9)
        return pressing & (cos >= float(np.cos(np.deg2rad(max_angle)))).all(dim=1)

    def is_static(self, threshold: float = 0.2) -> torch.Tensor:
        qvel = self.robot.get_qvel()[..., :-2]
        return torch.max(torch.abs(qvel), 1)[0] <= threshold

    @property
    def tcp_pos(self) -> torch.Tensor:
        return self.tcp.pose.p

    @property
    def tcp_pose(self):
        return self.tcp.pose

    @property
    def gripper_opening(self) -> torch.Tensor:
        """Distance between the finger pads, m (both joints measure one pad's offset from centre)."""
        qpos = self.robot.get_qpos()
        return qpos[..., -2] + qpos[..., -1]
