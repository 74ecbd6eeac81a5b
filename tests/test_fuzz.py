"""Property-based fuzzing of everything that reads bytes from outside: the wire decoders, the
teleop target parser, the MCAP episode reader, the initial-state pool loader, the demo frames a
run config carries and the checkpoint loader. Random bytes and mutations of valid inputs; the
only allowed outcomes are a valid result or the documented error type. A fixed seed and a bounded
number of examples here; `benchmarks/faults.py` runs longer."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ms_rcgrasp.messages import MessageError, TrajectoryChunk, WeightsMessage, decode, encode
from ms_rcgrasp.demos.starts import DemoStarts
from ms_rcgrasp.tasks.initial_states import InitialStatePool
from ms_rcgrasp.teleop.protocol import ProtocolError, TargetMessage, decode_target
from ms_rcgrasp.teleop.protocol import encode as encode_teleop
from ms_rcgrasp.demos.episodes import RecordingError, read_episode
from orchestrator import checkpoints

FUZZ = settings(max_examples=150, derandomize=True, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def _valid_messages() -> list[bytes]:
    arrays = {"w": np.ones((3, 2), np.float32), "b": np.zeros(2, np.float32)}
    t = 4
    chunk = {name: np.zeros(t, np.float32) for name in ("logprobs", "values", "rewards", "next_task_rewards",
                                                          "truncation_values")}
    chunk.update({name: np.zeros(t, bool) for name in ("episode_starts", "terminated", "truncated", "success")},
                 obs=np.zeros((t, 5), np.float32), actions=np.zeros((t, 2), np.float32), h0=np.zeros((1, 3), np.float32),
                 c0=np.zeros((1, 3), np.float32), last_value=np.zeros(1, np.float32))
    return [encode(WeightsMessage(3, 1, arrays)),
            encode(TrajectoryChunk("w-1", 2, 1, chunk, episode_stats=[{"return": 1.0, "length": 3}]))]


VALID = _valid_messages()


def _mutate(data: bytes, positions: list[int], values: list[int], cut: int | None) -> bytes:
    out = bytearray(data)
    for p, v in zip(positions, values):
        out[p % len(out)] = v
    return bytes(out[:cut]) if cut is not None else bytes(out)


mutation = st.tuples(st.lists(st.integers(0, 10**6), max_size=8), st.lists(st.integers(0, 255), max_size=8),
                     st.one_of(st.none(), st.integers(0, 4000)))


@FUZZ
@given(st.binary(max_size=4096))
def test_random_bytes_never_decode_into_anything_but_an_error(payload):
    with pytest.raises(MessageError):
        decode(payload)


@FUZZ
@given(st.sampled_from(VALID), mutation)
def test_mutated_messages_decode_or_fail_with_a_message_error(message, change):
    try:
        decode(_mutate(message, *change))
    except MessageError:
        pass


json_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
                           lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
                           max_leaves=20)
TARGET = json.loads(encode_teleop(TargetMessage(1, 0.0, (0.3, 0.0, 0.2), (1.0, 0.0, 0.0, 0.0), 0.5)))


@FUZZ
@given(st.dictionaries(st.sampled_from(sorted(TARGET) + ["extra"]), json_values, max_size=10), st.booleans())
def test_target_messages_parse_or_fail_with_a_protocol_error(fields, keep_valid_rest):
    data = {**TARGET, **fields} if keep_valid_rest else fields
    try:
        payload = json.dumps(data).encode()
    except ValueError:  # a NaN dict key or similar that JSON cannot carry
        return
    try:
        message = decode_target(payload)
    except ProtocolError:
        return
    assert all(np.isfinite(message.position)) and 0 <= message.gripper <= 1


def _hostile_json() -> st.SearchStrategy[str]:
    """What a 10 KB message can do to a JSON parser: nesting thousands deep (a RecursionError once
    took down the bridge's handler), numbers beyond floats and int64, NaN literals, inside a
    valid target or alone."""
    nested = st.builds(lambda n, o: ("[" if o else '{"a":') * n + "1" + ("]" if o else "}") * n,
                       st.integers(1, 5000), st.booleans())
    number = st.sampled_from(["1e999", "-1e400", "1" * 5000, "-" + "9" * 30, "NaN", "Infinity", "-Infinity"])
    inside = st.builds(lambda field, value: json.dumps(TARGET).replace(f'"{field}": ', f'"{field}": {value}, "x": ', 1),
                       st.sampled_from(["gripper", "position", "seq", "stamp"]), nested | number)
    return nested | number | inside


@FUZZ
@given(_hostile_json())
def test_hostile_json_is_a_protocol_error_not_a_crash(text):
    with pytest.raises(ProtocolError):
        decode_target(text.encode())


@FUZZ
@given(_hostile_json())
def test_hostile_json_in_a_wire_messages_fields_is_a_message_error(text):
    payload = bytearray(VALID[1])
    length = int.from_bytes(payload[:8], "little")
    header = json.loads(payload[8:8 + length])
    header["__metadata__"]["fields"] = text
    raw = json.dumps(header).encode()
    with pytest.raises(MessageError):
        decode(len(raw).to_bytes(8, "little") + raw + bytes(payload[8 + length:]))


@FUZZ
@given(st.binary(max_size=2048))
def test_random_bytes_are_not_a_target(payload):
    with pytest.raises(ProtocolError):
        decode_target(payload)


@pytest.fixture(scope="module")
def recording(recorded_demos) -> bytes:
    return sorted(recorded_demos[0].glob("episode_*.mcap"))[0].read_bytes()


@FUZZ
@given(data=st.data())
def test_mutated_recordings_read_or_fail_with_a_recording_error(recording, data):
    change = data.draw(st.tuples(st.lists(st.integers(0, len(recording) - 1), max_size=6),
                                 st.lists(st.integers(0, 255), max_size=6),
                                 st.one_of(st.none(), st.integers(0, len(recording)))))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "episode_0000.mcap"
        path.write_bytes(_mutate(recording, *change))
        try:
            read_episode(path)
        except RecordingError:
            pass


def _pool_bytes() -> bytes:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "pool.npz"
        InitialStatePool(np.zeros((3, 8)), np.tile([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (3, 1))).save(path)
        return path.read_bytes()


POOL = _pool_bytes()


@FUZZ
@given(st.one_of(st.binary(max_size=2048), st.tuples(st.just(POOL), mutation).map(lambda t: _mutate(t[0], *t[1]))))
def test_pool_files_load_or_fail_with_a_value_error(payload):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "pool.npz"
        path.write_bytes(payload)
        try:
            InitialStatePool.load(path)
        except ValueError:
            pass


STARTS = DemoStarts((np.zeros((4, 8), np.float32),), (np.tile(np.float32([0, 0, 0, 1, 0, 0, 0]), (4, 1)),)).to_dict()


@FUZZ
@given(st.one_of(json_values, st.fixed_dictionaries({"encoding": st.just("float32-le-base64"), "qpos": json_values,
                                                     "cup_pose": json_values}),
                 st.tuples(st.sampled_from(["qpos", "cup_pose"]), st.text(max_size=64)).map(
                     lambda kv: {**STARTS, kv[0]: [kv[1]]})))
def test_demo_frames_from_a_run_config_load_or_fail_with_a_value_error(data):
    try:
        DemoStarts.from_dict(data)
    except ValueError:
        pass


@FUZZ
@given(st.binary(max_size=4096))
def test_random_checkpoints_are_refused_with_a_value_error(payload):
    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / checkpoints.CHECKPOINT).write_bytes(payload)
        with pytest.raises(ValueError):
            checkpoints.load(Path(folder))


def test_a_valid_checkpoint_is_not_refused(tmp_path):
    checkpoints.save(tmp_path, {"state": {}, "machines": {}, "task_learners": {1: {"w": torch.zeros(2)}}})
    assert checkpoints.load(tmp_path)["task_learners"][1]["w"].shape == (2,)
