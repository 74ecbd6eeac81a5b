"""A real teleop client on loopback Zenoh, and a minimal test operator that drives it."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from ms_rcgrasp.teleop.client import TeleopClient
from ms_rcgrasp.teleop.config import TeleopConfig
from ms_rcgrasp.teleop.protocol import TargetMessage, decode_state, encode, state_key, target_key
from ms_rcgrasp.transport import ZenohConfig, open_session

from ..net import free_endpoint


class TestOperator:
    """Answers each state: start when idle; else pre-grasp pose, then grasp point, then close.
    `inject(payload)` sends raw bytes before the next answer (for bad-input tests). With
    `resend_every` it sends its last answer again at that interval while no new state comes, as
    the operator page does; `lose_step` drops the first state of that step as a lossy link would."""

    __test__ = False

    def __init__(self, session: str, endpoint: str, episodes: int = 1, resend_every: float | None = None,
                 lose_step: int | None = None):
        self.session = open_session(ZenohConfig(connect=[endpoint]))
        self.pub = self.session.declare_publisher(target_key(session))
        self.sub = self.session.declare_subscriber(state_key(session))
        self.episodes, self.ended, self.seq = episodes, 0, 0
        self.injections: list[bytes] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.answered = None
        self.perception: list[dict] = []
        """every distinct `perception` field the states carried"""
        self.refusals: list[dict] = []
        """every distinct `refusal` field the states carried"""
        self.recordings: list[dict] = []
        """the `recording` field of every state"""
        self.last_state = None
        self.resend_every, self.lose_step, self.lost = resend_every, lose_step, 0
        self._last_put: tuple[float, bytes] | None = None

    def _target(self, state) -> TargetMessage:
        self.seq += 1
        if state.status != "running":
            return TargetMessage(self.seq, time.time(), tuple(state.tcp_position), tuple(state.tcp_orientation), 0.0,
                                 "start", state.step)
        z, y = np.asarray(state.grasp_direction), np.asarray(state.grasp_closing_axis)
        from scipy.spatial.transform import Rotation

        x_, y_, z_, w_ = Rotation.from_matrix(np.stack([np.cross(y, z), y, z], axis=1)).as_quat()
        point = np.asarray(state.grasp_point) - (0.1 * z if state.task_index == 0 else 0.0)
        gripper = 1.0 if state.task_index == 2 else 0.0
        return TargetMessage(self.seq, time.time(), tuple(point.tolist()), (w_, x_, y_, z_), gripper, "none", state.step)

    def _run(self):
        last_episode = None
        while not self.stop.is_set():
            sample = self.sub.try_recv()
            if sample is None:
                self._resend()
                time.sleep(0.0005)
                continue
            state = decode_state(sample.payload.to_bytes())
            if state.status == "running" and state.step == self.lose_step and not self.lost:
                self.lost += 1
                continue
            if state.perception is not None and (not self.perception or "cloud" in state.perception):
                self.perception.append(state.perception)
            if state.refusal is not None and state.refusal not in self.refusals:
                self.refusals.append(state.refusal)
            self.recordings.append(state.recording)
            self.last_state = state
            if state.status in ("success", "failed", "timeout") and state.episode != last_episode:
                last_episode, self.ended = state.episode, self.ended + 1
                if self.ended >= self.episodes:
                    return
            key = (state.episode, state.step, state.status)
            if key == self.answered:
                continue
            while self.injections:
                self.pub.put(self.injections.pop(0))
            payload = encode(self._target(state))
            self.pub.put(payload)
            self._last_put, self.answered = (time.monotonic(), payload), key

    def _resend(self) -> None:
        if self.resend_every is not None and self._last_put is not None:
            sent, payload = self._last_put
            if time.monotonic() - sent >= self.resend_every:
                self.pub.put(payload)
                self._last_put = (time.monotonic(), payload)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(timeout=5)
        self.sub.undeclare()
        self.pub.undeclare()
        self.session.close()


@pytest.fixture
def teleop(tmp_path):
    """(client, endpoint) for a lockstep client recording into tmp_path/demos."""
    endpoint = free_endpoint()
    made = []

    def factory(episodes: int = 1, **kwargs):
        kwargs.setdefault("session", "test")
        kwargs.setdefault("operator_timeout", 20.0)
        config = TeleopConfig(out=tmp_path / "demos", lockstep=True, max_episodes=episodes,
                              zenoh=ZenohConfig(listen=[endpoint]), **kwargs)
        client = TeleopClient(config)
        made.append(client)
        return client, endpoint

    yield factory
