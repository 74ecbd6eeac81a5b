"""Demonstration sets: summarise them and cut them into per-task training arrays.

A set is a folder of `episode_*.mcap` recordings (`episodes.py`; the teleop client writes them,
`teleop/record.py` records a set with the scripted operator). Every frame carries the task whose
reward its action served (the operator saw that task's state), so a set splits into the paper's
"reward-consistent" segments: frames labelled task k train task k's policy.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..objects.catalog import resolve_cups
from ..objects.cup import grasp_in_cup_frame, load_cup_spec
from ..tasks.pose_state import TARGET_FRAMES, with_grasp_target
from .episodes import Episode, RecordingError, read_episode
from .starts import DemoStarts

log = logging.getLogger("rcgrasp.demos")
TASK_NAMES = {0: "face grasp direction", 1: "approach grasp point", 2: "close hand"}


@dataclass
class TaskSegments:
    """All frames of one task across a set: `obs` [N, 63], `actions` [N, 7], and `episode_starts`
    [N] (True where a segment begins: the LSTM's hidden state resets there)."""

    task_index: int
    obs: np.ndarray
    actions: np.ndarray
    episode_starts: np.ndarray
    lengths: list[int]
    """frames per episode"""

    def sped_up(self, factor: int) -> "TaskSegments":
        """Each segment at `factor` times the operator's pace: every `factor`-th frame, its action
        the sum of the actions of the frames it stands for, clipped to [-1, 1]. The actions are
        joint velocities (`pd_joint_vel`), so the sum moves the arm as far in one step as those
        frames did in `factor`; a clone of the result starts that much faster."""
        if factor == 1:
            return self
        if factor < 1:
            raise ValueError(f"a demo speed-up must be a whole factor >= 1, got {factor}")
        frame = np.arange(len(self.obs))
        segment_start = np.maximum.accumulate(np.where(self.episode_starts, frame, 0))
        keep = np.flatnonzero((frame - segment_start) % factor == 0)  # every segment's first frame among them
        actions = np.clip(np.add.reduceat(self.actions, keep, axis=0), -1.0, 1.0)  # blocks end where the next begins
        episode = np.repeat(np.arange(len(self.lengths)), self.lengths)
        lengths = np.bincount(episode[keep], minlength=len(self.lengths)).tolist()
        return TaskSegments(self.task_index, self.obs[keep], actions.astype(np.float32), self.episode_starts[keep], lengths)

    def first(self, n: int) -> "TaskSegments":
        """The frames of the first `n` episodes (all of them if there are fewer)."""
        if n >= len(self.lengths):
            return self
        end = int(np.sum(self.lengths[:n]))
        return TaskSegments(self.task_index, self.obs[:end], self.actions[:end], self.episode_starts[:end],
                            self.lengths[:n])


class DemoSet:
    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        files = sorted(self.folder.glob("episode_*.mcap"))
        if not files:
            raise FileNotFoundError(f"{self.folder}: no episode_*.mcap recordings")
        self.episodes: list[Episode] = []
        self.skipped: dict[str, str] = {}
        for path in files:
            try:
                self.episodes.append(read_episode(path))
            except RecordingError as exc:  # truncated (TruncatedRecordingError) or foreign
                self.skipped[path.name] = str(exc)
                log.warning("skipping %s", exc)

    def require_grasp(self, grasp: dict[str, list[float]] | None = None, atol: float = 1e-6, cup: str = "default") -> None:
        """Raise unless every episode was recorded for the grasp it will train: `grasp` for all of
        them if given, else each episode's own cup's (its recorded `cup` name, one of the training
        env's `cup` set; recordings without a name were made on the default cup). The pose state
        holds the cup's pose, not the grasp frame, so demos of another grasp would train without
        complaint toward the wrong hand pose."""
        if grasp is not None:
            wrong = [e.path.name for e in self.episodes if not _same_grasp(e.start.get("grasp"), grasp, atol)]
        else:
            specs = {spec.name: spec for spec in map(load_cup_spec, resolve_cups(cup))}
            foreign = [e.path.name for e in self.episodes if e.start.get("cup", "default") not in specs]
            if foreign:
                raise ValueError(f"{self.folder}: {len(foreign)} of {len(self.episodes)} episodes were recorded on a cup "
                                 f"outside cup={cup!r} (e.g. {foreign[0]}, on {self._cup_of(foreign[0])!r}); record the set "
                                 f"with `rcgrasp demos record --cup {cup}` or train on its cups")
            wrong = [e.path.name for e in self.episodes
                     if not _same_grasp(e.start.get("grasp"), specs[e.start.get("cup", "default")].grasp_record(), atol)]
        if wrong:
            raise ValueError(f"{self.folder}: {len(wrong)} of {len(self.episodes)} episodes were recorded for another "
                             f"grasp than the cup's current one, or before recordings stored it (e.g. {wrong[0]}); "
                             f"record the set again with `rcgrasp demos record`")

    def _cup_of(self, name: str) -> str:
        return next(str(e.start.get("cup", "default")) for e in self.episodes if e.path.name == name)

    def successful(self) -> list[Episode]:
        return [e for e in self.episodes if e.success]

    def segments(self, task_index: int, successful_only: bool = True, target_frame: str = "cup") -> TaskSegments:
        """Frames labelled `task_index`, one segment per run of them; states with `target_frame` in
        their target slot (recordings hold the cup frame; "grasp": `in_target_frame`)."""
        obs, actions, starts, lengths = [], [], [], []
        for episode in (self.successful() if successful_only else self.episodes):
            labels = episode.array("task_index")
            rows = np.flatnonzero(labels == task_index)
            if len(rows) == 0:
                continue
            obs.append(in_target_frame(episode.array("pose_state")[rows], episode, target_frame))
            actions.append(episode.array("action")[rows])
            start = np.zeros(len(rows), dtype=bool)
            start[0] = True
            start[1:] = np.diff(rows) > 1  # a label that returns after another task starts a new segment
            starts.append(start)
            lengths.append(len(rows))
        if not obs:
            raise ValueError(f"{self.folder}: no frames labelled task {task_index + 1}")
        return TaskSegments(task_index, np.concatenate(obs).astype(np.float32), np.concatenate(actions).astype(np.float32),
                            np.concatenate(starts), lengths)

    def task_steps(self, task_index: int) -> list[tuple[Episode, list[dict]]]:
        """The recorded step frames labelled `task_index`, one list per successful episode (all
        fields: pose state, joint positions, the operator's target, the action), with the episode."""
        out = []
        for episode in self.successful():
            rows = np.flatnonzero(episode.array("task_index") == task_index)
            if len(rows):
                out.append((episode, [episode.steps[i] for i in rows]))
        return out

    def start_states(self, task_index: int) -> DemoStarts:
        """The arm configuration and the cup's world pose at every frame labelled `task_index`, one
        segment per successful episode: the reverse curriculum's start states. The cup's pose is
        the pose state's target frame (robot base frame) moved to the world by the base's pose."""
        from ..tasks.base_env import Workspace
        from ..tasks.pose_state import frame_slice

        base = np.asarray(Workspace().robot_base, dtype=np.float32)
        qpos, cup, shapes = [], [], []
        for episode in self.successful():
            rows = np.flatnonzero(episode.array("task_index") == task_index)
            if len(rows) == 0:
                continue
            shapes.append(str(episode.start.get("cup", "default")))
            steps = [episode.steps[i] for i in rows]
            if any("qpos" not in step for step in steps):
                raise ValueError(f"{episode.path}: frames without joint positions; record the set again")
            target = np.asarray([step["pose_state"] for step in steps], dtype=np.float32)[:, frame_slice("target")]
            qpos.append(np.asarray([step["qpos"] for step in steps], dtype=np.float32))
            cup.append(np.concatenate([target[:, :3] + base, target[:, 3:]], axis=1))
        if not qpos:
            raise ValueError(f"{self.folder}: no successful episode has frames labelled task {task_index + 1}")
        return DemoStarts(tuple(qpos), tuple(cup), tuple(shapes) if len(set(shapes)) > 1 else None)

    def whole_episodes(self, target_frame: str = "cup") -> TaskSegments:
        """Every frame of the successful episodes, one segment per episode (task_index -1): the
        undivided motion of the paper's gail-only baseline."""
        episodes = self.successful()
        if not episodes:
            raise ValueError(f"{self.folder}: no successful episodes")
        obs = np.concatenate([in_target_frame(e.array("pose_state"), e, target_frame) for e in episodes]).astype(np.float32)
        actions = np.concatenate([e.array("action") for e in episodes]).astype(np.float32)
        starts = np.concatenate([np.arange(len(e.steps)) == 0 for e in episodes])
        return TaskSegments(-1, obs, actions, starts, [len(e.steps) for e in episodes])

    def summary(self) -> dict:
        per_task = {}
        for k, name in TASK_NAMES.items():
            lengths = [int((e.array("task_index") == k).sum()) for e in self.successful()]
            per_task[f"task{k + 1}"] = dict(name=name, mean_steps=float(np.mean(lengths)) if lengths else 0.0)
        return dict(
            folder=str(self.folder),
            episodes=len(self.episodes),
            successful=len(self.successful()),
            failed=len(self.episodes) - len(self.successful()),
            skipped=self.skipped,
            mean_episode_steps=float(np.mean([e.end["length"] for e in self.successful()])) if self.successful() else 0.0,
            per_task=per_task,
            operators=sorted({str(e.start.get("operator")) for e in self.episodes}),
            realigned=sum(e.realigned for e in self.episodes),
        )


def in_target_frame(states: np.ndarray, episode: Episode, target_frame: str) -> np.ndarray:
    """Recorded pose states [N, 63] (the cup frame in the target slot) with `target_frame` there:
    "grasp" composes the cup pose with the grasp recorded in the episode's metadata, the same
    routine the envs' `target_frame="grasp"` uses, so demos and rollouts agree."""
    if target_frame not in TARGET_FRAMES:
        raise ValueError(f"target_frame must be one of {TARGET_FRAMES}, got {target_frame!r}")
    if target_frame == "cup":
        return states
    if not isinstance(episode.start.get("grasp"), dict):
        raise ValueError(f"{episode.path}: no grasp in its metadata, so its states cannot hold the grasp frame; "
                         f"record the set again with `rcgrasp demos record`")
    state = torch.as_tensor(np.asarray(states, dtype=np.float32))
    return with_grasp_target(state, *grasp_in_cup_frame(episode.start["grasp"])).numpy()


def _same_grasp(recorded: dict | None, grasp: dict[str, list[float]], atol: float) -> bool:
    if not isinstance(recorded, dict) or set(recorded) != set(grasp):
        return False
    try:
        return all(np.allclose(np.asarray(recorded[k], float), grasp[k], atol=atol) for k in grasp)
    except (TypeError, ValueError):  # malformed metadata: not this grasp
        return False


def set_aside_unreadable(folder: str | Path) -> int:
    """Move the recordings in `folder` that cannot be read (one cut off by a kill mid-episode) into
    `folder/unreadable/`, kept for inspection and out of the numbering; returns how many readable
    recordings remain. A resumed recording then continues after the last complete episode."""
    folder = Path(folder)
    if not any(folder.glob("episode_*.mcap")):
        return 0
    demos = DemoSet(folder)  # reads every file; the unreadable ones land in `skipped`
    if demos.skipped:
        (folder / "unreadable").mkdir(exist_ok=True)
    for name in demos.skipped:
        (folder / name).rename(folder / "unreadable" / name)
    return len(demos.episodes)


def format_summary(summary: dict) -> str:
    lines = [f"{summary['folder']}: {summary['episodes']} episodes, {summary['successful']} successful, "
             f"{summary['failed']} failed, {len(summary['skipped'])} unreadable",
             f"mean steps per successful episode: {summary['mean_episode_steps']:.1f}"]
    for key, task in summary["per_task"].items():
        lines.append(f"  {key} ({task['name']}): {task['mean_steps']:.1f} steps on average")
    for name, reason in summary["skipped"].items():
        lines.append(f"  skipped {name}: {reason}")
    if summary["realigned"]:
        lines.append(f"  {summary['realigned']} episodes in recording format 1: each action re-paired with the state "
                     "before it, first steps dropped")
    return "\n".join(lines)
