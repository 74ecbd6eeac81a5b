"""A 2-D point reach with a proportional-control expert: demos and policy share the start-state
distribution, so GAIL's effect on the actions shows within a few thousand steps."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from ms_rcgrasp.demos.dataset import TaskSegments

ENV_ID = "RCGraspTest-PointReach-v0"


def expert_action(obs: np.ndarray) -> np.ndarray:
    return np.clip(4.0 * (obs[2:] - obs[:2]), -1.0, 1.0).astype(np.float32)


class PointReachEnv(gym.Env):
    """obs (position, goal); action: velocity (0.1 per unit per step); success within 0.05."""

    def __init__(self, max_steps: int = 40):
        self.max_steps = max_steps
        self.observation_space = gym.spaces.Box(-2.0, 2.0, (4,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.p, self.g, self.t = self.np_random.uniform(-1, 1, 2), self.np_random.uniform(-1, 1, 2), 0
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.p, self.g]).astype(np.float32)

    def step(self, action):
        self.t += 1
        before = np.linalg.norm(self.g - self.p)
        self.p = np.clip(self.p + 0.1 * np.clip(action, -1, 1), -1.5, 1.5)
        distance = np.linalg.norm(self.g - self.p)
        success = distance < 0.05
        return self._obs(), float(before - distance), success, self.t >= self.max_steps, {"success": success}


def expert_segments(episodes: int, seed: int = 100) -> TaskSegments:
    env = PointReachEnv()
    obs_, actions, starts = [], [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        done, first = False, True
        while not done:
            action = expert_action(obs)
            obs_.append(obs), actions.append(action), starts.append(first)
            obs, _, terminated, truncated, _ = env.step(action)
            done, first = terminated or truncated, False
    lengths = np.diff(np.flatnonzero(np.r_[starts, True])).tolist()
    return TaskSegments(0, np.array(obs_, np.float32), np.array(actions, np.float32), np.array(starts), lengths)


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point=PointReachEnv)
