"""The teleop wire protocol: versioned JSON on Zenoh keys under `rcgrasp/teleop/<session>/`.

Documented for operator-device authors in docs/teleop-protocol.md; this module is its one
implementation. Decoding validates everything and raises `ProtocolError` naming the problem, so
the client can log one line and keep serving.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field

from .. import bounded_json

PROTOCOL_VERSION = 1
COMMANDS = ("none", "start", "discard", "reset")
MAX_MESSAGE_BYTES = 64 * 1024
MAX_DEPTH = 8
"""nesting depth a message may have (a state with its perception block has 4)"""


class ProtocolError(ValueError):
    """A message that does not follow the protocol; the text names the field and the problem."""


def target_key(session: str) -> str:
    return f"rcgrasp/teleop/{session}/target"


def state_key(session: str) -> str:
    return f"rcgrasp/teleop/{session}/state"


@dataclass(frozen=True)
class TargetMessage:
    """operator -> client. Pose of the TCP wanted, in the robot base frame (x forward, z up), m;
    orientation as a unit quaternion in (w, x, y, z) order. `gripper` 0 = open, 1 = closed.
    `ack_step` echoes the `step` of the last state the operator saw (lockstep mode waits for it)."""

    seq: int
    stamp: float
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    gripper: float
    command: str = "none"
    ack_step: int = -1
    operator: str = "unknown"
    v: int = PROTOCOL_VERSION


@dataclass(frozen=True)
class StateMessage:
    """client -> operator, once per control step."""

    step: int
    episode: int
    stamp: float
    joint_positions: list[float]
    tcp_position: list[float]
    tcp_orientation: list[float]
    cup_position: list[float]
    cup_orientation: list[float]
    grasp_point: list[float]
    grasp_direction: list[float]
    grasp_closing_axis: list[float]
    gripper_opening: float
    task_index: int
    facing: bool
    """the paper's red hand-direction line lies on the blue target-direction line (Task 1's condition)"""
    on_axis: bool
    collided_target: bool
    collided_env: bool
    status: str
    """'idle' (waiting for start), 'running', 'success', 'failed', 'timeout'"""
    v: int = PROTOCOL_VERSION
    perception: dict | None = None
    """the latest cup pose estimate from the depth camera (docs/teleop-protocol.md), None without one"""
    refusal: dict | None = None
    """the client's latest refused target: `reason`, `step`, `episode`, `stamp`, `distance` (m from
    the hand, for a target too far; else None) and `advice`; None until one is refused"""
    cup: str = "default"
    """the catalog name of the cup the episode grasps (`objects/catalog.py`): the page draws its mesh"""
    workspace: dict | None = None
    """the box targets are clamped onto (`low`, `high`: base-frame corners, m) and `max_jump`, the
    farthest a target may be from the hand before it is refused: what the page draws and clamps by"""
    recording: dict | None = None
    """the session's recording: `file` being written (None between episodes), `recorded` episodes
    saved and `successes` among them, the episode's `elapsed_s`, and `target_stamp`, the `stamp`
    of the last target the client acted on (the operator's round-trip latency)"""
    extra: dict = field(default_factory=dict)


def encode(message: TargetMessage | StateMessage) -> bytes:
    return json.dumps(asdict(message), allow_nan=False, separators=(",", ":")).encode()


def _parse(payload: bytes) -> dict:
    try:
        data = bounded_json.loads(payload, max_bytes=MAX_MESSAGE_BYTES, max_depth=MAX_DEPTH, what="message")
    except bounded_json.JSONInputError as exc:
        raise ProtocolError(str(exc)) from None
    if not isinstance(data, dict):
        raise ProtocolError(f"expected a JSON object, got {type(data).__name__}")
    version = data.get("v")
    if version != PROTOCOL_VERSION:
        raise ProtocolError(f"unsupported protocol version {version!r} (this client speaks {PROTOCOL_VERSION})")
    return data


def _number(data: dict, name: str, *, integer: bool = False) -> float:
    if name not in data:
        raise ProtocolError(f"missing field {name!r}")
    value = data[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int)):
        raise ProtocolError(f"field {name!r} must be {'an integer' if integer else 'a number'}, got {value!r}")
    if not math.isfinite(value):
        raise ProtocolError(f"field {name!r} must be finite, got {value!r}")
    return value


def _vector(data: dict, name: str, n: int) -> tuple[float, ...]:
    if name not in data:
        raise ProtocolError(f"missing field {name!r}")
    value = data[name]
    if not isinstance(value, list) or len(value) != n:
        raise ProtocolError(f"field {name!r} must be a list of {n} numbers, got {value!r}")
    return tuple(_number({name: x}, name) for x in value)


def decode_target(payload: bytes, quaternion_tolerance: float = 0.05) -> TargetMessage:
    """Parse and validate a target message; quaternions within `quaternion_tolerance` of unit norm
    are normalised, others rejected."""
    data = _parse(payload)
    q = _vector(data, "orientation", 4)
    norm = math.sqrt(sum(x * x for x in q))
    if abs(norm - 1.0) > quaternion_tolerance:
        raise ProtocolError(f"field 'orientation' must be a unit quaternion (w, x, y, z), norm is {norm:.4f}")
    gripper = _number(data, "gripper")
    if not 0.0 <= gripper <= 1.0:
        raise ProtocolError(f"field 'gripper' must lie in [0, 1], got {gripper}")
    command = data.get("command", "none")
    if command not in COMMANDS:
        raise ProtocolError(f"field 'command' must be one of {COMMANDS}, got {command!r}")
    operator = data.get("operator", "unknown")
    if not isinstance(operator, str):
        raise ProtocolError(f"field 'operator' must be a string, got {operator!r}")
    return TargetMessage(
        seq=int(_number(data, "seq", integer=True)),
        stamp=float(_number(data, "stamp")),
        position=_vector(data, "position", 3),
        orientation=tuple(x / norm for x in q),
        gripper=float(gripper),
        command=command,
        ack_step=int(_number(data, "ack_step", integer=True)) if "ack_step" in data else -1,
        operator=operator,
    )


def decode_state(payload: bytes) -> StateMessage:
    """Parse a state message (for operators written in Python, the scripted one included)."""
    data = _parse(payload)
    try:
        return StateMessage(**data)
    except TypeError as exc:
        raise ProtocolError(f"malformed state message: {exc}") from None
