"""Initial states of Tasks 2 and 3 from the learned previous-task policies, as in the paper.

The chained env runs the learned policies of Tasks 1..k deterministically (the env's task index
picks each); when Task k completes, the arm's configuration and the cup's pose are the start
state of Task k+1. Episodes where Task k is not reached give nothing. When too few states come
out (the previous task is not learned well enough), the caller falls back to the env's scripted
IK starts and says so in the report.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ms_rcgrasp.rl.config import EnvConfig
from ms_rcgrasp.rl.evaluation import policy_actor
from ms_rcgrasp.rl.policy import RecurrentPolicy
from ms_rcgrasp.rl.rollout import make_env
from ms_rcgrasp.rl.start_replay import start_state
from ms_rcgrasp.tasks import CHAINED_ENV_ID
from ms_rcgrasp.tasks.initial_states import InitialStatePool

if TYPE_CHECKING:
    from .config import OrchestratorConfig


def end_states(policies: dict[int, RecurrentPolicy], last_task: int, episodes: int, seed: int,
               step_limit: int = 400, thresholds: dict[str, float] | None = None,
               scene: dict | None = None) -> tuple[InitialStatePool | None, int, int]:
    """Roll out tasks 1..`last_task`; returns (pool of states where `last_task` completed or None,
    number of episodes that got there, env steps taken). `thresholds`: the tolerances the tasks were trained to (a
    precision curriculum's), so a task hands over where its training taught it to, not at the
    env's looser default; `scene`: the training env's object and target frame (`TrainConfig.scene_kwargs`)."""
    kwargs = {"step_limit": step_limit, **(scene or {}), **({"thresholds": thresholds} if thresholds else {})}
    env = make_env(EnvConfig(env_id=CHAINED_ENV_ID, kwargs=kwargs))
    qpos, cup, names, steps = [], [], [], 0
    try:
        for episode in range(episodes):
            state, taken = _rollout(env, policies, last_task, seed + episode)
            steps += taken
            if state is not None:
                qpos.append(state[0])
                cup.append(state[1])
                names.append(env.unwrapped.cup_spec.name)
    finally:
        env.close()
    if not qpos:
        return None, 0, steps
    over_a_set = len(env.unwrapped.cups) > 1  # each state then starts only episodes on its own shape
    pool = InitialStatePool(qpos=np.stack(qpos), cup_pose=np.stack(cup), cups=tuple(names) if over_a_set else None)
    return pool, len(qpos), steps


def _rollout(env, policies: dict[int, RecurrentPolicy], last_task: int, seed: int):
    """The evaluation's deterministic actor, stopped where `last_task` completes."""
    act = policy_actor(policies)
    obs, info = env.reset(seed=seed)
    task = int(info["next_task"])
    start, steps = True, 0
    while True:
        obs, _, terminated, truncated, info = env.step(act(obs, task, start))
        steps += 1
        next_task = int(info["next_task"])
        if next_task > last_task or (next_task == last_task and bool(info.get("success"))):
            return start_state(env), steps
        if terminated or truncated:
            return None, steps
        start = next_task != task
        task = next_task


def next_task_pool(policies: dict[int, RecurrentPolicy], task: int, config: OrchestratorConfig,
                   thresholds: dict[str, float], folder: Path) -> tuple[Path | None, str, int]:
    """Task `task + 1`'s pool from the learned policies of tasks 1..`task`, saved in `folder`: its
    file (None when too few rollouts reached the end of `task`), the note that says so, and the env
    steps it took."""
    pool, reached, steps = end_states(policies, task, config.pool_episodes, seed=50_000 + 1000 * task,
                                      thresholds=thresholds, scene=config.train.scene_kwargs)
    if pool is None or reached < config.min_pool_states:
        return None, (f"task {task + 1} initial states: the learned policies reached the end of task {task} in "
                      f"{reached} of {config.pool_episodes} rollouts (< {config.min_pool_states}); "
                      f"task {task + 1} starts from the env's scripted IK starts instead"), steps
    path = folder / f"task{task + 1}.npz"
    folder.mkdir(exist_ok=True)
    pool.save(path)
    return path, (f"task {task + 1} initial states: {reached} of {config.pool_episodes} rollouts of the learned "
                  f"policies -> {path.name}"), steps
