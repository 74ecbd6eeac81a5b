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
        """The arm part (6) of the teleop client's action toward `goal` (4x4, base frame); for a
        batch, q [N, dof] and goals [N, 4, 4] give [N, 6]: the kinematics per state, the IK law
        once for the batch (per call it dominated labelling a demo set)."""
        q = np.asarray(q, dtype=np.float64)
        if q.ndim == 1:
            return self.action(q[None], np.asarray(goal)[None])[0]
        tcp, jacobian = zip(*(self._tcp_and_jacobian(state) for state in q))
        error = pose_error(np.stack(tcp), goal)
        return ik_velocity(np.stack(jacobian), error, self.velocity_scale, self.ik) / self.velocity_scale

    def _tcp_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The TCP's pose (4x4) and its arm Jacobian [v; w] in the base frame, at one state."""
        self.model.compute_forward_kinematics(q)
        tcp = self.model.get_link_pose(self.tcp).to_transformation_matrix()
        local = self.model.compute_single_link_local_jacobian(q, self.tcp)[:, :N_ARM]
        return tcp, np.vstack([tcp[:3, :3] @ local[:3], tcp[:3, :3] @ local[3:]])


@lru_cache(maxsize=1)
def arm_model() -> ArmModel:
    return ArmModel()


def _goals(steps: list[dict]) -> np.ndarray:
    """[T, 4, 4]: the operator's target pose at each recorded step."""
    w, x, y, z = np.asarray([s["target_orientation"] for s in steps], dtype=np.float64).T
    goals = np.tile(np.eye(4), (len(steps), 1, 1))
    goals[:, :3, :3] = Rotation.from_quat(np.stack([x, y, z, w], axis=1)).as_matrix()
    goals[:, :3, 3] = [s["target_position"] for s in steps]
    return goals


def cup_motion(cup: np.ndarray, shift: np.ndarray, yaw: float) -> np.ndarray:
    """[4, 4] rigid motion of the base frame that turns the cup (pose [7]: position, quaternion
    wxyz) by `yaw` about the vertical through its origin and then shifts it by `shift` (x, y)."""
    motion = np.eye(4)
    motion[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
    motion[:3, 3] = cup[:3] - motion[:3, :3] @ cup[:3]
    motion[:2, 3] += shift
    return motion


def moved_pose(pose: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """A pose [7] (position, quaternion wxyz, canonical w >= 0), or a batch [..., 7], carried by
    `motion` [4, 4]."""
    pose = np.asarray(pose, dtype=np.float64)
    wxyz = pose[..., 3:].reshape(-1, 4)
    rotation = Rotation.from_matrix(motion[:3, :3]) * Rotation.from_quat(wxyz[:, [1, 2, 3, 0]])
    quaternion = rotation.as_quat()[:, [3, 0, 1, 2]]
    quaternion *= np.where(quaternion[:, :1] >= 0, 1.0, -1.0)
    position = pose[..., :3] @ motion[:3, :3].T + motion[:3, 3]
    return np.concatenate([position, quaternion.reshape(pose[..., 3:].shape)], axis=-1)


def corrective_copies(steps: list[dict], config: CorrectiveConfig, rng: np.random.Generator,
                      model: ArmModel | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """`config.copies` perturbed copies of one demo segment (its recorded step frames, in order):
    each an (obs [T', 63], actions [T', 7]) pair over the frames whose label the IK reproduces.
    A copy moves the arm by one joint offset and (with `cup_shift` / `cup_yaw`) the cup and the
    operator's target by one rigid motion, both constant along the copy."""
    model = model or arm_model()
    if not steps or any("qpos" not in s for s in steps):
        return []
    q = np.asarray([s["qpos"] for s in steps], dtype=np.float64)
    recorded = np.asarray([s["action"] for s in steps], dtype=np.float64)
    goals = _goals(steps)
    usable = np.abs(model.action(q, goals) - recorded[:, :N_ARM]).max(axis=1) <= LABEL_TOLERANCE
    q, recorded, goals = q[usable], recorded[usable], goals[usable]
    cups = np.asarray([s["pose_state"] for s in steps], dtype=np.float64)[usable][:, frame_slice("target")]
    copies = []
    for _ in range(config.copies if len(q) else 0):
        offset = rng.normal(0.0, config.joint_noise, N_ARM)
        motion = np.eye(4)
        if config.cup_shift > 0 or config.cup_yaw > 0:  # drawn only then: copies without it stay as they were
            motion = cup_motion(cups[0], rng.normal(0.0, config.cup_shift, 2), rng.normal(0.0, config.cup_yaw))
        moved = q.copy()
        moved[:, :N_ARM] = np.clip(q[:, :N_ARM] + offset, model.lower[:N_ARM], model.upper[:N_ARM])
        obs = np.concatenate([np.stack([model.frames(state) for state in moved]), moved_pose(cups, motion)], axis=1)
        actions = np.concatenate([model.action(moved, motion @ goals), recorded[:, N_ARM:]], axis=1)
        copies.append((obs.astype(np.float32), actions.astype(np.float32)))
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
