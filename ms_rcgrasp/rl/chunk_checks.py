"""What the learner checks in a worker's trajectory chunk before any of it is used.

A certificate says who sent a chunk, not that its content is sane (docs/security.md): a chunk of
float64 arrays passed the decoder once and crashed the LSTM's update, and invented episode
statistics switched a stage. So every array is checked against the run (dtype, shape, finite
values within documented bounds, consistent flags), and every episode statistic against the
chunk's own arrays: an episode a chunk reports must end in it, a success must end on a success
flag, and a return the chunk holds whole must be the sum of its rewards. The bounds are loose:
they catch a wrong sender, not a policy that explores widely.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..messages import TRAJECTORY_STEP_FLAGS, TRAJECTORY_STEP_FLOATS, TrajectoryChunk
from .config import TrainConfig

FLOAT_ARRAYS = TRAJECTORY_STEP_FLOATS + ("h0", "c0", "last_value")
FLAG_ARRAYS = TRAJECTORY_STEP_FLAGS


@dataclass(frozen=True)
class ChunkBounds:
    """Largest magnitudes a chunk's values may have (docs/protocol.md)."""

    obs: float = 1e3
    """m, unit quaternion entries and grasp-relative features of the pose state: a few at most"""
    action: float = 100.0
    """a sampled action (mean + std x noise) before the env clips it to [-1, 1]"""
    reward: float = 1e3
    """env reward per step: the largest term, Task 3's success, is 100 (Task 2's axis progress
    pays 1000 per m, a few cm a step at most)"""
    next_task_reward: float = 1e6
    """U(i+1), a whole task's reward sum: at most a step limit of per-step rewards"""
    logprob: float = 1e4
    value: float = 1e4
    """the critic's standardised values"""
    lstm_state: float = 1e3


BOUNDS = ChunkBounds()


def chunk_problem(chunk: TrajectoryChunk, config: TrainConfig, bounds: ChunkBounds = BOUNDS) -> str | None:
    """Why the chunk's arrays cannot be this run's or cannot be learned from, or None."""
    a, p, t = chunk.arrays, config.policy, config.chunk_steps
    shapes = {"obs": (t, p.obs_dim), "actions": (t, p.action_dim), "h0": (p.layers, p.hidden), "c0": (p.layers, p.hidden),
              "last_value": (1,), **{name: (t,) for name in ("logprobs", "values", "rewards", "next_task_rewards",
                                                              "truncation_values", *FLAG_ARRAYS)}}
    for name, shape in shapes.items():
        if a[name].shape != shape:
            return f"array {name!r} has shape {a[name].shape}, this run expects {shape}"
    for name in FLOAT_ARRAYS:
        if a[name].dtype != np.float32:
            return f"array {name!r} is {a[name].dtype}, the protocol's dtype is float32"
    for name in FLAG_ARRAYS:
        if a[name].dtype != np.bool_:
            return f"array {name!r} is {a[name].dtype}, the protocol's dtype is bool"
    limits = {"obs": bounds.obs, "actions": bounds.action, "rewards": bounds.reward,
              "next_task_rewards": bounds.next_task_reward, "logprobs": bounds.logprob, "values": bounds.value,
              "truncation_values": bounds.value, "last_value": bounds.value, "h0": bounds.lstm_state,
              "c0": bounds.lstm_state}
    for name, limit in limits.items():
        if not np.all(np.abs(a[name]) <= limit):  # False for NaN too
            return f"array {name!r} holds values beyond +-{limit:g} (or not finite)"
    if np.any(a["success"] & ~a["terminated"]):
        return "a success flag on a step that did not terminate"
    if np.any(a["terminated"] & a["truncated"]):
        return "a step both terminated and truncated"
    return None


def supported_episodes(chunk: TrajectoryChunk, whole_episodes: bool,
                       bounds: ChunkBounds = BOUNDS) -> tuple[list[dict], list[str]]:
    """Split the chunk's episode statistics into (those its arrays support, why each other one is
    refused). Each entry must end at one of the chunk's episode ends, in order, on a success flag
    exactly when it claims success; its return must fit its length at the reward bound, and when
    `whole_episodes` (one policy sees every step of its episodes: a single task's env, or a single
    policy) and the episode began in the chunk, equal the sum of the rewards the chunk holds."""
    a = chunk.arrays
    ends = np.flatnonzero(a["terminated"] | a["truncated"])
    starts = np.flatnonzero(a["episode_starts"])
    booked, refused, cursor = [], [], 0
    for entry in chunk.episode_stats:
        success = bool(entry.get("success"))
        match = next((i for i in range(cursor, len(ends)) if bool(a["success"][ends[i]]) == success), None)
        if match is None:
            refused.append("an episode the chunk's arrays do not end" + (" with a success" if success else ""))
            continue
        cursor, end = match + 1, int(ends[match])
        if abs(entry["return"]) > entry.get("length", 0) * bounds.reward:
            refused.append("a return beyond its length's reward bound")
            continue
        began = starts[starts <= end]
        if whole_episodes and len(began):  # the episode ending here began at the last start before it
            first = int(began[-1])
            held = float(a["rewards"][first:end + 1].astype(np.float64).sum())
            if entry.get("length") != end - first + 1 or not np.isclose(entry["return"], held, rtol=1e-4, atol=1e-3):
                refused.append("a length or return that is not the chunk's own")
                continue
        booked.append(entry)
    return booked, refused
