"""`rcgrasp teleop --foxglove`: a Foxglove client (the foxglove.sdk.v1 WebSocket subprotocol)
watching a session live gets the recording's channels, and messages on them while it records."""

from __future__ import annotations

import asyncio
import json
import struct
import threading

import aiohttp
import pytest

from ms_rcgrasp.teleop.client import TeleopClient
from ms_rcgrasp.teleop.config import TeleopConfig
from ms_rcgrasp.teleop.live_view import LiveView
from ms_rcgrasp.teleop.operator import OperatorConfig, run_operator
from ms_rcgrasp.demos.episodes import TOPICS
from ms_rcgrasp.transport import ZenohConfig

from ..net import free_endpoint

MESSAGE_DATA = 0x01  # the server's binary opcode for a message on a subscribed channel


async def _watch(port: int, topic: str, wanted: int, timeout: float = 120.0) -> tuple[list[dict], list[dict]]:
    """Connect as Foxglove does, subscribe to `topic`, return the advertised channels and `wanted` messages."""
    async with aiohttp.ClientSession() as http, http.ws_connect(f"ws://127.0.0.1:{port}",
                                                                protocols=["foxglove.sdk.v1"]) as ws:
        assert ws.protocol == "foxglove.sdk.v1"
        channels, messages = [], []
        async with asyncio.timeout(timeout):
            async for frame in ws:
                if frame.type == aiohttp.WSMsgType.TEXT:
                    op = json.loads(frame.data)
                    if op["op"] == "advertise":
                        channels += op["channels"]
                        for channel in op["channels"]:
                            if channel["topic"] == topic:
                                await ws.send_json({"op": "subscribe",
                                                    "subscriptions": [{"id": 1, "channelId": channel["id"]}]})
                elif frame.type == aiohttp.WSMsgType.BINARY and frame.data[0] == MESSAGE_DATA:
                    subscription, _ = struct.unpack_from("<IQ", frame.data, 1)
                    assert subscription == 1
                    messages.append(json.loads(frame.data[13:]))
                    if len(messages) >= wanted:
                        return channels, messages
    raise AssertionError("the live view closed the connection")


def test_the_live_view_binds_to_loopback_only():
    with pytest.raises(ValueError, match="loopback only"):
        LiveView(port=0, host="0.0.0.0")


@pytest.mark.slow
def test_a_recorded_session_streams_live_to_foxglove(tmp_path):
    endpoint = free_endpoint()
    client = TeleopClient(TeleopConfig(session="live", out=tmp_path, lockstep=True, max_episodes=1,
                                       zenoh=ZenohConfig(listen=[endpoint]), foxglove_port=0, perception=None))
    port = client.live.port
    stop = threading.Event()
    threads = [threading.Thread(target=client.run, daemon=True),
               threading.Thread(target=run_operator, args=(OperatorConfig(session="live", zenoh=ZenohConfig(
                   connect=[endpoint])), stop), daemon=True)]
    for thread in threads:
        thread.start()
    try:
        channels, messages = asyncio.run(_watch(port, "/rcgrasp/tcp", wanted=5))
    finally:
        threads[0].join(timeout=180)  # the episode runs to its end while we watch
        stop.set()
        threads[1].join(timeout=30)
    advertised = {c["topic"]: c for c in channels}
    assert set(advertised) == set(TOPICS)
    assert advertised["/rcgrasp/tcp"]["schemaName"] == "foxglove.PoseInFrame"
    assert advertised["/rcgrasp/tcp"]["schemaEncoding"] == "jsonschema"
    assert all(m["frame_id"] == "robot_base" and set(m["pose"]["position"]) == set("xyz") for m in messages)
    assert len(list(tmp_path.glob("episode_*.mcap"))) == 1  # and the recording was written as usual
