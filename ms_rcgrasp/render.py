"""Render the workspace (arm, table, cup and the grasp axis) to a PNG with SAPIEN's renderer.

On a machine without a GPU this is SAPIEN's CPU path through lavapipe (software Vulkan); the
bootstrap checks that it is available.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from PIL import Image

SETTLE_STEPS = 10  # let the cup settle on the table before the picture


def render_scene(out: str | Path, seed: int = 0, env_id: str | None = None) -> Path:
    """Reset `env_id` (default: the scene shared by all tasks) with `seed`, let it settle, save a PNG."""
    env = _make_env(env_id)
    try:
        env.reset(seed=seed)
        for _ in range(SETTLE_STEPS):
            env.step(torch.zeros(env.action_space.shape))
        return save_frame(env.render(), out)
    finally:
        env.close()


def save_frame(image, out: str | Path) -> Path:
    """Write the first env's frame of a ManiSkill `render()` result ([B, H, W, 3]) as a PNG."""
    frame = image[0].cpu().numpy() if isinstance(image, torch.Tensor) else np.asarray(image)[0]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(frame.astype(np.uint8)).save(out)
    return out


def _make_env(env_id: str | None):
    kwargs = dict(obs_mode="state_dict", render_mode="rgb_array", control_mode="pd_joint_vel", reward_mode="none")
    if env_id is None:
        from .tasks.base_env import RCGraspBaseEnv

        return RCGraspBaseEnv(**kwargs)
    import gymnasium as gym

    return gym.make(env_id, **kwargs).unwrapped
