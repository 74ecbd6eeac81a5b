"""Worker/learner messages: exact round trips, every bad message rejected with its reason, and
a weights message of the real size arriving intact over Zenoh on loopback."""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest
import zenoh

from ms_rcgrasp.messages import (CONTROL_KINDS, Heartbeat, MessageError, Pause, SetRewardWeights, SetStartFrontiers,
    SetThresholds, Stats, Stop, TrajectoryChunk, WeightsMessage, decode, encode)
from ms_rcgrasp.transport import ZenohConfig, open_session


def _chunk(T: int = 16) -> TrajectoryChunk:
    rng = np.random.default_rng(0)
    arrays = dict(obs=rng.normal(size=(T, 63)).astype(np.float32), actions=rng.normal(size=(T, 7)).astype(np.float32),
                  logprobs=rng.normal(size=T).astype(np.float32), values=rng.normal(size=T).astype(np.float32),
                  rewards=rng.normal(size=T).astype(np.float32), episode_starts=rng.random(T) < 0.1,
                  h0=np.zeros((3, 256), np.float32), c0=np.zeros((3, 256), np.float32),
                  last_value=np.zeros(1, np.float32), terminated=rng.random(T) < 0.05, truncated=np.zeros(T, bool),
                  success=np.zeros(T, bool), truncation_values=np.zeros(T, np.float32),
                  next_task_rewards=np.zeros(T, np.float32))
    return TrajectoryChunk(worker_id="w1", policy_version=7, task=2, arrays=arrays,
                           episode_stats=[{"return": 1.5, "length": 80, "success": True}])


def _weights(n_params: int = 1000) -> WeightsMessage:
    rng = np.random.default_rng(1)
    return WeightsMessage(policy_version=3, task=1, arrays={"lstm.weight": rng.normal(size=n_params).astype(np.float32),
                                                            "head.bias": np.arange(7, dtype=np.float32)})


def test_round_trips_are_exact():
    for message in (_chunk(), _weights()):
        back = decode(encode(message))
        assert type(back) is type(message)
        for name, value in message.arrays.items():
            np.testing.assert_array_equal(back.arrays[name], value)
            assert back.arrays[name].dtype == value.dtype
    back = decode(encode(_chunk()))
    assert (back.worker_id, back.policy_version, back.task) == ("w1", 7, 2) and back.episode_stats[0]["length"] == 80


def _tamper_version(payload: bytes) -> bytes:
    return payload.replace(b'"rcgrasp_format":"3"', b'"rcgrasp_format":"9"')


def test_bad_messages_are_rejected_with_the_reason():
    good = encode(_chunk())
    (length,) = struct.unpack("<Q", good[:8])
    flipped = bytearray(good)
    flipped[-5] ^= 0xFF
    cases = [
        (good[:4], "truncated message"),
        (good[: 8 + length - 3], "truncated message"),
        (good[:-10], "truncated or malformed array data"),
        (_tamper_version(good), "unsupported message format version"),
        (bytes(flipped), "checksum mismatch"),
        (b"\x02\x00\x00\x00\x00\x00\x00\x00{}", "no __metadata__"),
    ]
    for payload, reason in cases:
        with pytest.raises(MessageError, match=reason):
            decode(payload)
    with pytest.raises(MessageError, match="expected 'weights'"):
        decode(good, expect="weights")
    incomplete = _chunk()
    del incomplete.arrays["h0"]
    with pytest.raises(MessageError, match="lacks array 'h0'"):
        decode(encode(incomplete))
    bad = _chunk()
    bad.arrays["rewards"][0] = np.nan
    with pytest.raises(MessageError, match="finite"):
        decode(encode(bad))


def test_inconsistent_chunks_and_malformed_controls_are_rejected():
    short = _chunk()
    short.arrays["terminated"] = short.arrays["terminated"][:-1]
    with pytest.raises(MessageError, match="chunk length"):
        decode(encode(short))
    for bad, problem in ((Stop(reason=3), "reason must be a string"),
                         (Pause(-1.0), "seconds must be a number in"), (Pause(601), "seconds must be a number in"),
                         (Pause(True), "seconds must be a number in"), (Pause(5, reason=None), "reason a string"),
                         (SetRewardWeights("2", {"step": -0.1}), "task must be an integer"),
                         (SetRewardWeights(2, {"step": "low"}), "task must be an integer and weights a map"),
                         (SetThresholds({"grasp_distance": True}), "thresholds must be a map of tolerance names"),
                         (SetStartFrontiers(1, [4, 5], [False]), "one each per demo segment"),
                         (SetStartFrontiers(1, [4.5], [False]), "frontiers must be integers and solved")):
        with pytest.raises(MessageError, match=f"{bad.kind} message: .*{problem}"):
            decode(encode(bad), expect=CONTROL_KINDS)
    wrong = _weights()
    wrong.policy_version = "3"
    with pytest.raises(MessageError, match="integers"):
        decode(encode(wrong))


def test_small_messages_round_trip():
    for message in (Heartbeat("w2", 640, {"1": 3}, {"encode_publish_s": 0.01}), Stop("done", restart=True),
                    Pause(30.0, "progress evaluation"), Pause(0, "progress evaluation"),
                    SetRewardWeights(2, {"collision_target": -2.0}), SetThresholds({"grasp_distance": 0.006}),
                    SetStartFrontiers(1, [4, 0], [False, True]), Stats("learner", {"update": 4, "policy_loss": -0.01})):
        back = decode(encode(message), expect=message.kind)
        assert back == message
    with pytest.raises(MessageError, match="expected one of|expected"):
        decode(encode(Stop()), expect=("set_thresholds",))


def test_oversized_messages_are_rejected(monkeypatch):
    import ms_rcgrasp.messages as m

    monkeypatch.setattr(m, "MAX_MESSAGE_BYTES", 1000)
    with pytest.raises(MessageError, match="oversized"):
        decode(encode(_weights(10_000)))


def test_a_weights_message_of_the_real_size_arrives_intact_over_zenoh():
    # the paper's policy (LSTM 3 x 256 on 63 inputs, heads) has about 1.4M parameters: ~5.6 MB
    message = _weights(1_400_000)
    payload = encode(message)
    assert len(payload) > 5_000_000
    endpoint = "tcp/127.0.0.1:17811"
    learner = open_session(ZenohConfig(listen=[endpoint]))
    worker = open_session(ZenohConfig(connect=[endpoint]))
    try:
        sub = worker.declare_subscriber("rcgrasp/test/weights")
        time.sleep(0.5)
        pub = learner.declare_publisher("rcgrasp/test/weights", congestion_control=zenoh.CongestionControl.BLOCK,
                                        reliability=zenoh.Reliability.RELIABLE)
        for _ in range(3):
            pub.put(payload)
        received = [sub.recv().payload.to_bytes() for _ in range(3)]
    finally:
        worker.close()
        learner.close()
    for data in received:
        back = decode(data, expect="weights")
        np.testing.assert_array_equal(back.arrays["lstm.weight"], message.arrays["lstm.weight"])
