"""A scripted operator that behaves like the paper's human one and sees only the `state` topic.

It moves its hand (the target pose) toward what the operator's display shows: first onto the
blue grasp-direction line in front of the handle, then along it to the grasp point, then it closes
the gripper. Like a person it moves at hand speed with tremor, pauses to look, overshoots and
corrects; its demonstrations take 170-320 steps, about 240 on average (the paper's took >= 200).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..transport import DEFAULT_ENDPOINT, ZenohConfig, open_session
from .protocol import ProtocolError, StateMessage, TargetMessage, decode_state, encode, state_key, target_key

log = logging.getLogger("rcgrasp.operator")


@dataclass(frozen=True)
class OperatorStyle:
    """How human the scripted operator is (per control step at 20 Hz unless stated)."""

    hand_speed: float = 0.0022
    """m per step toward the current aim (about 4.4 cm/s)"""
    turn_speed: float = float(np.deg2rad(1.4))
    """rad per step of hand rotation"""
    approach_speed: float = 0.0011
    """m per step along the grasp line: slower and more careful near the handle"""
    pregrasp_distance: float = 0.10
    tremor: float = 0.0012
    """std of the hand position noise, m"""
    pause_probability: float = 0.02
    """chance per step of stopping to look"""
    pause_steps: tuple[int, int] = (5, 20)
    overshoot: float = 0.02
    """the first aim at the pre-grasp point lies this far past it (then the operator corrects)"""
    close_delay: tuple[int, int] = (8, 20)
    """steps the operator waits at the grasp point before closing"""
    close_speed: float = 0.06
    """gripper command increase per step"""


@dataclass
class OperatorConfig:
    session: str = "default"
    episodes: int = 1
    seed: int = 0
    operator_id: str = "scripted"
    style: OperatorStyle = OperatorStyle()
    zenoh: ZenohConfig = field(default_factory=lambda: ZenohConfig(connect=[DEFAULT_ENDPOINT]))
    timeout: float = 30.0
    """give up when no state arrives for this long"""


class HumanLikeHand:
    """The operator's hand: a pose that chases an aim with human speed limits and noise."""

    def __init__(self, style: OperatorStyle, rng: np.random.Generator):
        self.style, self.rng = style, rng
        self.position: np.ndarray | None = None
        self.rotation: Rotation | None = None
        self.gripper = 0.0
        self.pause = 0

    def grab(self, position, orientation_wxyz) -> None:
        """Take hold of the robot's hand where it is (start of an episode)."""
        w, x, y, z = orientation_wxyz
        self.position = np.asarray(position, float).copy()
        self.rotation = Rotation.from_quat([x, y, z, w])
        self.gripper = 0.0

    def move_toward(self, aim: np.ndarray, aim_rotation: Rotation, speed: float) -> float:
        """One step; returns the remaining distance to the aim."""
        if self.pause > 0:
            self.pause -= 1
        elif self.rng.random() < self.style.pause_probability:
            self.pause = int(self.rng.integers(*self.style.pause_steps))
        else:
            delta = aim - self.position
            distance = float(np.linalg.norm(delta))
            if distance > 1e-9:
                self.position = self.position + delta * min(1.0, speed / distance)
            angle = (aim_rotation * self.rotation.inv()).magnitude()
            if angle > 1e-9:
                fraction = min(1.0, self.style.turn_speed / angle)
                self.rotation = Slerp([0, 1], Rotation.concatenate([self.rotation, aim_rotation]))(fraction)
        return float(np.linalg.norm(aim - self.position))

    def noisy_position(self) -> np.ndarray:
        return self.position + self.rng.normal(0.0, self.style.tremor, 3)

    def orientation_wxyz(self) -> tuple[float, float, float, float]:
        x, y, z, w = self.rotation.as_quat()
        return (float(w), float(x), float(y), float(z))


def grasp_rotation(state: StateMessage) -> Rotation:
    z = np.asarray(state.grasp_direction, float)
    y = np.asarray(state.grasp_closing_axis, float)
    return Rotation.from_matrix(np.stack([np.cross(y, z), y, z], axis=1))


class ScriptedOperator:
    """Decides the next target from a state message; one instance per operator process."""

    def __init__(self, style: OperatorStyle = OperatorStyle(), seed: int = 0):
        self.style = style
        self.rng = np.random.default_rng(seed)
        self.hand = HumanLikeHand(style, self.rng)
        self.episode = -1
        self.phase = "reach"
        self.overshoot: np.ndarray | None = None
        self.wait = 0

    def _new_episode(self, state: StateMessage) -> None:
        self.episode = state.episode
        self.hand.grab(state.tcp_position, state.tcp_orientation)
        self.phase = "reach"
        self.overshoot = self.rng.normal(0.0, self.style.overshoot, 3)
        self.wait = int(self.rng.integers(*self.style.close_delay))

    def next_gripper_and_pose(self, state: StateMessage) -> None:
        if state.episode != self.episode or self.hand.position is None:
            self._new_episode(state)
        s = self.style
        point, direction = np.asarray(state.grasp_point), np.asarray(state.grasp_direction)
        rotation = grasp_rotation(state)
        pregrasp = point - direction * s.pregrasp_distance
        if state.task_index == 0:
            aim = pregrasp + (self.overshoot if self.phase == "reach" else 0.0)
            if self.hand.move_toward(aim, rotation, s.hand_speed) < 0.004 and self.phase == "reach":
                self.phase = "correct"  # saw it went past: aim at the line itself now
        elif state.task_index == 1:
            self.hand.move_toward(point, rotation, s.approach_speed)
        else:
            self.hand.move_toward(point, rotation, s.approach_speed)
            if self.wait > 0:
                self.wait -= 1
            else:
                self.hand.gripper = min(1.0, self.hand.gripper + s.close_speed)

    def target(self, state: StateMessage, seq: int, operator_id: str) -> TargetMessage:
        command = "none"
        if state.status != "running":
            command = "start"
            self.hand.position = None
            position, orientation, gripper = state.tcp_position, state.tcp_orientation, 0.0
        else:
            self.next_gripper_and_pose(state)
            position, orientation, gripper = self.hand.noisy_position(), self.hand.orientation_wxyz(), self.hand.gripper
        return TargetMessage(seq=seq, stamp=time.time(), position=tuple(float(v) for v in position),
                             orientation=tuple(float(v) for v in orientation), gripper=float(gripper),
                             command=command, ack_step=state.step, operator=operator_id)


def run_operator(config: OperatorConfig, stop: threading.Event | None = None) -> int:
    """Answer every state with a target until `config.episodes` episodes have ended; returns how many did."""
    operator = ScriptedOperator(config.style, config.seed)
    session = open_session(config.zenoh)
    publisher = session.declare_publisher(target_key(config.session))
    subscriber = session.declare_subscriber(state_key(config.session))
    seq, ended, last_episode_seen, last_state_time = 0, 0, None, time.monotonic()
    answered: tuple | None = None  # (episode, step, status) of the last state answered, and the answer
    reply = b""
    stop = stop or threading.Event()
    try:
        while not stop.is_set():
            sample = subscriber.try_recv()
            if sample is None:
                if time.monotonic() - last_state_time > config.timeout:
                    log.warning("no state for %.0f s; operator stops", config.timeout)
                    break
                time.sleep(0.0005)
                continue
            last_state_time = time.monotonic()
            try:
                state = decode_state(sample.payload.to_bytes())
            except ProtocolError as exc:
                log.warning("ignoring malformed state: %s", exc)
                continue
            if state.status in ("success", "failed", "timeout") and last_episode_seen != state.episode:
                ended += 1
                last_episode_seen = state.episode
                if ended >= config.episodes:
                    break
            key = (state.episode, state.step, state.status)
            if key != answered:  # a re-published state gets the same answer, the hand does not move twice
                seq += 1
                reply, answered = encode(operator.target(state, seq, config.operator_id)), key
            publisher.put(reply)
    finally:
        subscriber.undeclare()
        publisher.undeclare()
        session.close()
    return ended
