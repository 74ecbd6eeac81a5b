"""MCAP demo recordings: one file per episode, JSON messages with Foxglove's well-known schemas.

Topics (docs/teleop-protocol.md lists the fields):

| topic | schema | rate |
|---|---|---|
| `/rcgrasp/step` | `rcgrasp.Step` (63-dim state, action, reward and every term, task index, operator target) | every step |
| `/rcgrasp/joint_states` | `rcgrasp.JointState` | every step |
| `/rcgrasp/tcp`, `/rcgrasp/cup`, `/rcgrasp/operator_target` | `foxglove.PoseInFrame` | every step |
| `/rcgrasp/pointcloud` | `foxglove.PointCloud` (world frame, the fixed depth camera) | every `pointcloud_every` steps |
| `/rcgrasp/cup_estimate` | `rcgrasp.CupEstimate` (the perceived cup pose, its confidence or why there is none) | one per capture, stamped with the capture's step |

Metadata `episode_start` (seed, env, reward weights, operator) is written first so that even a
truncated file says what it was; `episode_end` (success, length, status) closes a complete one. The
writer, not the caller, stamps messages (simulated time, step x control period), and every step
frame is validated against the schema declared once below. Chunks are small, so a client killed
mid-episode loses at most the last chunk; `read_episode` reads a truncated file up to its last
complete chunk and says so.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from ..tasks.pose_state import POSE_STATE_DIM

RECORDING_FORMAT = 2
"""written into every `episode_start` as `format`. 2: a step's state (the pose state, joint states,
TCP and cup poses) is the one its action was computed from. 1 (files without `format`): the state
after the action; `read_episode` pairs their actions with the state before (the previous step's),
dropping the first step, whose state was never recorded"""
MCAP_MAGIC = b"\x89MCAP0\r\n"
ACTION_DIM = 7
STEP_TOPIC = "/rcgrasp/step"
JOINT_STATE_TOPIC = "/rcgrasp/joint_states"
FRAME = "robot_base"

STEP_FIELDS = {
    "step": int, "task_index": int, "pose_state": POSE_STATE_DIM, "action": ACTION_DIM, "reward": float,
    "reward_terms": dict, "target_position": 3, "target_orientation": 4, "gripper_command": float,
    "success": bool, "fail": bool,
}

_POSE = {"type": "object", "properties": {
    "position": {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}},
    "orientation": {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}}}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
SCHEMAS = {
    "foxglove.PoseInFrame": {"type": "object", "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                                                               "pose": _POSE}},
    "foxglove.PointCloud": {"type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE, "point_stride": {"type": "integer"},
        "fields": {"type": "array"}, "data": {"type": "string", "contentEncoding": "base64"}}},
    "rcgrasp.CupEstimate": {"type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "ok": {"type": "boolean"},
        "pose": {"oneOf": [_POSE, {"type": "null"}]}, "fit": {"oneOf": [_POSE, {"type": "null"}]},
        **{k: {"type": ["number", "null"]} for k in ("confidence", "fitness", "coverage", "rmse", "yaw_margin")},
        "handle_points": {"type": "integer"}, "num_points": {"type": "integer"}, "reason": {"type": ["string", "null"]}}},
    "rcgrasp.JointState": {"type": "object", "properties": {
        "timestamp": _TIME, "name": {"type": "array"}, "position": {"type": "array"}, "velocity": {"type": "array"}}},
    "rcgrasp.Step": {"type": "object", "properties": {
        name: ({"type": "array"} if isinstance(kind, int) else {"type": {int: "integer", float: "number", bool: "boolean",
                                                                         dict: "object"}[kind]})
        for name, kind in STEP_FIELDS.items()}},
}
TOPICS = {
    STEP_TOPIC: "rcgrasp.Step",
    JOINT_STATE_TOPIC: "rcgrasp.JointState",
    "/rcgrasp/tcp": "foxglove.PoseInFrame",
    "/rcgrasp/cup": "foxglove.PoseInFrame",
    "/rcgrasp/operator_target": "foxglove.PoseInFrame",
    "/rcgrasp/pointcloud": "foxglove.PointCloud",
    "/rcgrasp/cup_estimate": "rcgrasp.CupEstimate",
}
POINTCLOUD_TOPIC = "/rcgrasp/pointcloud"
CUP_ESTIMATE_TOPIC = "/rcgrasp/cup_estimate"
ESTIMATE_FIELDS = ("ok", "confidence", "fitness", "coverage", "rmse", "yaw_margin", "handle_points", "num_points",
                   "reason")


class RecordingError(ValueError):
    """A file that is not a readable rcgrasp recording; the text says why."""


class TruncatedRecordingError(RecordingError):
    """The file ends mid-episode (the client stopped while recording)."""


def _stamp(t: float) -> dict:
    sec = int(t)
    return {"sec": sec, "nsec": int(round((t - sec) * 1e9))}


def _pose(position, orientation_wxyz) -> dict:
    w, x, y, z = (float(v) for v in orientation_wxyz)
    return {"position": dict(zip("xyz", (float(v) for v in position))), "orientation": {"x": x, "y": y, "z": z, "w": w}}


def validate_step(frame: dict) -> None:
    """Every field of the step schema present with the right type or length, numbers finite."""
    missing = sorted(set(STEP_FIELDS) - set(frame))
    if missing:
        raise RecordingError(f"step frame is missing {missing}")
    for name, kind in STEP_FIELDS.items():
        value = frame[name]
        if isinstance(kind, int) and not isinstance(kind, bool):
            array = np.asarray(value, dtype=np.float64)
            if array.shape != (kind,) or not np.isfinite(array).all():
                raise RecordingError(f"step field {name!r} must be {kind} finite numbers, got shape {array.shape}")
        elif kind is float and not (isinstance(value, (int, float)) and np.isfinite(value)):
            raise RecordingError(f"step field {name!r} must be a finite number, got {value!r}")


class EpisodeRecorder:
    """Writes one episode. Use `close(success=...)` to finish it or `discard()` to delete it."""

    def __init__(self, path: str | Path, control_period: float, metadata: dict, chunk_size: int = 64 * 1024,
                 live=None):
        """`live`: a `LiveView` that gets every message too (`rcgrasp teleop --foxglove`)."""
        self.path = Path(path)
        self.live = live
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.control_period = control_period
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="ms_rcgrasp")
        schema_ids = {name: self._writer.register_schema(name, "jsonschema", json.dumps(s).encode())
                      for name, s in SCHEMAS.items()}
        self._channels = {topic: self._writer.register_channel(topic, "json", schema_ids[schema])
                          for topic, schema in TOPICS.items()}
        metadata = {**metadata, "format": RECORDING_FORMAT}
        self._writer.add_metadata("episode_start", {k: json.dumps(v) for k, v in metadata.items()})
        self.steps = 0
        self._closed = False

    def _put(self, topic: str, step: int, message: dict) -> None:
        t, data = int(step * self.control_period * 1e9), json.dumps(message).encode()
        self._writer.add_message(self._channels[topic], log_time=t, data=data, publish_time=t, sequence=step)
        if self.live is not None:
            self.live.log(topic, data)

    def write_step(self, frame: dict, *, qpos, qvel, joint_names, tcp_pose, cup_pose) -> None:
        """`tcp_pose`/`cup_pose` are (position, quaternion wxyz) in the robot base frame."""
        validate_step(frame)
        step = int(frame["step"])
        stamp = _stamp(step * self.control_period)
        clean = {k: (np.asarray(v, dtype=float).tolist() if isinstance(STEP_FIELDS[k], int)
                     and not isinstance(STEP_FIELDS[k], bool) else v) for k, v in frame.items()}
        self._put(STEP_TOPIC, step, clean)
        self._put(JOINT_STATE_TOPIC, step, {"timestamp": stamp, "name": list(joint_names),
                                            "position": np.asarray(qpos, float).tolist(),
                                            "velocity": np.asarray(qvel, float).tolist()})
        for topic, pose in (("/rcgrasp/tcp", tcp_pose), ("/rcgrasp/cup", cup_pose),
                            ("/rcgrasp/operator_target", (frame["target_position"], frame["target_orientation"]))):
            self._put(topic, step, {"timestamp": stamp, "frame_id": FRAME, "pose": _pose(*pose)})
        self.steps += 1

    def write_pointcloud(self, step: int, points: np.ndarray, frame_id: str = "world") -> None:
        """[N, 3] points as a foxglove.PointCloud of float32 x, y, z."""
        data = np.ascontiguousarray(points[:, :3], dtype="<f4")
        fields = [{"name": n, "offset": 4 * i, "type": 7} for i, n in enumerate("xyz")]  # 7 = FLOAT32
        self._put(POINTCLOUD_TOPIC, step, {
            "timestamp": _stamp(step * self.control_period), "frame_id": frame_id,
            "pose": _pose((0, 0, 0), (1, 0, 0, 0)), "point_stride": 12, "fields": fields,
            "data": base64.b64encode(data.tobytes()).decode()})

    def write_estimate(self, step: int, perception: dict) -> None:
        """A cup pose estimate (the teleop state's `perception` field, base frame) made from the
        capture at `step`."""
        def pose(prefix: str):
            position, orientation = perception.get(f"{prefix}position"), perception.get(f"{prefix}orientation")
            return None if position is None else _pose(position, orientation)

        self._put(CUP_ESTIMATE_TOPIC, step, {"timestamp": _stamp(step * self.control_period), "frame_id": FRAME,
                                             "pose": pose(""), "fit": pose("fit_"),
                                             **{k: perception[k] for k in ESTIMATE_FIELDS}})

    def close(self, **episode_end) -> Path:
        if not self._closed:
            self._writer.add_metadata("episode_end", {k: json.dumps(v) for k, v in {**episode_end, "steps": self.steps}.items()})
            self._writer.finish()
            self._file.close()
            self._closed = True
        return self.path

    def discard(self) -> None:
        if not self._closed:
            self._file.close()
            self._closed = True
        self.path.unlink(missing_ok=True)


@dataclass
class Episode:
    path: Path
    start: dict
    end: dict | None
    steps: list[dict] = field(default_factory=list)
    truncated: bool = False
    pointclouds: dict[int, np.ndarray] = field(default_factory=dict)
    """step -> [N, 3] world points"""
    estimates: dict[int, dict] = field(default_factory=dict)
    """capture step -> the `rcgrasp.CupEstimate` message"""
    realigned: bool = False
    """a format-1 file whose steps were re-paired on reading (`RECORDING_FORMAT`)"""

    @property
    def success(self) -> bool:
        return bool(self.end and self.end.get("success"))

    def array(self, name: str) -> np.ndarray:
        return np.asarray([s[name] for s in self.steps])


def read_episode(path: str | Path, allow_truncated: bool = False) -> Episode:
    """Read one recording. A truncated file raises `TruncatedRecordingError` unless
    `allow_truncated`, in which case what its complete chunks hold comes back with `truncated=True`."""
    path = Path(path)
    with open(path, "rb") as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise RecordingError(f"{path}: not an MCAP file (bad magic bytes)")
        f.seek(0)
        start, end, steps, channels, pointclouds, estimates, qpos = None, None, [], {}, {}, {}, {}
        truncated = False
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message) and channels.get(record.channel_id) == STEP_TOPIC:
                    steps.append(json.loads(record.data))
                elif isinstance(record, Message) and channels.get(record.channel_id) == JOINT_STATE_TOPIC:
                    qpos[record.sequence] = json.loads(record.data)["position"]
                elif isinstance(record, Message) and channels.get(record.channel_id) == POINTCLOUD_TOPIC:
                    cloud = json.loads(record.data)
                    pointclouds[record.sequence] = np.frombuffer(base64.b64decode(cloud["data"]), "<f4").reshape(-1, 3)
                elif isinstance(record, Message) and channels.get(record.channel_id) == CUP_ESTIMATE_TOPIC:
                    estimates[record.sequence] = json.loads(record.data)
                elif isinstance(record, Metadata):
                    values = {k: json.loads(v) for k, v in record.metadata.items()}
                    if record.name == "episode_start":
                        start = values
                    elif record.name == "episode_end":
                        end = values
                elif isinstance(record, Schema):
                    continue
        except Exception as exc:  # noqa: BLE001  a cut-off or damaged file: MCAP, zstd, lz4, JSON or base64 errors
            truncated = True
            reason = f"{type(exc).__name__}: {exc}"
    if not isinstance(start, dict):
        raise RecordingError(f"{path}: an MCAP file but not an rcgrasp episode (no episode_start metadata)")
    if not all(isinstance(step, dict) and isinstance(step.get("step"), int) for step in steps) or (
            end is not None and not isinstance(end, dict)):
        raise RecordingError(f"{path}: malformed step or episode records (not the rcgrasp schema)")
    if truncated or end is None:
        if not allow_truncated:
            raise TruncatedRecordingError(
                f"{path}: truncated recording ({len(steps)} complete steps readable"
                f"{'; ' + reason if truncated else ', no episode_end record'}); the client stopped mid-episode")
        truncated = True
    for step in steps:  # the arm's joint positions of the same frame (its own topic in the file)
        if step["step"] in qpos:
            step["qpos"] = qpos[step["step"]]
    realigned = start.get("format", 1) == 1
    if realigned:
        steps = _pair_actions_with_prior_states(steps)
    return Episode(path=path, start=start, end=end, steps=steps, truncated=truncated, pointclouds=pointclouds,
                   estimates=estimates, realigned=realigned)


def _pair_actions_with_prior_states(steps: list[dict]) -> list[dict]:
    """Format 1 stored each action with the state it led to: learning from such pairs maps a
    state to the action taken one step before it (a cloned Task 2 policy reached its goal in 11 of
    50 episodes from them, 26 from the re-paired steps: docs/learning.md)."""
    return [{**step, "pose_state": before["pose_state"], **({"qpos": before["qpos"]} if "qpos" in before else {})}
            for before, step in zip(steps[:-1], steps[1:])]
