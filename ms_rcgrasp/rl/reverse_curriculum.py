"""Reverse curriculum from demo states (RFCL, Tao et al. ICLR 2024; Salimans & Chen 2018).

A task's episodes start at states along its demo segments, first near each segment's end (a few
steps from the task's success), and each demo's start moves back toward the segment's beginning
as the policy succeeds from there. The precision a task ends with is learned from starts where
success is a few actions away, instead of from the rare episodes of the whole motion that get
close. It is the paper's own idea (a task starts where the previous one ended) pushed inside a
task: the demos' reward-consistent labels say which frames belong to which task.

Three pieces, split by where they run:
- `DemoStarts`: the arm configuration and cup pose at every frame of a task's demo segments
  (inlined in the run config, so workers on other machines need no demo files);
- `ReverseCurriculum` (learner): each demo's *frontier* and its move, from the outcomes of the
  episodes that started there; checkpointed with the task learner;
- `StartSampler` (workers): a reset's start, from the frontiers the learner broadcasts.

Rules (RFCL's): a demo's frontier starts at its last frame; a reset picks a demo whose frontier has
not reached the segment's start ("unsolved"), and a frame at or behind the frontier with weight
`decay`^(offset); once `window` episodes started exactly at the frontier succeed in at least
`threshold` of them, the frontier moves back `step_back` frames (at frame 0, the demo is solved).
A share `ordinary_share` of resets uses the env's own start distribution throughout, and all of
them once every demo is solved. Curriculum episodes end after `time_limit_base` +
`time_limit_ratio` x (the demo's frames left) steps, a truncation.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..demos.starts import DemoStarts

if TYPE_CHECKING:
    from .config import ReverseCurriculumConfig, TrainConfig

class ReverseCurriculum:
    """Each demo's frontier (the frame its starts concentrate at) and the rule that moves it."""

    def __init__(self, lengths: list[int], config: ReverseCurriculumConfig):
        self.config = config
        self.lengths = list(lengths)
        self.frontiers = [n - 1 for n in self.lengths]
        self.solved = [False] * len(self.lengths)
        self._outcomes = [deque(maxlen=config.window) for _ in self.lengths]
        self.moves = 0
        """frontier moves so far: the learner broadcasts the frontiers when this changes"""

    def record(self, demo: int, step: int, success: bool) -> bool:
        """One finished episode that started at frame `step` of demo `demo`; True if a frontier moved.
        Only starts exactly at the frontier count: those behind it say nothing about it."""
        if not 0 <= demo < len(self.lengths) or self.solved[demo] or step != self.frontiers[demo]:
            return False
        outcomes = self._outcomes[demo]
        outcomes.append(bool(success))
        if len(outcomes) < self.config.window or np.mean(outcomes) < self.config.threshold:
            return False
        outcomes.clear()
        if self.frontiers[demo] == 0:
            self.solved[demo] = True
        else:
            self.frontiers[demo] = max(0, self.frontiers[demo] - self.config.step_back)
        self.moves += 1
        return True

    @property
    def done(self) -> bool:
        return all(self.solved)

    def progress(self) -> float:
        """Mean share of each demo's segment its starts have reached back (1: all solved)."""
        return float(np.mean([1.0 if s else 1 - f / max(n - 1, 1)
                              for f, n, s in zip(self.frontiers, self.lengths, self.solved)]))

    def stats(self) -> dict[str, float]:
        return {"curriculum/progress": self.progress(), "curriculum/solved": float(np.mean(self.solved)),
                "curriculum/moves": float(self.moves)}

    def state_dict(self) -> dict:
        return {"lengths": self.lengths, "frontiers": self.frontiers, "solved": self.solved, "moves": self.moves,
                "outcomes": [list(o) for o in self._outcomes]}

    def load_state_dict(self, state: dict) -> None:
        if list(state["lengths"]) != self.lengths:
            raise ValueError(f"curriculum state is for demo segments of lengths {state['lengths']}, "
                             f"this run's are {self.lengths}")
        self.frontiers, self.solved = list(state["frontiers"]), list(state["solved"])
        self.moves = int(state["moves"])
        for outcomes, saved in zip(self._outcomes, state["outcomes"]):
            outcomes.clear()
            outcomes.extend(saved)


@dataclass(frozen=True)
class Start:
    """A curriculum reset: the task, the demo frame it starts from, the env's reset options, its
    step limit."""

    task: int
    demo: int
    step: int
    options: dict
    step_limit: int

    def meta(self) -> dict:
        """What the episode's stats carry back to the learner's curriculum."""
        return {"task": self.task, "demo": self.demo, "step": self.step}


class StartSampler:
    """A worker's side: picks each reset's start from the learner's latest frontiers."""

    def __init__(self, task: int, starts: DemoStarts, config: ReverseCurriculumConfig, seed: int):
        self.task, self.starts, self.config = task, starts, config
        self.frontiers = [n - 1 for n in starts.lengths]
        self.solved = [False] * len(starts.lengths)
        self.rng = np.random.default_rng(seed)

    def update(self, frontiers: list[int], solved: list[bool]) -> None:
        """The learner's frontiers; a list that does not fit these demos is an error."""
        lengths = self.starts.lengths
        if len(frontiers) != len(lengths) or len(solved) != len(lengths):
            raise ValueError(f"frontiers for {len(frontiers)} demos, this worker has {len(lengths)}")
        if any(not isinstance(f, int) or not 0 <= f < n for f, n in zip(frontiers, lengths)):
            raise ValueError(f"frontiers {frontiers} outside the demos' frames {lengths}")
        self.frontiers, self.solved = list(frontiers), [bool(s) for s in solved]

    def sample(self) -> Start | None:
        """The next reset's start, or None for one from the env's own distribution."""
        open_demos = [i for i, s in enumerate(self.solved) if not s]
        if not open_demos or self.rng.random() < self.config.ordinary_share:
            return None
        demo = int(self.rng.choice(open_demos))
        length, frontier = self.starts.lengths[demo], self.frontiers[demo]
        offsets = np.arange(length - frontier)
        weights = self.config.decay ** offsets
        step = frontier + int(self.rng.choice(offsets, p=weights / weights.sum()))
        states = self.starts.start(demo, step)
        states["qpos"][0, :6] += self.rng.normal(0.0, self.config.qpos_noise, 6)
        limit = self.config.time_limit_base + int(np.ceil(self.config.time_limit_ratio * (length - step)))
        options = {"initial_states": states}
        return Start(self.task, demo, step, options, limit)


def sampler_for(config: "TrainConfig", tasks: tuple[int, ...], seed: int) -> StartSampler | None:
    """The start sampler of a one-task env whose task has a curriculum in `config` (else None):
    workers and the synchronous trainer build theirs alike."""
    if len(tasks) != 1 or tasks[0] not in config.curriculum.tasks or config.single_policy:
        return None
    task = tasks[0]
    if str(task) not in config.demo_starts:
        raise ValueError(f"run config: task {task} has a curriculum but no demo frames (demo_starts)")
    return StartSampler(task, DemoStarts.from_dict(config.demo_starts[str(task)]), config.curriculum, seed)
