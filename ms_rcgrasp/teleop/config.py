"""The teleop client's settings (`rcgrasp teleop`'s flags map onto them)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..perception.config import PerceptionConfig
from ..transport import DEFAULT_ENDPOINT, ZenohConfig
from .safety import TargetLimits


@dataclass
class TeleopConfig:
    session: str = "default"
    out: Path = Path("demos")
    seed: int = 0
    """episode k is reset with seed + k"""
    cup: str = "default"
    """the env's `cup=`: a set draws each episode's shape from its seed; the file's metadata names it"""
    lockstep: bool = False
    operator_timeout: float = 10.0
    """lockstep: seconds to wait for the operator's answer before giving up on the episode"""
    first_answer_timeout: float = 120.0
    """lockstep: seconds to wait for the first answer of an operator never heard from: a freshly
    spawned one imports ManiSkill first, which took over 10 s on a loaded 2-core machine"""
    max_episodes: int | None = None
    """stop after this many finished episodes (None: serve until interrupted)"""
    zenoh: ZenohConfig = field(default_factory=lambda: ZenohConfig(listen=[DEFAULT_ENDPOINT]))
    limits: TargetLimits = TargetLimits()
    operator_id: str = "unknown"
    pointcloud_every: int = 20
    """record the depth camera's point cloud every this many steps (0: never)"""
    pointcloud_voxel: float = 0.01
    """voxel size of the recorded clouds' downsampling, m"""
    perception: PerceptionConfig | None = field(default_factory=PerceptionConfig)
    """estimate the cup's pose from every capture and publish and record it (None: off)"""
    state_cloud_voxel: float = 0.015
    """voxel size of the cloud sent with each new estimate on the state topic, m"""
    state_cloud_max_points: int = 2000
    """at most this many points in that cloud (keeps a state message far below its 64 KiB cap)"""
    foxglove_port: int | None = None
    """serve the recording's topics live to Foxglove on 127.0.0.1:PORT (None: off; 0: any free port)"""
    native_threads: int = 1
    """torch, BLAS and OpenMP threads in the client process: its arrays are tiny, and extra threads
    only spin against the Zenoh threads for the cores (measured on 2 cores: p99 latency 74 ms with
    the defaults, 28 ms with one torch thread, 18 ms with one thread everywhere)"""
