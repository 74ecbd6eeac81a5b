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

FORMAT_VERSION = 2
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
class Control:
    """learner (or orchestrator) -> workers: `command` is 'stop', 'set_reward_weights' (args: task,
    weights), 'set_thresholds' (args: thresholds) or 'set_start_frontiers' (args: task, frontiers,
    solved), see docs/protocol.md."""

    command: str
    args: dict = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    kind = "control"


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
REQUIRED = {"weights": {}, "trajectory": TRAJECTORY_ARRAYS, "heartbeat": {}, "control": {}, "stats": {}}
SCALARS = {"weights": ("policy_version", "task"), "trajectory": ("worker_id", "policy_version", "task", "episode_stats"),
           "heartbeat": ("worker_id", "env_steps", "versions", "timing"), "control": ("command", "args"),
           "stats": ("source", "values")}
KINDS = {"weights": WeightsMessage, "trajectory": TrajectoryChunk, "heartbeat": Heartbeat, "control": Control,
         "stats": Stats}
CONTROL_COMMANDS = ("stop", "set_reward_weights", "set_thresholds", "set_start_frontiers")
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


def decode(payload: bytes, expect: str | None = None) -> Message:
    """Validate and decode; `expect` restricts the kind (one of `KINDS`)."""
    if len(payload) > MAX_MESSAGE_BYTES:
        raise MessageError(f"oversized message: {len(payload)} bytes > {MAX_MESSAGE_BYTES}")
    meta = _header(payload)
    version = meta.get("rcgrasp_format")
    if version != str(FORMAT_VERSION):
        raise MessageError(f"unsupported message format version {version!r} (expected {FORMAT_VERSION})")
    kind = meta.get("kind")
    if kind not in KINDS or (expect is not None and kind != expect):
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
    if isinstance(message, Control) and (message.command not in CONTROL_COMMANDS or not isinstance(message.args, dict)):
        raise MessageError(f"control message: unknown command {message.command!r} (known: {CONTROL_COMMANDS})")
