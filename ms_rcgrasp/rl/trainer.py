"""The synchronous trainer: acting and learning alternate in one process, on the same code.

Same collector, same learner, same chunks as the distributed pipeline, without transport: the
reference the pipeline benchmark compares against, and the quickest way to debug an algorithm
change: `SyncTrainer(config).run()`, no command of its own.
"""

from __future__ import annotations

import logging
from typing import Callable

import torch

from ..demos.dataset import TaskSegments
from .config import TrainConfig
from .learner import Learner
from .policy import RecurrentPolicy
from .reverse_curriculum import sampler_for
from .rollout import RolloutCollector, env_tasks, make_env
from .start_replay import replay_for

log = logging.getLogger("rcgrasp.trainer")
UpdateCallback = Callable[[int, dict], None]


class SyncTrainer:
    def __init__(self, config: TrainConfig, worker_id: str = "sync", demos: dict[int, TaskSegments] | None = None):
        """`demos` per task overrides `config.demos` (tests build segments in memory)."""
        self.config = config
        torch.set_num_threads(config.torch_threads)
        self.env = make_env(config.env)
        tasks = env_tasks(self.env, config.single_policy)
        self.learner = Learner(config, tasks, demos)
        policies = {task: RecurrentPolicy(config.policy_for(task)) for task in tasks}
        self.collector = RolloutCollector(self.env, policies, config.chunk_steps, worker_id, seed=config.seed,
                                          single_policy=config.single_policy,
                                          start_sampler=sampler_for(config, tasks, config.seed),
                                          start_replay=replay_for(config, self.env, config.seed))
        for task, task_learner in self.learner.task_learners.items():
            stats = task_learner.warm_start()
            if stats:
                log.info("task %d BC warm start: %s", task, stats)
            self._publish(task)

    def _publish(self, task: int) -> None:
        """New weights, and the curriculum's frontiers, as the learner node publishes them."""
        task_learner = self.learner.task_learners[task]
        weights = task_learner.weights()
        self.collector.set_weights(task, weights.policy_version, weights.arrays)
        sampler = self.collector.start_sampler
        if task_learner.curriculum is not None and sampler is not None and sampler.task == task:
            sampler.update(task_learner.curriculum.frontiers, task_learner.curriculum.solved)

    def run(self, on_update: UpdateCallback | None = None) -> list[dict]:
        """Train until `total_env_steps` are learned from; returns every update's stats."""
        history = []
        while not self.learner.done:
            chunks = self.collector.collect(self.config.chunk_steps)
            for chunk in chunks:
                self.learner.submit(chunk)
            for task, stats in self.learner.step().items():
                self._publish(task)
                stats["task"] = task
                history.append(stats)
                log.info("task %d update %d: %d env steps, return %.3f, success %.2f", task,
                         self.learner.task_learners[task].updates, stats["env_steps"],
                         stats.get("episode/return", float("nan")), stats.get("episode/success_rate", float("nan")))
                if on_update:
                    on_update(task, stats)
        return history

    def close(self) -> None:
        self.env.close()
