"""The operator page's bridge on real Zenoh sessions: the token, one page per session, every page
message checked with the protocol's rules before it reaches the robot, and states to the page."""

from __future__ import annotations

import asyncio
import json
import time

import shutil

import numpy as np
import pytest
from aiohttp import WSMsgType
from aiohttp.test_utils import TestClient, TestServer

from ms_rcgrasp.kinematics import UrdfChain
from ms_rcgrasp.paths import ARM_URDF, CUP_DIR
from ms_rcgrasp.teleop.protocol import StateMessage, decode_target, encode, state_key, target_key
from ms_rcgrasp.teleop.web_bridge import BUSY_CLOSE_CODE, WebBridge, WebOperatorConfig
from ms_rcgrasp.transport import ZenohConfig, open_session

from ..net import free_endpoint

TARGET = {"v": 1, "seq": 1, "stamp": 0.0, "position": [0.4, 0.0, 0.3], "orientation": [1, 0, 0, 0], "gripper": 0.2,
          "command": "start", "ack_step": 0, "operator": "web-desktop"}
MALFORMED = {
    "invalid JSON": "{not json",
    "NaN": json.dumps(TARGET).replace("0.2", "NaN"),
    "wrong version": json.dumps({**TARGET, "v": 2}),
    "gripper outside [0, 1]": json.dumps({**TARGET, "gripper": 3.0}),
    "missing position": json.dumps({k: v for k, v in TARGET.items() if k != "position"}),
    "not a unit quaternion": json.dumps({**TARGET, "orientation": [2, 0, 0, 0]}),
    "nested 5000 deep": "[" * 5000 + "]" * 5000,
    "a number beyond floats": json.dumps(TARGET).replace("0.2", "1e999"),
}


def _state(q) -> StateMessage:
    return StateMessage(step=3, episode=0, stamp=0.0, joint_positions=[*q, 0.01, 0.01], tcp_position=[0.4, 0, 0.3],
                        tcp_orientation=[1, 0, 0, 0], cup_position=[0.5, 0, 0], cup_orientation=[1, 0, 0, 0],
                        grasp_point=[0.5, 0.05, 0.05], grasp_direction=[1, 0, 0], grasp_closing_axis=[0, 0, 1],
                        gripper_opening=0.08, task_index=1, facing=True, on_axis=False, collided_target=False,
                        collided_env=False, status="running")


class Robot:
    """The teleop client's side of the session: what reaches its `target` key, and a state publisher."""

    def __init__(self):
        self.endpoint = free_endpoint()
        self.session = open_session(ZenohConfig(listen=[self.endpoint]))
        self.targets: list[bytes] = []
        self.sub = self.session.declare_subscriber(target_key("t"), lambda s: self.targets.append(s.payload.to_bytes()))
        self.states = self.session.declare_publisher(state_key("t"))

    def close(self):
        self.sub.undeclare()
        self.states.undeclare()
        self.session.close()


@pytest.fixture
def robot():
    r = Robot()
    yield r
    r.close()


def _run(robot: Robot, scenario, **config) -> None:
    async def main():
        bridge = WebBridge(WebOperatorConfig(session="t", zenoh=ZenohConfig(connect=[robot.endpoint]), token="tok",
                                             **config))
        client = TestClient(TestServer(bridge.app()))
        await client.start_server()
        try:
            await scenario(bridge, client)
        finally:
            await client.close()
            bridge.close()

    asyncio.run(main())


async def _wait(condition, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        await asyncio.sleep(0.05)


async def _first_state(robot: Robot, ws, payload: bytes) -> dict:
    """Publish until the page hears it: right after the sessions open, Zenoh may not have routed
    the bridge's subscriber to the robot's publisher yet, and a state put before that is lost."""
    for _ in range(50):
        robot.states.put(payload)
        try:
            return await ws.receive_json(timeout=0.1)
        except asyncio.TimeoutError:
            continue
    raise AssertionError("no state reached the page")


def test_the_websocket_needs_the_printed_token(robot):
    async def scenario(bridge, client):
        for query in ("", "?token=wrong", "?token=tok2"):
            response = await client.get(f"/ws{query}")
            assert response.status == 403 and "token" in await response.text()
        assert bridge.counts["bad token"] == 3
        page = await client.get("/")  # the page itself is public; it takes the token from its URL
        assert page.status == 200 and "importmap" in await page.text()

    _run(robot, scenario)


def test_valid_targets_reach_the_robot_and_malformed_ones_never_do(robot):
    async def scenario(bridge, client):
        ws = await client.ws_connect("/ws?token=tok")
        assert (await ws.receive_json())["type"] == "hello"
        await ws.send_str(json.dumps(TARGET))
        await _wait(lambda: len(robot.targets) == 1)
        reasons = []
        for text in MALFORMED.values():
            await ws.send_str(text)
            reasons.append((await ws.receive_json(timeout=5))["reason"])
        await ws.send_bytes(b"\x00\x01")
        reasons.append((await ws.receive_json(timeout=5))["reason"])
        await asyncio.sleep(0.5)  # anything wrongly published would have arrived by now
        assert len(robot.targets) == 1 and bridge.counts["rejected"] == len(MALFORMED) + 1
        assert any("BINARY" in r for r in reasons) and any("NaN" in r for r in reasons)
        assert any("nests 5000 levels" in r for r in reasons) and any("not finite" in r for r in reasons)
        received = decode_target(robot.targets[0])
        assert received.position == (0.4, 0.0, 0.3) and received.command == "start" and received.gripper == 0.2
        await ws.send_str(json.dumps({**TARGET, "operator": "x" * 70000}))  # over 64 KiB: the socket is closed
        assert (await ws.receive()).type == WSMsgType.CLOSE and ws.close_code == 1009
        await asyncio.sleep(0.3)
        assert len(robot.targets) == 1

    _run(robot, scenario)


def test_a_second_page_is_told_the_session_is_taken(robot):
    async def scenario(bridge, client):
        first = await client.ws_connect("/ws?token=tok")
        await first.receive_json()
        second = await client.ws_connect("/ws?token=tok")
        busy = await second.receive_json()
        assert busy["type"] == "busy" and "another page" in busy["reason"]
        assert (await second.receive()).type == WSMsgType.CLOSE and second.close_code == BUSY_CLOSE_CODE
        await first.close()
        await _wait(lambda: bridge._operator is None)
        third = await client.ws_connect("/ws?token=tok")  # free again once the first page leaves
        assert (await third.receive_json())["type"] == "hello"
        await third.close()

    _run(robot, scenario)


def test_states_reach_the_page_with_the_arms_joint_origins(robot):
    q = [0.1, -0.4, 0.8, 0.2, 0.5, -0.3]

    async def scenario(bridge, client):
        ws = await client.ws_connect("/ws?token=tok")
        await ws.receive_json()
        message = await _first_state(robot, ws, encode(_state(q)))
        assert message["type"] == "state" and message["state"]["task_index"] == 1
        points = np.asarray(message["state"]["link_points"])
        tcp = UrdfChain(ARM_URDF, "tcp").forward(np.asarray(q))[:3, 3]
        assert np.allclose(points[0], 0) and np.allclose(points[-1], tcp, atol=1e-4)
        robot.states.put(b'{"v": 1, "step": "x"}')  # a malformed state is not forwarded
        with pytest.raises(asyncio.TimeoutError):
            await ws.receive_json(timeout=0.5)
        await ws.close()

    _run(robot, scenario)


def test_the_page_gets_the_robots_urdf_and_the_named_cups_mesh_and_nothing_else(robot, tmp_path):
    """The page builds the robot and the cup from files the bridge serves: the URDF, the catalog's
    cups by name and the imported folders it was given; a name is never read as a path."""
    imported = tmp_path / "my-cup"
    shutil.copytree(CUP_DIR, imported)

    async def scenario(bridge, client):
        urdf = await client.get("/robot.urdf")
        assert urdf.status == 200 and "<robot" in await urdf.text()
        for name in ("default", "my-cup"):
            mesh = await client.get(f"/cup/{name}/cup_visual.obj")
            assert mesh.status == 200 and (await mesh.text()).lstrip().startswith(("v ", "#", "o ", "mtllib"))
        for name in ("nonexistent", "..", "%2E%2E%2F%2E%2E", "mug-notamember", str(imported).replace("/", "%2F")):
            assert (await client.get(f"/cup/{name}/cup_visual.obj")).status == 404, name

    _run(robot, scenario, cup_folders=(str(imported),))


def test_plain_http_is_for_loopback_only_and_https_makes_its_certificate(robot, tmp_path):
    bridge = WebBridge(WebOperatorConfig(session="t", zenoh=ZenohConfig(connect=[robot.endpoint]), host="0.0.0.0",
                                         plain_http=True, cert_dir=str(tmp_path)))
    try:
        with pytest.raises(ValueError, match="loopback only"):
            bridge.ssl_context()
        bridge.config.plain_http = False
        assert bridge.ssl_context() is not None and (tmp_path / "web.pem").is_file()
        assert (tmp_path / "web.key").stat().st_mode & 0o077 == 0
        assert bridge.url().startswith("https://127.0.0.1:8443/?token=") and len(bridge.token) >= 16
    finally:
        bridge.close()
