"""A scripted IK expert that drives the arm through the paper's tasks with privileged state.

It reads the true grasp pose from the env and steers the TCP with the continuous Jacobian IK:
Task 1 to the pre-grasp pose, Task 2 to the grasp point, Task 3 closes the hand. Tests use it to
reach every task's success, the main job uses it to show the pipeline, and it is the reference the
learned policies are compared against. (The teleop issue's scripted *operator* sees only the
published state; this expert does not pretend to be one.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .agents.rcgrasp_arm import ARM_VELOCITY_LIMITS
from .ik import ArmKinematics, IKConfig, ik_velocity, pose_error
from .objects.cup import nearest_equivalent_grasp


@dataclass(frozen=True)
class ExpertConfig:
    pregrasp_distance: float = 0.10
    """Task 1 aims this far in front of the grasp point on the grasp axis, m"""
    ik: IKConfig = IKConfig()


class IKExpert:
    """Computes `pd_joint_vel` actions for one env (num_envs == 1) of the RCGrasp tasks."""

    def __init__(self, env, config: ExpertConfig = ExpertConfig()):
        self.env = env.unwrapped
        if self.env.num_envs != 1:
            raise ValueError(f"IKExpert drives a single env (CPU sim); got num_envs={self.env.num_envs}")
        if self.env.agent.control_mode != "pd_joint_vel":
            raise ValueError(f"IKExpert emits pd_joint_vel actions; the env uses {self.env.agent.control_mode}")
        self.config = config
        self.kinematics = ArmKinematics(self.env.agent.robot)
        self.velocity_scale = ARM_VELOCITY_LIMITS * self.env.agent.velocity_action_fraction

    def _base_inv(self) -> np.ndarray:
        return np.linalg.inv(self.env.agent.robot.pose.to_transformation_matrix()[0].cpu().numpy())

    def qpos(self) -> np.ndarray:
        return self.env.agent.robot.get_qpos()[0].cpu().numpy().astype(np.float64)

    def goal(self, task: int) -> np.ndarray:
        """The TCP goal of `task` in the robot base frame (4x4)."""
        grasp = self._base_inv() @ self.env.grasp_pose().to_transformation_matrix()[0].cpu().numpy()
        grasp = nearest_equivalent_grasp(grasp, self.kinematics.tcp_pose(self.qpos()))
        if task == 1:
            back = np.eye(4)
            back[2, 3] = -self.config.pregrasp_distance
            return grasp @ back
        return grasp

    def action_to(self, target: np.ndarray, gripper: float) -> torch.Tensor:
        """The action moving the TCP toward `target` (base frame) with gripper command in [-1, 1]."""
        q = self.qpos()
        error = pose_error(self.kinematics.tcp_pose(q), target)
        qdot = ik_velocity(self.kinematics.jacobian(q), error, self.velocity_scale, self.config.ik)
        action = np.zeros(7, dtype=np.float32)
        action[:6] = qdot / self.velocity_scale
        action[6] = gripper
        return torch.as_tensor(action)

    def act(self, task: int) -> torch.Tensor:
        """The expert's action for the active `task` (1, 2 or 3)."""
        if task == 3:
            return self.action_to(self.goal(3), gripper=-1.0)
        return self.action_to(self.goal(task), gripper=1.0)


def run_expert_episode(env, seed: int, max_steps: int | None = None) -> dict:
    """Run the expert through one episode; returns success, steps and the tasks it went through."""
    expert = IKExpert(env)
    obs, info = env.reset(seed=seed)
    task = int(info["next_task"][0])
    tasks_seen, steps, reward_sum = [task], 0, 0.0
    limit = max_steps or env.unwrapped.step_limit
    for steps in range(1, limit + 1):
        obs, reward, terminated, truncated, info = env.step(expert.act(task))
        reward_sum += float(reward[0])
        task = int(info["next_task"][0])
        if task != tasks_seen[-1]:
            tasks_seen.append(task)
        if bool(terminated[0]) or bool(truncated[0]):
            break
    return dict(success=bool(info["success"][0]), steps=steps, tasks=tasks_seen, reward=reward_sum,
                fail=bool(info["fail"][0]), info=info)
