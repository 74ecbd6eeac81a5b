"""Where Tasks 2 and 3 start: saved end states of the previous tasks, or a scripted stand-in.

The paper starts Task 2 from states its learned Task 1 policy reached, and Task 3 from Task 1+2's.
The orchestrator produces such a pool by rolling those policies out and saving the final arm
configuration together with the cup pose (the two only make sense together). Before any policy
exists, `scripted_start` provides the same kind of state: it solves IK for the previous task's
goal pose with noise, so every task trains standalone.

Pool file format (`.npz`, written by `InitialStatePool.save`): `qpos` float [N, 8] (6 arm joints
then the two finger joints), `cup_pose` float [N, 7] (position xyz, quaternion wxyz, world frame)
and, for pools rolled out over a set of cups, `cups` str [N] (the shape each state was reached on:
an env starts an episode only from its drawn shape's states).
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..agents.rcgrasp_arm import ARM_VELOCITY_LIMITS, FINGER_RANGE
from ..ik import ArmKinematics
from ..objects.cup import nearest_equivalent_grasp

QPOS_DIM, POSE_DIM = 8, 7


def single_start(qpos: np.ndarray, cup_pose: np.ndarray, cup: str | None = None) -> dict:
    """The `initial_states` reset option of one state; `cup` names the shape it was reached on
    (over a set the env then rebuilds its scene on it, `RCGraspBaseEnv.reset`)."""
    return {"qpos": qpos[None], "cup_pose": cup_pose[None], **({"cups": [cup]} if cup is not None else {})}


@dataclass(frozen=True)
class InitialStatePool:
    qpos: np.ndarray
    cup_pose: np.ndarray
    cups: tuple[str, ...] | None = None
    """the cup (`CupSpec.name`) each state was reached on; None: the env's one cup"""

    def __post_init__(self):
        qpos, cup = np.asarray(self.qpos, dtype=np.float32), np.asarray(self.cup_pose, dtype=np.float32)
        if qpos.ndim != 2 or qpos.shape[1] != QPOS_DIM:
            raise ValueError(f"initial state pool: qpos must be [N, {QPOS_DIM}], got {qpos.shape}")
        if cup.shape != (qpos.shape[0], POSE_DIM):
            raise ValueError(f"initial state pool: cup_pose must be [{qpos.shape[0]}, {POSE_DIM}], got {cup.shape}")
        if len(qpos) == 0:
            raise ValueError("initial state pool is empty")
        if not (np.isfinite(qpos).all() and np.isfinite(cup).all()):
            raise ValueError("initial state pool contains NaN or inf")
        norms = np.linalg.norm(cup[:, 3:], axis=1)
        if np.any(np.abs(norms - 1) > 1e-3):
            raise ValueError(f"initial state pool: cup quaternions must be unit, worst norm {norms[np.argmax(np.abs(norms - 1))]:.4f}")
        if self.cups is not None:
            cups = tuple(self.cups) if isinstance(self.cups, (tuple, list)) else ()
            if len(cups) != len(qpos) or not all(isinstance(c, str) and c for c in cups):
                raise ValueError(f"initial state pool: cups must name the cup of each of the {len(qpos)} states")
            object.__setattr__(self, "cups", cups)
        object.__setattr__(self, "qpos", qpos)
        object.__setattr__(self, "cup_pose", cup)

    def __len__(self) -> int:
        return len(self.qpos)

    def for_cup(self, name: str) -> "InitialStatePool | None":
        """The states reached on cup `name` (all of them when the pool names no cups); None if none."""
        if self.cups is None:
            return self
        rows = [i for i, cup in enumerate(self.cups) if cup == name]
        if not rows:
            return None
        return InitialStatePool(self.qpos[rows], self.cup_pose[rows], tuple(self.cups[i] for i in rows))

    def to_dict(self) -> dict:
        """Plain lists, the form a config inlines for remote workers (`coerce` reads it back)."""
        return {"qpos": self.qpos.tolist(), "cup_pose": self.cup_pose.tolist(),
                **({"cups": list(self.cups)} if self.cups is not None else {})}

    @classmethod
    def load(cls, path: str | Path) -> "InitialStatePool":
        """Read a pool file; anything else (truncated, another format, a pickle) is a ValueError."""
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, EOFError, ValueError, NotImplementedError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path}: not an initial state pool ({type(exc).__name__}: {exc})") from None
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError(f"{path}: not an initial state pool (a single array, not an .npz archive)")
        with data:
            try:
                cups = tuple(str(c) for c in data["cups"]) if "cups" in data.files else None
                return cls(qpos=data["qpos"], cup_pose=data["cup_pose"], cups=cups)
            except KeyError as exc:
                raise ValueError(f"{path}: not an initial state pool (missing array {exc})") from None
            # a member cut short or corrupt, or flagged encrypted (zipfile: RuntimeError, a password is required)
            except (OSError, EOFError, NotImplementedError, RuntimeError, zipfile.BadZipFile) as exc:
                raise ValueError(f"{path}: not an initial state pool ({type(exc).__name__}: {exc})") from None

    @classmethod
    def coerce(cls, value) -> "InitialStatePool":
        """Accept a pool, a path to a pool file, or a mapping with `qpos` and `cup_pose`."""
        if isinstance(value, cls):
            return value
        if isinstance(value, (str, Path)):
            return cls.load(value)
        if isinstance(value, dict):
            return cls(qpos=np.asarray(value["qpos"]), cup_pose=np.asarray(value["cup_pose"]), cups=value.get("cups"))
        raise TypeError(f"initial states must be an InitialStatePool, a .npz path or a dict, got {type(value).__name__}")

    def save(self, path: str | Path) -> None:
        """Write atomically so an interrupted save never leaves a half-written pool behind."""
        path = Path(path)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, qpos=self.qpos, cup_pose=self.cup_pose, **({"cups": np.asarray(self.cups)} if self.cups else {}))
        tmp.replace(path)


@dataclass(frozen=True)
class ScriptedStartNoise:
    """Noise of the scripted stand-in for a learned previous-task policy's end states."""

    pregrasp_along: tuple[float, float] = (0.06, 0.14)
    """Task 2 starts this far in front of the grasp point on the axis, m"""
    position: float = 0.006
    """std of the TCP position noise, m"""
    rotation: float = float(np.deg2rad(4))
    """std of the TCP rotation noise (each axis of a rotation vector), rad"""
    grasp_position: float = 0.002
    """Task 3: std of the TCP position noise around the grasp point, m"""


def _rotation_noise(rng: np.random.Generator, std: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rng.normal(0.0, std, 3)).as_matrix()


def scripted_goal(task: int, grasp: np.ndarray, hand: np.ndarray, rng: np.random.Generator,
                  noise: ScriptedStartNoise) -> np.ndarray:
    """A noisy TCP pose where the task *before* `task` ends, in the frame of `grasp` (4x4)."""
    grasp = nearest_equivalent_grasp(grasp, hand)
    goal = grasp.copy()
    if task == 2:
        along = rng.uniform(*noise.pregrasp_along)
        goal[:3, 3] = grasp[:3, 3] - grasp[:3, 2] * along + rng.normal(0, noise.position, 3)
        goal[:3, :3] = _rotation_noise(rng, noise.rotation) @ grasp[:3, :3]
    elif task == 3:
        goal[:3, 3] = grasp[:3, 3] + rng.normal(0, noise.grasp_position, 3)
        goal[:3, :3] = _rotation_noise(rng, noise.rotation / 2) @ grasp[:3, :3]
    else:
        raise ValueError(f"scripted starts exist for tasks 2 and 3, not {task}")
    return goal


def scripted_start(kinematics: ArmKinematics, task: int, rest_qpos: np.ndarray, grasp_in_base: np.ndarray,
                   rng: np.random.Generator, noise: ScriptedStartNoise = ScriptedStartNoise(),
                   attempts: int = 4) -> np.ndarray:
    """Arm configuration (8) whose TCP is at a noisy end pose of the previous task, hand open.

    Tries a few noise draws; if none converges (an unreachable draw), returns the closest result,
    which still lies near the previous task's goal.
    """
    best, best_err = None, np.inf
    hand = kinematics.tcp_pose(rest_qpos)
    for _ in range(attempts):
        goal = scripted_goal(task, grasp_in_base, hand, rng, noise)
        q, ok = kinematics.solve(rest_qpos, goal, ARM_VELOCITY_LIMITS, iterations=300)
        err = np.linalg.norm(kinematics.tcp_pose(q)[:3, 3] - goal[:3, 3])
        if err < best_err:
            best, best_err = q, err
        if ok:
            break
    best = best.copy()
    best[6:] = FINGER_RANGE[1]
    return best
