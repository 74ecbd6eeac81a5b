"""A task only a policy with memory can solve, for testing recurrent PPO end to end.

The first observation shows a cue (+1 or -1); the next `delay` observations are blank; the last one
says "answer now". Only the answer is rewarded: cue * action, so a memoryless policy earns 0 on
average and a perfect one 1 per episode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

ENV_ID = "RCGraspTest-CueRecall-v0"


class CueRecallEnv(gym.Env):
    def __init__(self, delay: int = 4):
        self.delay = delay
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.cue, self.t = float(self.np_random.choice([-1.0, 1.0])), 0
        return np.array([self.cue, 0.0], np.float32), {}

    def step(self, action):
        self.t += 1
        answering = self.t == self.delay + 1
        reward = self.cue * float(np.clip(action[0], -1, 1)) if answering else 0.0
        obs = np.array([0.0, 1.0 if self.t == self.delay else 0.0], np.float32)
        return obs, reward, answering, False, {"success": answering and reward > 0.5}


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point=CueRecallEnv)
