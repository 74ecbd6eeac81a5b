"""Versioned binary messages between rollout workers and the learner (docs/protocol.md).

Every message is a safetensors buffer (8-byte little-endian header length, a JSON header, raw
little-endian arrays): language-neutral, no pickle, and parsed by a library that bounds-checks the
header against the data. Our fields live in the header's `__metadata__` string map: the format
version, the message kind, a SHA-256 of the array data and the kind's scalar fields as JSON.
`decode` checks size, parse, version, kind, checksum and the arrays each kind requires, and
raises `MessageError` naming the problem; nothing received is trusted before that.
"""

from __future__ import annotations

import hashlib
import json
import struct
from dataclasses import dataclass, field

import numpy as np
import safetensors.numpy
from safetensors import SafetensorError

from . import bounded_json

FORMAT_VERSION = 3
"""3: one typed kind per control command (2 had `control` with a command string and free args)"""
MAX_MESSAGE_BYTES = 256 * 1024 * 1024
MAX_HEADER_BYTES = 16 * 1024 * 1024
"""the JSON header (array names, shapes, offsets, our fields): a training config inlines pools and
demo frames there, a few MB at most"""


class MessageError(ValueError):
    """A message that fails validation; the text says which check and why."""


@dataclass
class WeightsMessage:
    """learner -> workers: one policy's parameters (and its observation normaliser)."""

    policy_version: int
    task: int
    arrays: dict[str, np.ndarray]
    kind = "weights"


@dataclass
class TrajectoryChunk:
    """worker -> learner: a fixed-length chunk of experience from one env.

    Arrays: `obs` [T, D], `actions` [T, A], `logprobs`, `values`, `rewards` [T], `episode_starts` [T]
    (True where the observation begins an episode), `next_task_rewards` [T] (U(i+1) booked at task
    i's last step on the chained env, else 0), `terminated` / `truncated` [T] (the step ended the
    policy's episode by success or failure / by the time limit), `success` [T] (a termination by
    success: GAIL's absorbing state differs for the two), `truncation_values` [T] (the value of the
    final observation where truncated, else 0), `h0`/`c0` [L, H] (the LSTM state at the chunk start),
    and `last_value` [1] for bootstrapping at the chunk end."""

    worker_id: str
    policy_version: int
    task: int
    arrays: dict[str, np.ndarray]
    episode_stats: list[dict] = field(default_factory=list)
    kind = "trajectory"


@dataclass
class Heartbeat:
    """worker -> learner, every few seconds: liveness, progress and where the worker's time goes."""

    worker_id: str
    env_steps: int
    versions: dict[str, int]
    timing: dict[str, float]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    kind = "heartbeat"


@dataclass
class Stop:
    """learner -> workers: the phase is over; `restart`: fetch the next phase's config and go on."""

    reason: str = ""
    restart: bool = False
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    kind = "stop"


@dataclass
class Pause:
    """learner -> workers: hold collecting for at most `seconds` (0: go on now). While the learner
    evaluates it reads no chunks, so what workers collect then is stale when it does, and takes
    the CPU the evaluation needs; the bound keeps a worker that missed the resume going."""

    seconds: float
    reason: str = ""
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    kind = "pause"


MAX_PAUSE_S = 600.0
"""the longest one `Pause` holds a worker"""


@dataclass
class SetRewardWeights:
    """learner -> workers: `task`'s env reward weights from the next step on (the orchestrator's
    adaptive schedules; names are the task's reward terms)."""

    task: int
    weights: dict[str, float]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    kind = "set_reward_weights"


@dataclass
class SetThresholds:
    """learner -> workers: `GraspThresholds` fields to new values (the precision schedules)."""

    thresholds: dict[str, float]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    kind = "set_thresholds"


@dataclass
class SetStartFrontiers:
    """learner -> workers: `task`'s reverse curriculum after an update, one demo frame index and one
    solved flag per demo segment."""

    task: int
    frontiers: list[int]
    solved: list[bool]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    kind = "set_start_frontiers"


@dataclass
class Stats:
    """learner -> anyone listening: one update's metrics (losses, rewards, lag, throughput)."""

    source: str
    values: dict
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    kind = "stats"


TRAJECTORY_STEP_FLOATS = ("obs", "actions", "logprobs", "values", "rewards", "next_task_rewards", "truncation_values")
TRAJECTORY_STEP_FLAGS = ("episode_starts", "terminated", "truncated", "success")
"""a chunk's per-step arrays (float32 and bool): the one list the collector, the checks and the batch use"""
TRAJECTORY_ARRAYS = {**{name: 1 for name in TRAJECTORY_STEP_FLOATS + TRAJECTORY_STEP_FLAGS}, "obs": 2, "actions": 2,
                     "h0": 2, "c0": 2, "last_value": 1}
"""every trajectory array and its number of dimensions; h0/c0 (the LSTM state at the chunk's start) and
last_value (the critic after its last step) are per chunk"""
SCALARS = {"weights": ("policy_version", "task"), "trajectory": ("worker_id", "policy_version", "task", "episode_stats"),
           "heartbeat": ("worker_id", "env_steps", "versions", "timing"), "stop": ("reason", "restart"),
           "pause": ("seconds", "reason"),
           "set_reward_weights": ("task", "weights"), "set_thresholds": ("thresholds",),
           "set_start_frontiers": ("task", "frontiers", "solved"), "stats": ("source", "values")}
REQUIRED = {kind: TRAJECTORY_ARRAYS if kind == "trajectory" else {} for kind in SCALARS}
KINDS = {"weights": WeightsMessage, "trajectory": TrajectoryChunk, "heartbeat": Heartbeat, "stop": Stop, "pause": Pause,
         "set_reward_weights": SetRewardWeights, "set_thresholds": SetThresholds, "set_start_frontiers": SetStartFrontiers,
         "stats": Stats}
CONTROL_KINDS = ("stop", "pause", "set_reward_weights", "set_thresholds", "set_start_frontiers")
"""what the learner publishes on the control key, one kind per command"""
Control = Stop | Pause | SetRewardWeights | SetThresholds | SetStartFrontiers
EnvOverride = SetRewardWeights | SetThresholds
"""the controls that change the workers' envs; the served run config carries them to late joiners"""
Message = WeightsMessage | TrajectoryChunk | Heartbeat | Control | Stats


def checksum(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over the arrays in name order: name, dtype, shape and little-endian bytes."""
    digest = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        digest.update(a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes())
    return digest.hexdigest()


def encode(message: Message) -> bytes:
    arrays = {k: np.ascontiguousarray(v) for k, v in message.arrays.items()}
    scalars = {name: getattr(message, name) for name in SCALARS[message.kind]}
    metadata = {"rcgrasp_format": str(FORMAT_VERSION), "kind": message.kind, "sha256": checksum(arrays),
                "fields": json.dumps(scalars, allow_nan=False)}
    return safetensors.numpy.save(arrays, metadata=metadata)


def _header(payload: bytes) -> dict:
    if len(payload) < 8:
        raise MessageError(f"truncated message: {len(payload)} bytes, no header")
    (length,) = struct.unpack("<Q", payload[:8])
    if 8 + length > len(payload):
        raise MessageError(f"truncated message: header says {length} bytes, {len(payload) - 8} present")
    try:
        header = bounded_json.loads(payload[8:8 + length], max_bytes=MAX_HEADER_BYTES, what="header")
    except bounded_json.JSONInputError as exc:
        raise MessageError(f"malformed header: {exc}") from None
    if not isinstance(header, dict) or not isinstance(header.get("__metadata__"), dict):
        raise MessageError("malformed header: no __metadata__ map")
    return header["__metadata__"]


def decode(payload: bytes, expect: str | tuple[str, ...] | None = None) -> Message:
    """Validate and decode; `expect` restricts the kind (one of `KINDS`, or several)."""
    if len(payload) > MAX_MESSAGE_BYTES:
        raise MessageError(f"oversized message: {len(payload)} bytes > {MAX_MESSAGE_BYTES}")
    meta = _header(payload)
    version = meta.get("rcgrasp_format")
    if version != str(FORMAT_VERSION):
        raise MessageError(f"unsupported message format version {version!r} (expected {FORMAT_VERSION})")
    kind = meta.get("kind")
    expected = (expect,) if isinstance(expect, str) else expect
    if kind not in KINDS or (expected is not None and kind not in expected):
        raise MessageError(f"unexpected message kind {kind!r}" + (f" (expected {expect!r})" if expect else ""))
    try:
        arrays = safetensors.numpy.load(bytes(payload))
    except (SafetensorError, ValueError) as exc:
        raise MessageError(f"truncated or malformed array data: {exc}") from None
    if checksum(arrays) != meta.get("sha256"):
        raise MessageError("checksum mismatch: the array data is not what the sender hashed")
    for name, ndim in REQUIRED[kind].items():
        if name not in arrays:
            raise MessageError(f"{kind} message lacks array {name!r}")
        if arrays[name].ndim != ndim or not np.all(np.isfinite(arrays[name].astype(np.float64))):
            raise MessageError(f"{kind} array {name!r} must be {ndim}-d and finite, got shape {arrays[name].shape}")
    try:
        scalars = bounded_json.loads(meta["fields"], max_bytes=MAX_HEADER_BYTES, what="fields")
        message = KINDS[kind](arrays=arrays, **{name: scalars[name] for name in SCALARS[kind]})
    except (KeyError, TypeError, bounded_json.JSONInputError) as exc:
        raise MessageError(f"{kind} message has malformed fields: {exc}") from None
    _check_fields(message)
    return message


def _check_fields(message: Message) -> None:
    """Types of the scalar fields the receivers index with, and the trajectory's consistent length."""
    if isinstance(message, (WeightsMessage, TrajectoryChunk)):
        if not isinstance(message.policy_version, int) or not isinstance(message.task, int):
            raise MessageError(f"{message.kind} message: policy_version and task must be integers")
    if isinstance(message, TrajectoryChunk):
        lengths = {name: message.arrays[name].shape[0] for name in TRAJECTORY_ARRAYS if name not in ("h0", "c0", "last_value")}
        if len(set(lengths.values())) != 1:
            raise MessageError(f"trajectory arrays disagree on the chunk length: {lengths}")
        if not isinstance(message.worker_id, str) or not isinstance(message.episode_stats, list):
            raise MessageError("trajectory message: worker_id must be a string and episode_stats a list")
    if isinstance(message, Heartbeat) and not (isinstance(message.versions, dict) and isinstance(message.timing, dict)):
        raise MessageError("heartbeat message: versions and timing must be maps")
    problem = _control_problem(message)
    if problem:
        raise MessageError(f"{message.kind} message: {problem}")


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _number_map(values) -> bool:
    return isinstance(values, dict) and all(isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool)
                                            for k, v in values.items())


def _control_problem(message: Message) -> str | None:
    """What is wrong with a control's fields, or None (the worker applies them as they are)."""
    if isinstance(message, Stop) and not (isinstance(message.reason, str) and isinstance(message.restart, bool)):
        return "reason must be a string and restart a boolean"
    if isinstance(message, Pause) and not (isinstance(message.reason, str) and isinstance(message.seconds, (int, float))
                                           and not isinstance(message.seconds, bool)
                                           and 0 <= message.seconds <= MAX_PAUSE_S):
        return f"seconds must be a number in [0, {MAX_PAUSE_S:.0f}] and reason a string"
    if isinstance(message, SetRewardWeights) and not (_is_int(message.task) and _number_map(message.weights)):
        return "task must be an integer and weights a map of term names to numbers"
    if isinstance(message, SetThresholds) and not _number_map(message.thresholds):
        return "thresholds must be a map of tolerance names to numbers"
    if isinstance(message, SetStartFrontiers):
        if not (_is_int(message.task) and isinstance(message.frontiers, list) and isinstance(message.solved, list)):
            return "task must be an integer, frontiers and solved lists"
        if not (all(map(_is_int, message.frontiers)) and all(isinstance(b, bool) for b in message.solved)
                and len(message.frontiers) == len(message.solved)):
            return "frontiers must be integers and solved booleans, one each per demo segment"
    return None
