"""A task's demo segments as start states (the arm's joints and the cup's pose at every frame), in
the form a run config carries them to workers on other machines (base64 of float32 rows)."""

from __future__ import annotations

import base64
import binascii
from dataclasses import dataclass

import numpy as np

from ..tasks.initial_states import POSE_DIM, QPOS_DIM, InitialStatePool, single_start

ENCODING = "float32-le-base64"


@dataclass(frozen=True)
class DemoStarts:
    """One task's demo segments as start states: per demo, `qpos` [T_i, 8] and `cup_pose` [T_i, 7]
    (world frame, as an initial-state pool holds them), in frame order."""

    qpos: tuple[np.ndarray, ...]
    cup_pose: tuple[np.ndarray, ...]
    cups: tuple[str, ...] | None = None
    """each segment's shape, for a demo set recorded over several (an env rebuilds its scene on it)"""

    def __post_init__(self):
        if not self.qpos or len(self.qpos) != len(self.cup_pose):
            raise ValueError(f"demo starts: need as many qpos as cup_pose segments (at least one), got "
                             f"{len(self.qpos)} and {len(self.cup_pose)}")
        if self.cups is not None and (len(self.cups) != len(self.qpos) or not all(isinstance(c, str) for c in self.cups)):
            raise ValueError(f"demo starts: cups must name each of the {len(self.qpos)} segments' shape, got {self.cups!r}")
        for i, (q, c) in enumerate(zip(self.qpos, self.cup_pose)):
            InitialStatePool(q, c)  # shapes, finiteness, unit quaternions: the pool's own checks
            if q.shape[1] != QPOS_DIM or c.shape[1] != POSE_DIM:
                raise ValueError(f"demo starts: segment {i} has qpos {q.shape} and cup_pose {c.shape}")

    @property
    def lengths(self) -> list[int]:
        return [len(q) for q in self.qpos]

    def to_dict(self) -> dict:
        """JSON-able, for the run config that carries it to workers: each segment's array as
        base64 of little-endian float32 rows (`ENCODING`), a few hundred kB for 50 demos."""
        pack = lambda a: base64.b64encode(np.ascontiguousarray(a, dtype="<f4").tobytes()).decode()  # noqa: E731
        return {"encoding": ENCODING, "qpos": [pack(q) for q in self.qpos], "cup_pose": [pack(c) for c in self.cup_pose],
                **({"cups": list(self.cups)} if self.cups is not None else {})}

    @classmethod
    def from_dict(cls, data: dict) -> "DemoStarts":
        """The inverse of `to_dict`; anything else (another encoding, truncated rows, bad states)
        is a ValueError naming what is wrong."""
        if not isinstance(data, dict) or data.get("encoding") != ENCODING:
            raise ValueError(f"demo starts: expected a dict with encoding {ENCODING!r}")

        def unpack(text: str, width: int) -> np.ndarray:
            raw = base64.b64decode(text, validate=True)
            if len(raw) % (4 * width):
                raise ValueError(f"{len(raw)} bytes are not rows of {width} float32")
            return np.frombuffer(raw, dtype="<f4").reshape(-1, width).astype(np.float32)
        try:
            qpos = tuple(unpack(q, QPOS_DIM) for q in data["qpos"])
            cup = tuple(unpack(c, POSE_DIM) for c in data["cup_pose"])
            cups = None if data.get("cups") is None else tuple(data["cups"])
        except (KeyError, TypeError, ValueError, binascii.Error) as exc:
            raise ValueError(f"demo starts: malformed ({exc})") from None
        return cls(qpos, cup, cups)

    def start(self, demo: int, step: int) -> dict:
        """The `initial_states` reset option of frame `step` of segment `demo` (its shape named
        when the set has several)."""
        return single_start(self.qpos[demo][step].copy(), self.cup_pose[demo][step],
                            None if self.cups is None else self.cups[demo])
