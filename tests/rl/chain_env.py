"""A scripted stand-in for the chained grasp env: tasks 1, 2, 3 succeed after fixed step counts.

It speaks the `RCGrasp-Grasp-v1` info protocol the collector reads (`next_task`, `task_success`,
`task_return`, `success`), so the per-task streams and the next-task credit can be checked
exactly. Each step pays the active task's number as reward, so U(k) = k * steps of task k."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class ChainEnv(gym.Env):
    task_sequence = (1, 2, 3)

    def __init__(self, task_steps=(5, 4, 3), step_limit: int = 100, obs_dim: int = 3):
        self.task_steps, self.step_limit = task_steps, step_limit
        self.observation_space = gym.spaces.Box(-10, 10, (obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1, 1, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.position, self.in_task, self.returns = 0, 0, 0, np.zeros(3, np.float32)
        return self._obs(), {"next_task": 1}

    def _obs(self):
        return np.array([self.t, self.position, self.in_task], np.float32)

    def step(self, action):
        task = self.task_sequence[self.position]
        self.t, self.in_task = self.t + 1, self.in_task + 1
        reward = float(task)
        self.returns[self.position] += reward
        task_success = self.in_task >= self.task_steps[self.position]
        last = self.position == len(self.task_sequence) - 1
        info = {"task": task, "task_success": task_success, "success": task_success and last,
                "task_return": self.returns.copy()}
        if task_success and not last:
            self.position, self.in_task = self.position + 1, 0
        info["next_task"] = self.task_sequence[self.position]
        return self._obs(), reward, task_success and last, self.t >= self.step_limit, info
