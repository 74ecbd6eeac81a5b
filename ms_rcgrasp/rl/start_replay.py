"""Failed starts replayed: a worker's memory of the start states its policy failed from.

The deterministic Task 1 policies fail on a few cup placements again and again (docs/learning.md,
*Task 1's stalls*), placements the env's start distribution draws about as often as any other.
Prioritized level replay (Jiang et al., ICML 2021) trains more on the levels with the most left
to learn; here, in its simplest form, a "level" is an episode's start state (the arm's joints and
the cup's pose, as an initial-state pool holds them): a failed episode's start is kept, a share
of resets starts there again, and a replayed start leaves the memory once the policy succeeds
from it. Worker-local: nothing travels over the network, and the learner keeps replayed
episodes out of the window its stage rules read (they are harder by design).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..tasks.initial_states import single_start

if TYPE_CHECKING:
    import gymnasium as gym

    from .config import StartReplayConfig, TrainConfig

ReplayStart = tuple[np.ndarray, np.ndarray, "str | None"]
"""(qpos [8], cup_pose [7], the shape it was reached on when the env draws from a set, else None)"""


class FailedStartReplay:
    """The failed starts of one worker's episodes and the choice of which reset replays one."""

    def __init__(self, config: StartReplayConfig, seed: int):
        self.config = config
        self.rng = np.random.default_rng(seed)
        self.starts: list[ReplayStart] = []
        """the failed episodes' starts, oldest first"""

    def __len__(self) -> int:
        return len(self.starts)

    def sample(self) -> dict | None:
        """The reset options of a replayed start (taken out of the memory: `record` puts it back
        if it fails again), or None for a reset from the env's own distribution."""
        if not self.starts or self.rng.random() >= self.config.share:
            return None
        return {"initial_states": single_start(*self.starts.pop(int(self.rng.integers(len(self.starts)))))}

    def record(self, start: ReplayStart, success: bool) -> None:
        """A finished episode that began at `start`: kept if it failed (the oldest kept start goes
        once the memory is full)."""
        if success:
            return
        self.starts.append(start)
        del self.starts[:-self.config.capacity]


def start_state(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    """The arm's joints and the cup's pose of `env` now, as an initial-state pool holds them."""
    base = env.unwrapped
    return (base.agent.robot.get_qpos()[0].cpu().numpy().copy(), base.cup.pose.raw_pose[0].cpu().numpy().copy())


def replay_start(env: gym.Env) -> ReplayStart:
    """`start_state` with the shape it is on, when the env draws its mug from a set."""
    base = env.unwrapped
    return (*start_state(env), base.cup_spec.name if len(getattr(base, "cups", ())) > 1 else None)


def replay_for(config: TrainConfig, env: gym.Env, seed: int) -> FailedStartReplay | None:
    """The failed-start memory of a one-task RCGrasp env whose task is in `start_replay.tasks`
    (else None): workers and the synchronous trainer build theirs alike."""
    tasks = getattr(env.unwrapped, "task_sequence", None)
    if config.single_policy or tasks is None or len(tasks) != 1 or tasks[0] not in config.start_replay.tasks:
        return None
    return FailedStartReplay(config.start_replay, seed)
