"""Trajectory chunks for tests: the arrays of a run's chunk shape, all zero (the caller sets episodes)."""

from __future__ import annotations

import numpy as np

from ms_rcgrasp.messages import TRAJECTORY_STEP_FLAGS, TRAJECTORY_STEP_FLOATS
from ms_rcgrasp.rl.config import TrainConfig


def zero_arrays(config: TrainConfig) -> dict[str, np.ndarray]:
    t, p = config.chunk_steps, config.policy
    arrays = {name: np.zeros(t, np.float32) for name in TRAJECTORY_STEP_FLOATS}
    arrays.update({name: np.zeros(t, bool) for name in TRAJECTORY_STEP_FLAGS},
                  obs=np.zeros((t, p.obs_dim), np.float32), actions=np.zeros((t, p.action_dim), np.float32),
                  h0=np.zeros((p.layers, p.hidden), np.float32), c0=np.zeros((p.layers, p.hidden), np.float32),
                  last_value=np.zeros(1, np.float32))
    return arrays
