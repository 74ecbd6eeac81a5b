"""The machinery of the paper's tasks: one class, `RCGraspTaskEnv`, runs a sequence of them in one
episode; the four registered envs (`task_envs.py`) are that class with sequences (1,), (2,), (3,)
and (1, 2, 3). Per step,
`evaluate` computes the hand's geometry relative to the grasp and the contact flags once; success,
failure, observations and every reward term read them from `info`. Per-episode bookkeeping (which
task is active, when each completed, each task's running reward sum U(i) for the next-task reward)
is committed in `step`, after the reward is known.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import torch
from mani_skill.utils.structs.pose import Pose

from ..agents.rcgrasp_arm import HAND_AXES
from ..config_dicts import config_argument
from ..ik import ArmKinematics
from ..objects.cup import grasp_frame_world, spec_grasp_in_cup_frame
from ..perception.config import TARGET_SOURCES, perception_config
from ..rotations import rotate_vectors
from ..scripted import IKExpert
from .base_env import RCGraspBaseEnv
from .contacts import ContactMonitor
from .geometry import (GraspGeometry, GraspThresholds, at_grasp_point, at_pregrasp, faces_grasp_direction,
                       grasp_geometry, grasp_thresholds, keeps_facing, updated_thresholds)
from .hold_check import HoldTest, lift
from .initial_states import InitialStatePool, ScriptedStartNoise, scripted_start
from .pose_state import ARM_FRAME_LINKS, HAND_FRAME_LINK, TARGET_FRAMES, pose_state, with_grasp_target
from .rewards import TASK_REWARDS, StepEvents, TaskRewards, as_dict, sequence_reward, updated_weights

TASK_FAILURES = {1: ("collided_target", "collided_env", "too_far"),
                 2: ("collided_target", "collided_env", "too_far"),
                 3: ("collided_env", "moved_away", "dropped")}


class RCGraspTaskEnv(RCGraspBaseEnv):
    """A sequence of the paper's tasks on the shared scene (see `RCGraspBaseEnv` for the scene)."""

    task_sequence: tuple[int, ...] = (1, 2, 3)
    default_step_limit: int = 400

    def __init__(self, *args, thresholds: GraspThresholds | dict | None = None,
                 reward_weights: dict[int, TaskRewards | dict] | None = None,
                 initial_state_pool=None, start_noise: ScriptedStartNoise | None = None,
                 terminate_on_failure: bool = True, step_limit: int | None = None,
                 target_source: str = "sim", target_frame: str = "cup", perception=None,
                 hold_test: HoldTest | dict | None = None, **kwargs):
        if target_source not in TARGET_SOURCES or target_frame not in TARGET_FRAMES:
            raise ValueError(f"target_source must be one of {TARGET_SOURCES} and target_frame one of {TARGET_FRAMES}, "
                             f"got {target_source!r} and {target_frame!r}")
        self.target_source, self.target_frame = target_source, target_frame
        self.perception_config = perception_config(perception)
        self.thresholds = grasp_thresholds(thresholds)
        self.reward_weights: dict[int, TaskRewards] = {t: TASK_REWARDS[t]() for t in self.task_sequence}
        for task, weights in (reward_weights or {}).items():  # keys of a JSON config are strings
            task = int(task) if isinstance(task, str) and task.isdigit() else task
            self.set_reward_weights(task, **(as_dict(weights) if not isinstance(weights, dict) else weights))
        self.initial_state_pool = None if initial_state_pool is None else InitialStatePool.coerce(initial_state_pool)
        self.start_noise = start_noise or ScriptedStartNoise()
        self.terminate_on_failure = terminate_on_failure
        self.step_limit = step_limit or self.default_step_limit
        self.hold_test = config_argument(HoldTest, hold_test, "hold test") if hold_test is not None else None
        self._hold_expert = None
        if self.hold_test is not None and (kwargs.get("num_envs", 1) != 1 or "cuda" in str(kwargs.get("sim_backend", ""))):
            raise ValueError("hold_test lifts the hand inside the env and puts the scene back: it needs the CPU sim "
                             f"with one env per process (num_envs=1), got num_envs={kwargs.get('num_envs', 1)}, "
                             f"sim_backend={kwargs.get('sim_backend', 'auto')!r}")
        super().__init__(*args, **kwargs)

    # ------------------------------------------------------------------ reward weights
    def set_reward_weights(self, task: int, **weights: float) -> dict[str, float]:
        """Change reward weights of `task` (1, 2 or 3) from the next step on; returns the new weights.

        The orchestrator's adaptive schedules call this through wrappers with
        `env.get_wrapper_attr("set_reward_weights")(2, collision_target=-2.0)` or, on a vector env,
        `envs.call("set_reward_weights", 2, collision_target=-2.0)`.
        """
        if task not in self.reward_weights:
            raise KeyError(f"task {task} is not part of this env's sequence {self.task_sequence}")
        self.reward_weights[task] = updated_weights(self.reward_weights[task], **weights)
        return as_dict(self.reward_weights[task])

    def get_reward_weights(self) -> dict[int, dict[str, float]]:
        return {task: as_dict(w) for task, w in self.reward_weights.items()}

    def set_thresholds(self, **changes: float) -> dict:
        """Change the tasks' tolerances (`GraspThresholds` fields) from the next step on; returns
        them all. The orchestrator's precision schedules tighten a task's tolerance this way while
        its envs run (`docs/orchestrator.md`)."""
        self.thresholds = updated_thresholds(self.thresholds, **changes)
        return asdict(self.thresholds)

    @property
    def reward_scale(self) -> float:
        """Normaliser of `compute_normalized_dense_reward`: the largest success bonus in the sequence."""
        return max(abs(w.success) for w in self.reward_weights.values()) or 1.0

    # ------------------------------------------------------------------ loading
    def _load_scene(self, options: dict):
        super()._load_scene(options)
        links = [self.agent.robot.links_map[name] for name in (*ARM_FRAME_LINKS, "gripper_base", "left_finger", "right_finger")]
        env_actors = [self.table_scene.table, self.table_scene.ground]
        fingers = (self.agent.finger1_link, self.agent.finger2_link)
        self.contacts = ContactMonitor(self.scene, links, fingers, self.cup, env_actors, self.sim_timestep)
        self._frame_links = [self.agent.robot.links_map[name] for name in (*ARM_FRAME_LINKS, HAND_FRAME_LINK)]
        self._kinematics: ArmKinematics | None = None
        self._hand_axes = torch.as_tensor(HAND_AXES, dtype=torch.float32, device=self.device)
        self._sequence = torch.as_tensor(self.task_sequence, device=self.device)
        n, k = self.num_envs, len(self.task_sequence)
        self.task_position = torch.zeros(n, dtype=torch.long, device=self.device)
        """index into `task_sequence` of each env's active task"""
        self.completion_step = torch.full((n, k), -1, dtype=torch.long, device=self.device)
        self.task_return = torch.zeros((n, k), device=self.device)
        self.perceived_target = None
        if self.target_source == "perceived":
            from ..perception.target import PerceivedTarget, workspace_prior  # open3d only when asked for

            cameras = [c.uid for c in self._default_sensor_configs]
            missing = [c for c in self.perception_config.cameras if c not in cameras]
            if missing:
                raise ValueError(f"perception cameras {missing} are not in this env (it has {cameras}; "
                                 f"depth_cameras=2 adds depth_camera_2)")
            prior = workspace_prior(self.workspace.cup_center, float(np.mean(self.workspace.handle_yaw)))
            self.perceived_target = PerceivedTarget(self.perception_config, prior, n)

    # ------------------------------------------------------------------ episodes
    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)
        with torch.device(self.device):
            first = self.task_sequence[0]
            pool = options.get("initial_states", self.initial_state_pool)
            if pool is not None:  # the drawn shape's states only (a pool over a set names each state's cup)
                pool = InitialStatePool.coerce(pool).for_cup(self.cup_spec.name)
            if pool is not None:  # any task: Tasks 2-3 from the previous ones' ends, Task 1 from demo frames too
                self._start_from_pool(env_idx, pool)
            elif first > 1:
                self._start_scripted(env_idx, first)
            if pool is not None or first > 1:
                self._update_grasp_marker()
            self._reset_bookkeeping(env_idx)
        if self.perceived_target is not None:
            self.perceived_target.reset(env_idx)
            self.perceived_target.update(self, env_idx)

    def _after_control_step(self):
        super()._after_control_step()
        every = self.perception_config.every
        if self.perceived_target is not None and every > 0:
            due = torch.nonzero(self.elapsed_steps_tensor() % every == 0).flatten()
            if len(due):
                self.perceived_target.update(self, due)

    def _reset_bookkeeping(self, env_idx: torch.Tensor):
        self.task_position[env_idx] = 0
        self.completion_step[env_idx] = -1
        self.task_return[env_idx] = 0.0

    def _start_from_pool(self, env_idx: torch.Tensor, pool: InitialStatePool):
        picks = self._batched_episode_rng[env_idx].randint(0, len(pool))
        picks = np.asarray(picks).reshape(-1)
        qpos = torch.as_tensor(pool.qpos[picks], device=self.device)
        cup = torch.as_tensor(pool.cup_pose[picks], device=self.device)
        self.agent.reset(qpos)
        self.cup.set_pose(Pose.create_from_pq(cup[:, :3], cup[:, 3:]))

    def _start_scripted(self, env_idx: torch.Tensor, task: int):
        if self._kinematics is None:
            self._kinematics = ArmKinematics(self.agent.robot)
        base_inv = np.linalg.inv(self.agent.robot.pose.to_transformation_matrix()[0].cpu().numpy())
        grasps = self.grasp_pose().to_transformation_matrix().cpu().numpy()
        rest = np.asarray(self.agent.keyframes["rest"].qpos, dtype=np.float64)
        qpos = self.agent.robot.get_qpos().clone()
        for env in env_idx.tolist():
            rng = np.random.default_rng(self._batched_episode_rng[env].randint(2**31))
            start = rest.copy()
            start[:6] = qpos[env, :6].cpu().numpy()  # the noisy rest the base env drew
            qpos[env] = torch.as_tensor(
                scripted_start(self._kinematics, task, start, base_inv @ grasps[env], rng, self.start_noise),
                dtype=qpos.dtype,
            )
        self.agent.reset(qpos[env_idx])

    # ------------------------------------------------------------------ per step
    def evaluate(self) -> dict:
        t = self.thresholds
        point, approach, closing = grasp_frame_world(self.cup.pose, self.cup_spec)
        hand_y, hand_z = self.hand_axes()
        geometry = grasp_geometry(self.agent.tcp_pose.p, hand_y, hand_z, point, approach, closing,
                                  self.agent.gripper_opening, t)
        forces = self.contacts.measure()
        near = geometry.grasp_distance <= t.hold_distance
        is_grasped = self.agent.grasp_test(forces.fingers_cup) & near
        facing, on_axis = faces_grasp_direction(geometry, t), at_pregrasp(geometry, t)
        still_facing = keeps_facing(geometry, t)
        closed = is_grasped & (geometry.grasp_distance <= 2 * t.grasp_distance) \
            & (geometry.opening <= self.cup_spec.grasp_width + t.closed_margin)
        task = self.current_task()
        held = self._held(closed & (task == 3))
        tcp_speed = torch.linalg.norm(self.agent.tcp.linear_velocity, dim=-1)
        task_success = {1: facing & on_axis, 2: at_grasp_point(geometry, t, tcp_speed) & still_facing, 3: closed & held}
        flags = dict(
            collided_target=forces.with_cup.amax(1) > t.contact_force,
            collided_env=forces.with_env.amax(1) > t.contact_force,
            too_far=geometry.grasp_distance > t.too_far,
            moved_away=geometry.grasp_distance > t.hold_distance,
            dropped=closed & ~held,
        )
        active_success = self._select(task, task_success)
        fail = torch.zeros_like(active_success)
        for k in self.task_sequence:
            for name in TASK_FAILURES[k]:
                fail |= (task == k) & flags[name]
        last = task == self.task_sequence[-1]
        advance = active_success & ~last
        return dict(
            success=active_success & last,
            fail=fail if self.terminate_on_failure else torch.zeros_like(fail),
            task=task,
            task_success=active_success,
            next_task=torch.where(advance, task + 1, task),
            timeout=self.elapsed_steps_tensor() >= self.step_limit,
            is_grasped=is_grasped,
            facing=facing,
            on_axis=on_axis,
            keeps_facing=still_facing,
            tcp_speed=tcp_speed,
            geometry=dict(vars(geometry)),
            grasp_point=point,
            approach_direction=approach,
            **flags,
            **({} if self.perceived_target is None else self.perceived_target.info(self.device)),
        )

    def _held(self, closed: torch.Tensor) -> torch.Tensor:
        """[B] whether each env whose hand just closed in Task 3 (`closed`) carries the cup in the
        hold test's lift; True elsewhere and without `hold_test`. The lift runs on the scene and
        the state is put back, so the step's observation is the grasp, not the lifted cup."""
        held = torch.ones_like(closed)
        if self.hold_test is None or not bool(closed.any()):
            return held
        if self._hold_expert is None:
            self._hold_expert = IKExpert(self)
        saved = self.get_state_dict()
        held[0] = bool(lift(self, self.hold_test, self._hold_expert)["held"])
        self.set_state_dict(saved)
        return held

    def hand_axes(self) -> tuple[torch.Tensor, torch.Tensor]:
        """[B, 3] world directions of the hand's closing (y) and pointing (z) axes, the ones the
        tasks' conditions are read on."""
        y, z = rotate_vectors(self.agent.tcp_pose.q, self._hand_axes).unbind(1)
        return y, z

    def current_task(self) -> torch.Tensor:
        """The paper's task number (1, 2 or 3) active in each env."""
        return self._sequence[self.task_position]

    def elapsed_steps_tensor(self) -> torch.Tensor:
        steps = self.elapsed_steps
        if not isinstance(steps, torch.Tensor):
            steps = torch.as_tensor(steps, device=self.device)
        return steps.expand(self.num_envs) if steps.ndim == 0 else steps

    def _select(self, task: torch.Tensor, per_task: dict[int, torch.Tensor]) -> torch.Tensor:
        out = torch.zeros_like(per_task[self.task_sequence[0]])
        for k in self.task_sequence:
            out = torch.where(task == k, per_task[k], out)
        return out

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        self._commit_step(info, reward)
        return obs, reward, terminated, truncated, info

    def _commit_step(self, info: dict, reward: torch.Tensor):
        """Book the step: running task returns U(i), completion steps, the switch to the next task."""
        rows = torch.arange(self.num_envs, device=self.device)
        self.task_return[rows, self.task_position] += reward.to(self.task_return.dtype)
        done = info["task_success"] & (self.completion_step[rows, self.task_position] < 0)
        self.completion_step[rows[done], self.task_position[done]] = self.elapsed_steps_tensor()[done].long()
        self.task_position = torch.where(info["next_task"] != info["task"], self.task_position + 1, self.task_position)
        self._previous_geometry = GraspGeometry(**info["geometry"])
        info["task_return"] = self.task_return.clone()
        info["task_completion_step"] = self.completion_step.clone()

    def set_state_dict(self, state: dict, env_idx: torch.Tensor | None = None):
        """ManiSkill's, plus the controller state its `get_state_dict` includes but 3.0.1 does not
        restore: without it the gripper's integrated finger target stayed where the later steps
        left it, and a state round trip put the finger up to 1.3 mm off within 10 steps."""
        super().set_state_dict(state, env_idx)
        if "controller" in state:
            self.agent.set_controller_state(state["controller"])

    def reset(self, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        env_idx = (options or {}).get("env_idx")
        now = GraspGeometry(**info["geometry"])
        if env_idx is None or not hasattr(self, "_previous_geometry"):
            self._previous_geometry = now
        else:
            for name, value in vars(self._previous_geometry).items():
                value[env_idx] = getattr(now, name)[env_idx]
        info["task_return"] = self.task_return.clone()
        info["task_completion_step"] = self.completion_step.clone()
        return obs, info

    # ------------------------------------------------------------------ rewards
    def compute_dense_reward(self, obs, action: torch.Tensor, info: dict) -> torch.Tensor:
        geometry = GraspGeometry(**info["geometry"])
        events = StepEvents(
            success=info["task_success"], timeout=info["timeout"], collided_target=info["collided_target"],
            collided_env=info["collided_env"], too_far=info["too_far"], moved_away=info["moved_away"],
            dropped=info["dropped"],
            facing=info["keeps_facing"], at_grasp_point=geometry.grasp_distance <= self.thresholds.hold_distance,
        )
        reward, info["reward_terms"] = sequence_reward(self.reward_weights, info["task"], geometry,
                                                       self._previous_geometry, events)
        return reward

    def compute_normalized_dense_reward(self, obs, action: torch.Tensor, info: dict) -> torch.Tensor:
        return self.compute_dense_reward(obs, action, info) / self.reward_scale

    # ------------------------------------------------------------------ observations
    def pose_state(self) -> torch.Tensor:
        """The paper's 63-dim state (layout in `pose_state.py`); the target frame is the perceived
        cup pose under `target_source="perceived"`, and that pose composed with the grasp under
        `target_frame="grasp"`."""
        target = self.cup.pose if self.perceived_target is None else self.perceived_target.as_pose(self.device)
        state = pose_state(self.agent.robot.pose, [link.pose for link in self._frame_links] + [self.agent.tcp_pose, target])
        if self.target_frame == "grasp":
            state = with_grasp_target(state, *spec_grasp_in_cup_frame(self.cup_spec))
        return state

    def _get_obs_state_dict(self, info: dict):
        if self.obs_mode == "state":
            return dict(pose_state=self.pose_state())
        return super()._get_obs_state_dict(info)

    def _get_obs_extra(self, info: dict):
        return dict(
            pose_state=self.pose_state(),
            tcp_pose=self.agent.tcp_pose.raw_pose,
            cup_pose=self.cup.pose.raw_pose,
            grasp_point=info["grasp_point"],
            approach_direction=info["approach_direction"],
            task_index=(info["next_task"] - 1).to(torch.float32)[:, None],
        )
