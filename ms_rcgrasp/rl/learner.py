"""The central learner's logic, independent of transport: accept chunks, bound policy lag, update.

`Learner.submit` checks each chunk against the run (task, and every array's dtype, shape and
bounds: `chunk_checks`), its episode statistics against its own arrays, and the policy lag cap
(versions between the policy that acted and the one that would learn from it), and queues it per
task; `Learner.step` runs one `TaskLearner.update` for every task with a full batch, and an
update that raises drops its batch instead of the learner. The Zenoh learner node (`workers/learner.py`) and the synchronous trainer both drive it.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter, deque
from pathlib import Path

import numpy as np

from ..logs import RateLimitedLog
from ..messages import TrajectoryChunk
from ..demos.dataset import DemoSet, TaskSegments
from .chunk_checks import chunk_problem, supported_episodes
from .corrective_demos import with_corrective_copies
from .config import TrainConfig
from .task_learner import TaskLearner

log = logging.getLogger("rcgrasp.learner")


def load_demo_segments(config: TrainConfig, tasks: tuple[int, ...]) -> tuple[dict[int, TaskSegments], dict[int, TaskSegments]]:
    """Per task, (the demo segments GAIL learns from, those behaviour cloning fits: the same, with
    `bc.corrective` copies added for the tasks it clones)."""
    if not config.demos:
        return {}, {}
    demos = DemoSet(Path(config.demos))
    demos.require_grasp(cup=config.env.kwargs.get("cup", "default"))
    if config.single_policy:
        return {1: demos.whole_episodes(config.target_frame)}, {}
    pace = {task: config.demo_speedup.get(str(task), 1) for task in tasks}
    plain = {task: demos.segments(task - 1, target_frame=config.target_frame).sped_up(pace[task]) for task in tasks}
    cloned = {task: with_corrective_copies(demos, task - 1, config.bc.corrective, config.seed + task,
                                           config.target_frame).sped_up(pace[task])
              for task in tasks if config.bc.corrective.copies > 0 and task in config.bc.tasks and config.bc.steps_for(task) > 0
              and task in config.bc.corrective.tasks}
    return plain, cloned


MAX_EPISODE_STEPS = 100_000
"""longer than any env's step limit: an episode length beyond it is not a real episode's"""


def episode_problem(episode) -> str | None:
    """Why a finished episode's stats cannot be booked, or None. They reach the stage rules (success
    rates switch stages), so a field of the wrong type, a non-finite return or a length out of range
    is refused before it is averaged (a non-numeric length once crashed the learner)."""
    if not isinstance(episode, dict):
        return "not a map"
    ret, length = episode.get("return"), episode.get("length", 0)
    if isinstance(ret, bool) or not isinstance(ret, (int, float)) or not math.isfinite(ret):
        return "return"
    if isinstance(length, bool) or not isinstance(length, int) or not 0 <= length <= MAX_EPISODE_STEPS:
        return "length"
    for flag in ("success", "fail", "replayed"):
        if not isinstance(episode.get(flag, False), bool):
            return flag
    completed = episode.get("tasks_completed", 0)
    if isinstance(completed, bool) or not isinstance(completed, int) or not 0 <= completed <= 3:
        return "tasks_completed"
    if "start" in episode and not isinstance(episode["start"], dict):
        return "start"
    return None


class Learner:
    def __init__(self, config: TrainConfig, tasks: tuple[int, ...], demos: dict[int, TaskSegments] | None = None,
                 task_learners: dict[int, TaskLearner] | None = None):
        """`task_learners` carries policies (and everything they learned) over from an earlier
        phase: the orchestrator trains Task 1 alone, then Task 2, ..., then all three together."""
        self.config, self.tasks = config, tasks
        task_learners = dict(task_learners or {})
        missing = [task for task in tasks if task not in task_learners]
        bc_demos: dict[int, TaskSegments] = {}
        if missing and demos is None:
            demos, bc_demos = load_demo_segments(config, tuple(missing))
        demos = demos or {}
        task_learners.update({task: TaskLearner(task, config, demos.get(task), bc_demos.get(task)) for task in missing})
        self.task_learners = {task: task_learners[task] for task in tasks}
        self.queues: dict[int, list[tuple[TrajectoryChunk, str]]] = {task: [] for task in tasks}
        """per task, the chunks waiting for a batch with the sender each came from (`submit`)"""
        self.episodes: deque[dict] = deque(maxlen=100)
        """the last 100 episodes from the env's own starts: what the stage rules judge"""
        self.curriculum_episodes: deque[dict] = deque(maxlen=100)
        """the last 100 episodes started at demo frames (the reverse curriculum's, easier by design)"""
        self.replay_episodes: deque[dict] = deque(maxlen=100)
        """the last 100 episodes started where earlier ones failed (`start_replay`, harder by design)"""
        self.episodes_seen = 0
        self.successes_seen = 0
        self.dropped: Counter[str] = Counter()
        """chunks not learned from, by reason"""
        self.rejected_episodes: Counter[str] = Counter()
        """finished episodes' stats not booked, by the field that was wrong"""
        self.lags: list[int] = []
        self.rate_log = RateLimitedLog(log)
        self.started = time.monotonic()
        self.first_chunk_at: float | None = None
        """when the first chunk was accepted: throughput is measured from there (process start-up
        and env construction excluded)"""

    @property
    def env_steps(self) -> int:
        """Env steps learned from (accepted into an update), over all tasks."""
        return sum(t.env_steps for t in self.task_learners.values())

    @property
    def done(self) -> bool:
        return self.env_steps >= self.config.total_env_steps

    def _problem(self, chunk: TrajectoryChunk) -> str | None:
        """Why the chunk cannot be learned from, or None."""
        return self._structure_problem(chunk) or self._lag_problem(chunk)

    def _structure_problem(self, chunk: TrajectoryChunk) -> str | None:
        """Why the chunk is not this run's at all (task, array dtypes, shapes and bounds), or None."""
        if chunk.task not in self.task_learners:
            return f"task {chunk.task} is not trained in this run (tasks {self.tasks})"
        return chunk_problem(chunk, self.config)

    def _lag_problem(self, chunk: TrajectoryChunk) -> str | None:
        lag = self.task_learners[chunk.task].version - chunk.policy_version
        if lag < 0:
            return f"acted by policy version {chunk.policy_version}, newer than the learner's ({lag})"
        if lag > self.config.max_policy_lag:
            return f"stale: policy lag {lag} > max_policy_lag {self.config.max_policy_lag}"
        return None

    def submit(self, chunk: TrajectoryChunk, source: str = "local") -> str | None:
        """Queue a chunk for its task; returns the reason when it is dropped (logged and counted).
        Its episode stats are booked only if the chunk is this run's (task and shapes): a stale
        chunk's finished episodes happened, a foreign chunk's did not. `source`: who sent it (with
        TLS, the worker certificate its key proves), for the batch's share per sender."""
        problem = self._structure_problem(chunk)
        if problem is None:
            self._book_supported(chunk)
            problem = self._lag_problem(chunk)
        if problem is not None:
            self.dropped[problem.split(":")[0]] += 1
            log.debug("dropped a chunk from %s: %s", chunk.worker_id, problem)
            return problem
        self.lags.append(self.task_learners[chunk.task].version - chunk.policy_version)
        if self.first_chunk_at is None:
            self.first_chunk_at = time.monotonic()
        self.queues[chunk.task].append((chunk, source))
        return None

    def _book_supported(self, chunk: TrajectoryChunk) -> None:
        """Book the chunk's well-formed episode statistics that its arrays support (one policy
        sees whole episodes when this learner trains one task, or a single policy)."""
        well_formed = self._well_formed(chunk.episode_stats)
        booked, refused = supported_episodes(TrajectoryChunk(chunk.worker_id, chunk.policy_version, chunk.task,
                                                             chunk.arrays, well_formed), whole_episodes=len(self.tasks) == 1)
        for reason in refused:
            self.rejected_episodes[reason] += 1
        if refused:
            self.rate_log.warning("episode statistics", "refused %d episode statistics from %s: %s", len(refused),
                                  chunk.worker_id, refused[0])
        self.record_episodes(booked)

    def _well_formed(self, stats: list) -> list[dict]:
        good = []
        for episode in stats:
            problem = episode_problem(episode)
            if problem is None:
                good.append(episode)
            else:
                self.rejected_episodes[problem] += 1
        return good

    def record_episodes(self, stats: list) -> None:
        """Book finished episodes: those from the env's own starts in the window the stage rules
        read, those from demo frames in their own window and in their task's curriculum, replayed
        failed starts in theirs."""
        for episode in self._well_formed(stats):
            start = episode.get("start")
            if episode.get("replayed"):
                self.replay_episodes.append(episode)
            elif start is None:
                self.episodes.append(episode)
                self.episodes_seen += 1
                self.successes_seen += bool(episode.get("success"))
            elif self._curriculum_record(start, bool(episode.get("success"))):
                self.curriculum_episodes.append(episode)

    def _curriculum_record(self, start, success: bool) -> bool:
        """Feed a curriculum episode to its task's curriculum; False for a malformed or foreign start."""
        fields = [start.get(k) for k in ("task", "demo", "step")]
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in fields):
            self.rejected_episodes["start"] += 1
            return False
        task, demo, step = fields
        learner = self.task_learners.get(task)
        if learner is None or learner.curriculum is None:
            self.rejected_episodes["start for a task without a curriculum"] += 1
            return False
        learner.curriculum.record(demo, step, success)
        return True

    def episode_state(self) -> dict:
        """The episode counts and the rolling window the stage rules read, for a checkpoint: a
        resumed run then judges its success rates on the same episodes as before the kill."""
        return {"window": list(self.episodes), "episodes_seen": self.episodes_seen, "successes_seen": self.successes_seen,
                "curriculum_window": list(self.curriculum_episodes), "replay_window": list(self.replay_episodes)}

    def load_episode_state(self, state: dict) -> None:
        self.episodes = deque(state["window"], maxlen=self.episodes.maxlen)
        self.curriculum_episodes = deque(state.get("curriculum_window", []), maxlen=self.curriculum_episodes.maxlen)
        self.replay_episodes = deque(state.get("replay_window", []), maxlen=self.replay_episodes.maxlen)
        self.episodes_seen, self.successes_seen = state["episodes_seen"], state["successes_seen"]

    def step(self) -> dict[int, dict[str, float]]:
        """Update every task that has a full batch; returns each updated task's stats."""
        results = {}
        for task in self.queues:
            batch = self._take_batch(task)
            if batch is None:
                continue
            t0 = time.perf_counter()
            try:
                stats = self.task_learners[task].update(batch)
            except Exception as exc:  # noqa: BLE001  one bad batch must not end a day-long run
                self.dropped["update failed"] += len(batch)
                log.error("task %d: an update raised %s: %s; its batch (chunks from %s) is dropped", task,
                          type(exc).__name__, exc, sorted({c.worker_id for c in batch}))
                continue
            stats["time/update_s"] = time.perf_counter() - t0
            stats.update(self.summary())
            results[task] = stats
            # chunks queued meanwhile may now be too old for the new version
            self.queues[task] = [(c, s) for c, s in self.queues[task] if self._problem(c) is None]
        return results

    def _take_batch(self, task: int) -> list[TrajectoryChunk] | None:
        """The oldest queued chunks of `task` for one batch, a sender at most
        `max_sender_share` of it while chunks from others are queued too (one fast or hostile
        worker cannot fill every batch); None until a batch is complete."""
        queue, size = self.queues[task], self.config.batch_chunks
        if len(queue) < size:
            return None
        senders = {source for _, source in queue}
        cap = size if len(senders) == 1 else max(1, math.ceil(size * self.config.max_sender_share))
        taken, rest, counts = [], [], Counter()
        for chunk, source in queue:
            if len(taken) < size and counts[source] < cap:
                taken.append(chunk)
                counts[source] += 1
            else:
                rest.append((chunk, source))
        if len(taken) < size:
            return None
        self.queues[task] = rest
        return taken

    def summary(self) -> dict[str, float]:
        """Rolling episode metrics (last 100 episodes), lag and throughput."""
        episodes = list(self.episodes)
        lags = self.lags[-1000:]
        elapsed = time.monotonic() - (self.first_chunk_at or self.started)
        out = {"env_steps": float(self.env_steps), "episodes": float(self.episodes_seen),
               "successes": float(self.successes_seen),
               "lag/mean": float(np.mean(lags)) if lags else 0.0, "lag/max": float(max(lags)) if lags else 0.0,
               "dropped_chunks": float(sum(self.dropped.values())),
               "rejected_episodes": float(sum(self.rejected_episodes.values())), "time/elapsed_s": elapsed,
               "time/env_steps_per_s": self.env_steps / elapsed if elapsed > 0 else 0.0}
        for prefix, window in (("episode", episodes), ("curriculum", list(self.curriculum_episodes)),
                               ("replay", list(self.replay_episodes))):
            if window:
                out.update({f"{prefix}/return": float(np.mean([e["return"] for e in window])),
                            f"{prefix}/length": float(np.mean([e.get("length", 0) for e in window])),
                            f"{prefix}/success_rate": float(np.mean([bool(e.get("success")) for e in window]))})
        return out
