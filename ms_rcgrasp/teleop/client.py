"""The headless teleop client: `RCGrasp-Grasp-v1` driven by operator targets over Zenoh.

Each control step the newest valid target pose becomes joint velocities through the continuous
Jacobian IK (`ms_rcgrasp.ik`), the gripper command becomes a finger velocity, the env steps, the
step goes to the episode's MCAP file and the state goes back to the operator. Real-time mode paces
the loop at the env's control frequency for people; lockstep mode waits, each step, for a target
that acknowledges the last published state, so a scripted operator records as fast as the
simulator runs. Bad targets are rejected with one rate-limited log line each and the robot keeps its
previous target; the client keeps serving.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

from ..agents.rcgrasp_arm import FINGER_RANGE
from ..demos.episodes import EpisodeRecorder
from ..logs import RateLimitedLog
from ..objects.cup import nearest_equivalent_grasp
from ..perception.pointclouds import CameraCloud, capture_camera_cloud, downsample
from ..scripted import IKExpert
from ..tasks import CHAINED_ENV_ID
from ..transport import open_session
from .config import TeleopConfig
from .protocol import ProtocolError, StateMessage, TargetMessage, decode_target, encode, state_key, target_key
from .perception_feed import PerceptionFeed
from .safety import TargetFilter, TargetTooFar

log = logging.getLogger("rcgrasp.teleop")
REPUBLISH_S = 0.25


class TeleopClient:
    def __init__(self, config: TeleopConfig):
        self.config = config
        torch.set_num_threads(config.native_threads)
        self._thread_limits = threadpool_limits(limits=config.native_threads)
        self.env = gym.make(CHAINED_ENV_ID, obs_mode="state", control_mode="pd_joint_vel", render_backend="cpu",
                            cup=self.config.cup)
        self.raw = self.env.unwrapped
        self.expert = IKExpert(self.env)
        self.rejections = RateLimitedLog(log)
        self.filter = TargetFilter(config.limits, self.rejections)
        self._lock = threading.Condition()
        self._target: TargetMessage | None = None
        self._target_position: np.ndarray | None = None
        self._pending_command: str | None = None
        self._acked = -1
        self._heard_operator = False
        self._tcp_position = np.zeros(3)
        self.live = None
        if config.foxglove_port is not None:
            from .live_view import LiveView

            self.live = LiveView(config.foxglove_port)
            log.info("live view for Foxglove on ws://127.0.0.1:%d", self.live.port)
        self.session = open_session(config.zenoh)
        self._state_pub = self.session.declare_publisher(state_key(config.session))
        self._sub = self.session.declare_subscriber(target_key(config.session), self._on_target)
        self.episode = 0
        existing = [int(p.stem.split("_")[1]) for p in Path(config.out).glob("episode_*.mcap") if p.stem[8:].isdigit()]
        self.first_file = max(existing, default=-1) + 1  # never overwrite a recording already there
        self.finished: list[dict] = []
        self.step = 0
        self.status = "idle"
        self.recorder: EpisodeRecorder | None = None
        self.last_info: dict | None = None
        self.last_info = self.env.reset(seed=config.seed)[1]  # the idle scene the operator sees first
        self._tcp_position = self._tcp_in_base()
        self.perception = None
        if config.pointcloud_every > 0 and config.perception is not None:
            self.perception = PerceptionFeed(config.perception, config.state_cloud_voxel, config.state_cloud_max_points)
        if config.pointcloud_every > 0:  # the first capture builds the renderer (seconds): not mid-episode
            self._capture()  # ... and the operator sees the cup's estimate before the first episode
        self.last_refusal: dict | None = None
        """the latest refused target (why, when, how far), in every state from then on"""
        self.latencies: list[float] = []
        """per target used: seconds from the operator's `stamp` to the action computed from it"""
        self._last_used_seq: int | None = None

    # ---------------------------------------------------------------- inputs
    def _on_target(self, sample) -> None:
        try:
            target = decode_target(sample.payload.to_bytes())
        except ProtocolError as exc:
            self.rejections.warning(str(exc)[:24], "rejected target: %s", exc)
            self._refused(exc)
            return
        with self._lock:
            self._heard_operator = True
            self._acked = max(self._acked, target.ack_step)  # even an unsafe target answers lockstep
            if target.command != "none":
                self._pending_command = target.command
            try:
                self._target_position = self.filter.apply(target, self._tcp_position)
                self._target = target
            except ProtocolError as exc:
                self.rejections.warning("jump", "rejected target: %s", exc)
                self._refused(exc)
            self._lock.notify_all()

    def _refused(self, exc: ProtocolError) -> None:
        """Keep the latest refusal for the state: the operator sees why the robot stopped following."""
        far = isinstance(exc, TargetTooFar)
        self.last_refusal = dict(
            reason=str(exc)[:300], step=self.step, episode=self.episode, stamp=time.time(),
            distance=round(exc.distance, 4) if far else None,
            advice=("bring the target back toward the hand, or send Home (command reset) to re-centre" if far
                    else "the message broke the protocol (docs/teleop-protocol.md): fix the sender"))

    def _wait_for_ack(self) -> bool:
        """Lockstep: wait for a target acknowledging the current step (or a command), re-publishing
        the state every `REPUBLISH_S` until one comes: it may have gone out before the operator was
        connected, or been lost, while an operator that answers at a fixed rate (the operator page)
        keeps acknowledging the step before. Not after every target: the operator would answer twice."""
        deadline = time.monotonic() + self._answer_timeout()
        while True:
            with self._lock:
                window = min(REPUBLISH_S, deadline - time.monotonic())
                if self._lock.wait_for(lambda: self._acked >= self.step or self._pending_command, max(window, 0.0)):
                    return True
            if time.monotonic() >= deadline:
                return False
            self.publish_state()

    def _answer_timeout(self) -> float:
        return self.config.operator_timeout if self._heard_operator else self.config.first_answer_timeout

    def _take_command(self) -> str | None:
        with self._lock:
            command, self._pending_command = self._pending_command, None
        return command

    # ---------------------------------------------------------------- episodes
    def _start_episode(self) -> None:
        self._take_estimates(wait=True)  # estimates of the idle or a discarded scene: shown, never recorded
        seed = self.config.seed + self.episode
        _, self.last_info = self.env.reset(seed=seed)
        with self._lock:
            self._target, self._acked = None, -1
            self._tcp_position = self._tcp_in_base()
        self.step = 0
        self.status = "running"
        path = Path(self.config.out) / f"episode_{self.first_file + self.episode:04d}.mcap"
        self.recorder = EpisodeRecorder(path, self.raw.control_timestep, dict(
            seed=seed, env=CHAINED_ENV_ID, reward_weights=self.raw.get_reward_weights(),
            grasp=self.raw.cup_spec.grasp_record(), cup=self.raw.cup_spec.name, operator=self.config.operator_id, session=self.config.session,
            control_mode="pd_joint_vel", control_freq=self.raw.control_freq), live=self.live)
        log.info("episode %d started (seed %d) -> %s", self.episode, seed, path)

    def _end_episode(self, status: str) -> None:
        self._take_estimates(wait=True)  # the last capture's estimate belongs in this file
        info = self.last_info
        success = bool(info["success"][0])
        path = self.recorder.close(success=success, status=status, length=self.step,
                                   task_completion_step=info["task_completion_step"][0].tolist())
        self.finished.append(dict(path=str(path), success=success, steps=self.step, status=status))
        log.info("episode %d %s after %d steps", self.episode, status, self.step)
        self.recorder, self.status = None, status
        self.episode += 1

    def _discard_episode(self) -> None:
        if self.recorder is not None:
            self.recorder.discard()
            log.info("episode %d discarded", self.episode)
        self.recorder, self.status = None, "idle"

    # ---------------------------------------------------------------- control
    def action(self) -> torch.Tensor:
        """IK toward the latest accepted target; hold the current pose until one arrives."""
        q = self.expert.qpos()
        current = self.expert.kinematics.tcp_pose(q)
        with self._lock:
            target, position = self._target, self._target_position
        if target is None:
            return self.expert.action_to(current, gripper=0.0)
        if target.seq != self._last_used_seq:
            self.latencies.append(time.time() - target.stamp)
            self._last_used_seq = target.seq
        goal = np.eye(4)
        w, x, y, z = target.orientation
        goal[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
        goal[:3, 3] = position
        wanted_opening = (1.0 - target.gripper) * 2 * FINGER_RANGE[1]
        opening = float(self.raw.agent.gripper_opening[0])
        max_step = 2 * 0.1 * self.raw.control_timestep  # both fingers at full finger speed for one step
        gripper = float(np.clip((wanted_opening - opening) / max_step, -1.0, 1.0))
        return self.expert.action_to(goal, gripper)

    def _observed(self) -> dict:
        """The scene as the action about to be taken sees it: what a recorded step pairs with its
        action (recording format 2; format 1 paired the action with the state after it)."""
        robot = self.raw.agent.robot
        base_inv = robot.pose.inv()
        tcp, cup = base_inv * self.raw.agent.tcp_pose, base_inv * self.raw.cup.pose
        return dict(pose_state=self.raw.pose_state()[0].tolist(), qpos=robot.get_qpos()[0].tolist(),
                    qvel=robot.get_qvel()[0].tolist(), tcp_pose=(tcp.p[0].tolist(), tcp.q[0].tolist()),
                    cup_pose=(cup.p[0].tolist(), cup.q[0].tolist()))

    def _record(self, observed: dict, action: torch.Tensor, reward: float) -> None:
        """One step: the state `observed` before the action, the action, and what it led to."""
        info = self.last_info
        with self._lock:
            target = self._target
        frame = dict(
            step=self.step, task_index=int(info["task"][0]) - 1,  # the task this action served
            pose_state=observed["pose_state"], action=action.tolist(), reward=reward,
            reward_terms={k: float(v[0]) for k, v in info.get("reward_terms", {}).items()},
            target_position=list(target.position) if target else [0.0, 0.0, 0.0],
            target_orientation=list(target.orientation) if target else [1.0, 0.0, 0.0, 0.0],
            gripper_command=float(target.gripper) if target else 0.0,
            success=bool(info["success"][0]), fail=bool(info["fail"][0]),
        )
        self.recorder.write_step(frame, qpos=observed["qpos"], qvel=observed["qvel"],
                                 joint_names=[j.name for j in self.raw.agent.robot.get_active_joints()],
                                 tcp_pose=observed["tcp_pose"], cup_pose=observed["cup_pose"])
        every = self.config.pointcloud_every
        if every > 0 and self.step % every == 0:
            self.recorder.write_pointcloud(self.step, downsample(self._capture().points, self.config.pointcloud_voxel))

    def _capture(self) -> CameraCloud:
        """Capture the depth camera (world frame) and queue a pose estimate from it."""
        cloud = capture_camera_cloud(self.env)
        if self.perception is not None:
            base_inv = self.raw.agent.robot.pose.inv().to_transformation_matrix()[0].numpy()
            self.perception.submit(self.step, self.episode, cloud, self.raw.cup._objs[0].per_scene_id, base_inv)
        return cloud

    def _take_estimates(self, wait: bool = False) -> None:
        """Record the estimates finished since the last call that belong to the running episode."""
        if self.perception is None:
            return
        for perceived in self.perception.finished(wait):
            if self.recorder is not None and perceived.episode == self.episode:
                self.recorder.write_estimate(perceived.step, perceived.message(with_cloud=False))

    def _tcp_in_base(self) -> np.ndarray:
        return self.expert.kinematics.tcp_pose(self.expert.qpos())[:3, 3].copy()

    def publish_state(self) -> None:
        info = self.last_info
        robot = self.raw.agent.robot
        base_inv = robot.pose.inv()
        tcp, cup = base_inv * self.raw.agent.tcp_pose, base_inv * self.raw.cup.pose
        grasp_matrix = (base_inv * self.raw.grasp_pose()).to_transformation_matrix()[0].numpy()
        grasp_matrix = nearest_equivalent_grasp(grasp_matrix, self.expert.kinematics.tcp_pose(self.expert.qpos()))
        message = StateMessage(
            step=self.step, episode=self.episode, stamp=time.time(),
            joint_positions=robot.get_qpos()[0].tolist(),
            tcp_position=tcp.p[0].tolist(), tcp_orientation=tcp.q[0].tolist(),
            cup_position=cup.p[0].tolist(), cup_orientation=cup.q[0].tolist(),
            grasp_point=grasp_matrix[:3, 3].tolist(), grasp_direction=grasp_matrix[:3, 2].tolist(),
            grasp_closing_axis=grasp_matrix[:3, 1].tolist(),
            gripper_opening=float(self.raw.agent.gripper_opening[0]),
            task_index=int(info["next_task"][0]) - 1,
            facing=bool(info["facing"][0]), on_axis=bool(info["on_axis"][0]),
            collided_target=bool(info["collided_target"][0]), collided_env=bool(info["collided_env"][0]),
            status=self.status,
            perception=self.perception.state_field() if self.perception is not None else None,
            refusal=self.last_refusal,
            recording=self._recording_field(),
            cup=self.raw.cup_spec.name, workspace=self.filter.limits.state_field(),
        )
        self._state_pub.put(encode(message))

    def _recording_field(self) -> dict:
        with self._lock:
            target_stamp = self._target.stamp if self._target is not None else None
        return dict(file=self.recorder.path.name if self.recorder is not None else None, recorded=len(self.finished),
                    successes=sum(f["success"] for f in self.finished),
                    elapsed_s=round(self.step * self.raw.control_timestep, 3), target_stamp=target_stamp)

    def run(self, on_episode: Callable[[dict], None] | None = None) -> list[dict]:
        """Serve until `max_episodes` episodes have finished (or forever); `on_episode` is called
        with each finished episode's record (a progress bar's hook)."""
        period = self.raw.control_timestep
        next_tick = time.monotonic()
        try:
            while self.config.max_episodes is None or len(self.finished) < self.config.max_episodes:
                done = len(self.finished)
                if not self.serve_one():
                    break
                if on_episode is not None and len(self.finished) > done:
                    on_episode(self.finished[-1])
                if not self.config.lockstep:  # a fixed schedule: late steps do not push the next ones back
                    next_tick = max(next_tick + period, time.monotonic() - period)
                    time.sleep(max(0.0, next_tick - time.monotonic()))
        finally:
            self.close()
        return self.finished

    def serve_one(self) -> bool:
        """One turn of the loop: apply a pending command, then (when running) one control step.
        Returns False when the client should stop (lockstep operator gone)."""
        command = self._take_command()
        if command == "discard" or command == "reset":
            self._discard_episode()
        if command in ("start", "reset") and self.status != "running":
            self._start_episode()
        if self.status != "running":
            self._take_estimates()
            self.publish_state()
            if self.config.lockstep and not self._wait_for_ack():
                log.warning("no operator answer within %.1f s; stopping", self._answer_timeout())
                return False
            elif not self.config.lockstep:
                time.sleep(0.01)
            return True
        if self.config.lockstep and self.step > 0 and not self._wait_for_ack():
            log.warning("no operator answer within %.1f s; discarding episode %d", self.config.operator_timeout,
                        self.episode)
            self._discard_episode()
            return False
        observed = self._observed()
        action = self.action()
        _, reward, terminated, truncated, self.last_info = self.env.step(action)
        with self._lock:
            self._tcp_position = self._tcp_in_base()
        self._record(observed, action, float(reward[0]))
        self._take_estimates()
        self.step += 1
        if bool(terminated[0]) or bool(truncated[0]):
            status = "success" if bool(self.last_info["success"][0]) else ("failed" if bool(terminated[0]) else "timeout")
            self._end_episode(status)
        self.publish_state()
        return True

    def close(self) -> None:
        if self.recorder is not None:
            self._discard_episode()
        closers = [self._sub.undeclare, self._state_pub.undeclare, self.session.close, self.env.close]
        if self.perception is not None:
            closers.insert(0, self.perception.close)
        if self.live is not None:
            closers.append(self.live.close)
        for closer in closers:
            try:
                closer()
            except Exception:  # noqa: BLE001 - best effort on shutdown
                pass
