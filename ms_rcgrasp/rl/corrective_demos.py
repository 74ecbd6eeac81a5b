"""Corrective demo frames: the demos' states with the arm moved off the operator's path, labelled
with what the teleop client would have commanded there (DART, Laskey et al. 2017, without new demos).

A cloned policy that never saw a state off the operator's path has no action that leads back to
it: the plain clones of Task 1 passed within 2-6 cm of the pre-grasp pose and drifted on
(docs/learning.md). Every recorded frame holds what such a label needs: the arm's joint positions,
the operator's target pose (the hand the human moved), and the cup's pose. The demos' actions are
the teleop client's continuous Jacobian IK following that target, so for an arm moved by a joint
offset the label is the same IK, from the moved arm toward the same target: the action the
demonstration system itself would have sent had the arm been there. The moved arm's pose state
comes from the arm's own kinematic model (SAPIEN's Pinocchio model of the URDF). A copy may also
move the cup on the table, the operator's target moved with it (the same rigid motion): the arm
then stands where the operator had it, off the path toward the moved cup. No simulation step is taken and nothing privileged is read: the target is the
operator's, not the grasp. The network still acts alone; only its training frames are more.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from ..agents.rcgrasp_arm import ARM_VELOCITY_LIMITS, RCGraspArm
from ..ik import IKConfig, ik_velocity, pose_error
from ..paths import ARM_URDF
from ..tasks.pose_state import ARM_FRAME_LINKS, HAND_FRAME_LINK, TCP_FRAME_LINK, frame_slice

if TYPE_CHECKING:
    from ..demos.dataset import DemoSet, TaskSegments

N_ARM = 6
LABEL_TOLERANCE = 1e-3
"""a frame whose recorded action is not the IK toward its recorded target (the client held the
arm before the first target arrived, or its safety filter moved the target) gets no copies"""


@dataclass(frozen=True)
class CorrectiveConfig:
    copies: int = 0
    """perturbed copies of each demo segment added to the behaviour-cloning frames (0: off)"""
    joint_noise: float = 0.05
    """std (rad) of each copy's offset of the six arm joints, constant along the copy so that the
    LSTM's window sees a consistent motion beside the operator's"""
    tasks: tuple[int, ...] = (1, 2)
    """the cloned tasks that get copies. Not Task 3 by default: its frames close the hand, and a
    copy moved centimetres off the handle would teach closing there"""
    cup_shift: float = 0.0
    """std (m) of each copy's shift of the cup on the table (x and y), the operator's target moved
    with it: 50 demos sample the cup's placement sparsely, and a clone that only saw those 50
    learns arm poses for them rather than poses relative to the cup"""
    cup_yaw: float = 0.0
    """std (rad) of each copy's turn of the cup (and the target with it) about its vertical axis"""

    def __post_init__(self):
        if min(self.copies, self.joint_noise, self.cup_shift, self.cup_yaw) < 0 or not set(self.tasks) <= {1, 2, 3}:
            raise ValueError(f"corrective demos need copies, joint_noise, cup_shift and cup_yaw >= 0 and tasks "
                             f"among 1-3, got {self}")


class ArmModel:
    """Forward kinematics of the pose state's arm frames and the teleop client's IK action, from
    the URDF alone (no env): SAPIEN's Pinocchio model of the arm."""

    def __init__(self):
        import sapien

        scene = sapien.Scene()
        articulation = scene.create_urdf_loader().load(str(ARM_URDF))
        self.model = articulation.create_pinocchio_model()
        names = [link.name for link in articulation.get_links()]
        self.frame_links = [names.index(n) for n in (*ARM_FRAME_LINKS, HAND_FRAME_LINK, TCP_FRAME_LINK)]
        self.tcp = names.index(TCP_FRAME_LINK)
        limits = np.asarray(articulation.get_qlimits(), dtype=np.float64)
        self.lower, self.upper = limits[:, 0], limits[:, 1]
        self.velocity_scale = ARM_VELOCITY_LIMITS * RCGraspArm.velocity_action_fraction
        self.ik = IKConfig()

    def frames(self, q: np.ndarray) -> np.ndarray:
        """[56]: position and canonical quaternion (w >= 0) of the arm's eight pose-state frames."""
        self.model.compute_forward_kinematics(np.asarray(q, dtype=np.float64))
        out = []
        for index in self.frame_links:
            pose = self.model.get_link_pose(index)
            quaternion = np.asarray(pose.q)
            out.append(np.concatenate([pose.p, quaternion if quaternion[0] >= 0 else -quaternion]))
        return np.concatenate(out)

    def action(self, q: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The arm part (6) of the teleop client's action toward `goal` (4x4, base frame)."""
        q = np.asarray(q, dtype=np.float64)
        self.model.compute_forward_kinematics(q)
        tcp = self.model.get_link_pose(self.tcp).to_transformation_matrix()
        local = self.model.compute_single_link_local_jacobian(q, self.tcp)[:, :N_ARM]
        jacobian = np.vstack([tcp[:3, :3] @ local[:3], tcp[:3, :3] @ local[3:]])
        return ik_velocity(jacobian, pose_error(tcp, goal), self.velocity_scale, self.ik) / self.velocity_scale


@lru_cache(maxsize=1)
def arm_model() -> ArmModel:
    return ArmModel()


def _goal(step: dict) -> np.ndarray:
    goal = np.eye(4)
    w, x, y, z = step["target_orientation"]
    goal[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    goal[:3, 3] = step["target_position"]
    return goal


def cup_motion(cup: np.ndarray, shift: np.ndarray, yaw: float) -> np.ndarray:
    """[4, 4] rigid motion of the base frame that turns the cup (pose [7]: position, quaternion
    wxyz) by `yaw` about the vertical through its origin and then shifts it by `shift` (x, y)."""
    motion = np.eye(4)
    motion[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
    motion[:3, 3] = cup[:3] - motion[:3, :3] @ cup[:3]
    motion[:2, 3] += shift
    return motion


def moved_pose(pose: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """A pose [7] (position, quaternion wxyz, canonical w >= 0) carried by `motion` [4, 4]."""
    w, x, y, z = pose[3:]
    rotation = Rotation.from_matrix(motion[:3, :3]) * Rotation.from_quat([x, y, z, w])
    qx, qy, qz, qw = rotation.as_quat()
    quaternion = np.array([qw, qx, qy, qz]) * (1.0 if qw >= 0 else -1.0)
    return np.concatenate([motion[:3, :3] @ pose[:3] + motion[:3, 3], quaternion])


def corrective_copies(steps: list[dict], config: CorrectiveConfig, rng: np.random.Generator,
                      model: ArmModel | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """`config.copies` perturbed copies of one demo segment (its recorded step frames, in order):
    each an (obs [T', 63], actions [T', 7]) pair over the frames whose label the IK reproduces.
    A copy moves the arm by one joint offset and (with `cup_shift` / `cup_yaw`) the cup and the
    operator's target by one rigid motion, both constant along the copy."""
    model = model or arm_model()
    if not steps or any("qpos" not in s for s in steps):
        return []
    target = frame_slice("target")
    usable = []
    for step in steps:
        q, action = np.asarray(step["qpos"], dtype=np.float64), np.asarray(step["action"], dtype=np.float64)
        goal = _goal(step)
        if np.abs(model.action(q, goal) - action[:N_ARM]).max() <= LABEL_TOLERANCE:
            usable.append((q, goal, action, np.asarray(step["pose_state"], dtype=np.float64)[target]))
    copies = []
    for _ in range(config.copies if usable else 0):
        offset = rng.normal(0.0, config.joint_noise, N_ARM)
        motion = np.eye(4)
        if config.cup_shift > 0 or config.cup_yaw > 0:  # drawn only then: copies without it stay as they were
            motion = cup_motion(usable[0][3], rng.normal(0.0, config.cup_shift, 2), rng.normal(0.0, config.cup_yaw))
        obs, actions = [], []
        for q, goal, action, cup in usable:
            moved = q.copy()
            moved[:N_ARM] = np.clip(q[:N_ARM] + offset, model.lower[:N_ARM], model.upper[:N_ARM])
            obs.append(np.concatenate([model.frames(moved), moved_pose(cup, motion)]))
            actions.append(np.concatenate([model.action(moved, motion @ goal), action[N_ARM:]]))
        copies.append((np.asarray(obs, dtype=np.float32), np.asarray(actions, dtype=np.float32)))
    return copies


def with_corrective_copies(demos: "DemoSet", task_index: int, config: CorrectiveConfig, seed: int = 0,
                           target_frame: str = "cup") -> "TaskSegments":
    """The task's demo segments followed by `config.copies` corrective copies of each (every copy
    a segment of its own: the LSTM's state resets at its start), states with `target_frame` in
    their target slot (`demos.dataset.in_target_frame`)."""
    from ..demos.dataset import TaskSegments, in_target_frame

    plain = demos.segments(task_index, target_frame=target_frame)
    if config.copies <= 0:
        return plain
    rng = np.random.default_rng(seed)
    obs, actions, starts, lengths = [plain.obs], [plain.actions], [plain.episode_starts], list(plain.lengths)
    for episode, steps in demos.task_steps(task_index):
        for copy_obs, copy_actions in corrective_copies(steps, config, rng):
            obs.append(in_target_frame(copy_obs, episode, target_frame))
            actions.append(copy_actions)
            starts.append(np.arange(len(copy_obs)) == 0)
            lengths.append(len(copy_obs))
    return TaskSegments(task_index, np.concatenate(obs), np.concatenate(actions), np.concatenate(starts), lengths)
