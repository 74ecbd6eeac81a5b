"""Target and state messages: exact round trips, and every kind of bad input named."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ms_rcgrasp.teleop.protocol import (
    PROTOCOL_VERSION,
    ProtocolError,
    StateMessage,
    TargetMessage,
    decode_state,
    decode_target,
    encode,
)
from ms_rcgrasp.logs import RateLimitedLog
from ms_rcgrasp.teleop.safety import TargetFilter, TargetLimits

GOOD = dict(v=PROTOCOL_VERSION, seq=3, stamp=1.5, position=[0.4, 0.0, 0.2], orientation=[1.0, 0.0, 0.0, 0.0],
            gripper=0.5, command="none", ack_step=7, operator="test")


def _payload(**changes) -> bytes:
    data = {**GOOD, **changes}
    return json.dumps({k: v for k, v in data.items() if v is not ...}).encode()


def test_target_round_trip():
    message = TargetMessage(seq=1, stamp=2.0, position=(0.1, 0.2, 0.3), orientation=(0.0, 1.0, 0.0, 0.0),
                            gripper=1.0, command="start", ack_step=4, operator="vr")
    assert decode_target(encode(message)) == message


def test_state_round_trip():
    state = StateMessage(step=1, episode=0, stamp=0.0, joint_positions=[0.0] * 8, tcp_position=[0, 0, 0],
                         tcp_orientation=[1, 0, 0, 0], cup_position=[0, 0, 0], cup_orientation=[1, 0, 0, 0],
                         grasp_point=[0, 0, 0], grasp_direction=[1, 0, 0], grasp_closing_axis=[0, 1, 0],
                         gripper_opening=0.08, task_index=1, facing=True, on_axis=False, collided_target=False,
                         collided_env=False, status="running")
    assert decode_state(encode(state)) == state


@pytest.mark.parametrize("payload,match", [
    (b"{not json", "not valid JSON"),
    (b"[1, 2]", "JSON object"),
    (_payload(v=2), "unsupported protocol version"),
    (_payload(position=...), "missing field 'position'"),
    (_payload(seq="3"), "'seq' must be an integer"),
    (_payload(position=[0.1, 0.2]), "list of 3 numbers"),
    (_payload(gripper=True), "'gripper' must be a number"),
    (_payload(gripper=1.5), r"'gripper' must lie in \[0, 1\]"),
    (_payload(command="jump"), "'command' must be one of"),
    (_payload(orientation=[2.0, 0.0, 0.0, 0.0]), "unit quaternion"),
    (b'{"v": 1, "seq": 1, "stamp": 0, "position": [NaN, 0, 0], "orientation": [1, 0, 0, 0], "gripper": 0}', "NaN"),
    (b'{"v": 1, "seq": 1, "stamp": Infinity, "position": [0, 0, 0], "orientation": [1, 0, 0, 0], "gripper": 0}',
     "Infinity"),
    (b"x" * 70000, "exceeds"),
])
def test_bad_targets_are_rejected_with_the_reason(payload, match):
    with pytest.raises(ProtocolError, match=match):
        decode_target(payload)


def test_nearly_unit_quaternions_are_normalised():
    target = decode_target(_payload(orientation=[1.02, 0.0, 0.0, 0.0]))
    assert np.linalg.norm(target.orientation) == pytest.approx(1.0)


def test_filter_clamps_to_the_workspace_and_rejects_jumps_from_the_hand():
    log = RateLimitedLog(__import__("logging").getLogger("test"))
    f = TargetFilter(TargetLimits(), log)
    hand = np.array([0.6, 0.0, 0.2])
    far = decode_target(_payload(position=[5.0, 0.0, 0.2]))
    np.testing.assert_allclose(f.apply(far, hand), [0.75, 0.0, 0.2])
    assert log.counts["outside_workspace"] == 1
    with pytest.raises(ProtocolError, match="from the hand"):
        f.apply(decode_target(_payload(position=[0.2, 0.0, 0.2])), hand)
    np.testing.assert_allclose(f.apply(decode_target(_payload(position=[0.5, 0.0, 0.2])), hand), [0.5, 0.0, 0.2])
