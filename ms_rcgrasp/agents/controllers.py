"""A velocity-commanded gripper on top of ManiSkill's mimic position controller.

The paper's action is 7 joint velocities, the hand included. ManiSkill drives grippers by
position (a mimic controller keeps the second finger coupled to the first); we keep that drive and
integrate the commanded finger velocity into its target, clipped to the joint range plus a small
squeeze margin so a closed hand keeps pressing on a thin handle instead of going limp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from gymnasium import spaces
from mani_skill.agents.controllers.pd_joint_pos import (
    PDJointPosMimicController,
    PDJointPosMimicControllerConfig,
)
from mani_skill.utils.structs.types import Array


class PDGripperVelMimicController(PDJointPosMimicController):
    config: "PDGripperVelMimicControllerConfig"

    def _initialize_action_space(self):
        n = len(self.control_joint_indices)
        vmax = np.full(n, self.config.max_velocity, dtype=np.float32)
        self.single_action_space = spaces.Box(-vmax, vmax, dtype=np.float32)

    def _target_bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        limits = self.articulation.get_qlimits()[0, self.active_joint_indices]
        return limits[:, 0] - self.config.squeeze, limits[:, 1]

    def set_action(self, action: Array):
        velocity = self._preprocess_action(action)
        self._step = 0
        self._start_qpos = self.qpos
        delta = velocity / self._control_freq
        self._target_qpos[:, self.control_joint_indices] += delta
        self._target_qpos[:, self.mimic_joint_indices] = (
            self._target_qpos[:, self.mimic_control_joint_indices] * self._multiplier[None, :]
            + self._offset[None, :]
        )
        low, high = self._target_bounds()
        self._target_qpos = torch.clamp(self._target_qpos, low, high)
        self.set_drive_targets(self._target_qpos)

    def get_state(self) -> dict:
        """A copy: `set_action` adds to the target in place, and a saved state that aliased it
        changed with the next step (a state round trip then put the finger 0.7 mm off)."""
        return {"target_qpos": self._target_qpos.clone()}

    def set_state(self, state: dict):
        self._target_qpos = state["target_qpos"].clone()
        self.set_drive_targets(self._target_qpos)


@dataclass
class PDGripperVelMimicControllerConfig(PDJointPosMimicControllerConfig):
    """Finger velocity command (m/s, normalised to [-1, 1]) integrated into a clipped target."""

    max_velocity: float = 0.1
    """finger speed at action 1.0, m/s"""
    squeeze: float = 0.004
    """how far past the closed limit the target may go, m: the drive then presses with
    stiffness * squeeze (capped by force_limit) on whatever is between the fingers"""
    controller_cls = PDGripperVelMimicController
