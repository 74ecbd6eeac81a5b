"""The scene every RCGrasp task shares: a table, the rcgrasp_arm at its edge and the cup.

Tasks subclass `RCGraspBaseEnv` and add their goals, rewards and success tests. The scene itself
(what is loaded, where the cup may stand, how the arm starts, which cameras look at it) lives here
once, following ManiSkill's split between load-time (`_load_agent`, `_load_scene`) and per-episode
(`_initialize_episode`) work.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.scene_builder.table import TableSceneBuilder
from mani_skill.utils.structs.pose import Pose
from mani_skill.utils.structs.types import SceneConfig, SimConfig
from transforms3d.euler import euler2quat

from ..config_dicts import config_argument
from ..agents import RCGraspArm
from ..objects.catalog import resolve_cups
from ..objects.cup import build_cup, grasp_pose_world, load_cup_spec
from ..perception.config import CAMERAS


@dataclass(frozen=True)
class Workspace:
    """Where things stand, in the world frame (table top at z = 0, robot at the table's -x edge)."""

    robot_base: tuple[float, float, float] = (-0.615, 0.0, 0.0)
    cup_distance: tuple[float, float] = (0.45, 0.55)
    """range of the cup's distance from the robot base along +x, m"""
    cup_lateral: tuple[float, float] = (-0.12, 0.12)
    """range of the cup's y offset from the robot base, m"""
    handle_yaw: tuple[float, float] = (np.pi - np.pi / 3, np.pi + np.pi / 3)
    """range of the cup's yaw, rad; yaw pi turns the handle (+x in the cup frame) toward the robot"""
    robot_init_qpos_noise: float = 0.02
    """std of the Gaussian noise on the arm's start configuration around `rest`, rad"""

    @property
    def cup_center(self) -> tuple[float, float]:
        """Centre of the cup's spawn region (x, y), for cameras and documentation."""
        return (self.robot_base[0] + float(np.mean(self.cup_distance)), self.robot_base[1])


# The paper's RGB-D sensor (a RealSense SR305) is fixed beside the workspace, looking at the cup.
DEPTH_CAMERA_EYE = (-0.05, 0.50, 0.45)
SECOND_DEPTH_CAMERA_EYE = (-0.05, -0.50, 0.45)
"""`depth_cameras=2`: a second sensor mirrored across the workspace, so that a handle hidden behind
the body from one side is seen from the other (docs/perception.md)"""
RENDER_CAMERA_EYE = (0.22, 0.50, 0.48)
GRASP_MARKER_COLOR = (0.1, 0.3, 1.0, 1.0)  # the paper's blue "target direction" line


class RCGraspBaseEnv(BaseEnv):
    """**Scene:** a table with the rcgrasp_arm at its edge and a cup with a handle on it.

    **Randomizations:**
    - the cup's position is uniform in `Workspace.cup_distance` x `Workspace.cup_lateral` relative
      to the robot base, standing upright on the table;
    - the cup's yaw is uniform in `Workspace.handle_yaw` (handle roughly toward the robot);
    - the arm starts at its `rest` keyframe plus Gaussian noise of `robot_init_qpos_noise` rad on
      the six arm joints, hand open;
    - with a set of cups (`cup="train"`, `"test"`), each episode's shape is drawn from its seed:
      ManiSkill's reconfiguration rebuilds the scene on every reset (`reconfiguration_freq=1`, the
      way its YCB tasks vary objects), and all parallel envs of one reset share the drawn shape.

    `cup`: "default" (today's cup), "train" / "test" (the mug family's splits), a family mug's
    name, or a folder with a cup.json (`objects/catalog.py`).

    Subclasses define goals, success and failure conditions and rewards.
    """

    SUPPORTED_ROBOTS = ["rcgrasp_arm"]
    agent: RCGraspArm

    def __init__(self, *args, robot_uids="rcgrasp_arm", workspace: Workspace | dict | None = None, cup: str = "default",
                 depth_cameras: int = 1, **kwargs):
        if depth_cameras not in (1, 2):
            raise ValueError(f"depth_cameras must be 1 (the paper's sensor) or 2 (a second one opposite), got {depth_cameras!r}")
        self.workspace, self.depth_cameras = config_argument(Workspace, workspace, "workspace"), depth_cameras
        self.cups = resolve_cups(cup)
        self.cup_spec = load_cup_spec(self.cups[0])
        if len(self.cups) > 1:
            kwargs.setdefault("reconfiguration_freq", 1)
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    @property
    def _default_sim_config(self):
        # A 5 mm contact offset (ManiSkill's default is 20 mm) stops PhysX from generating contact
        # pairs for every cup hull within 4 cm of the table or the fingers while the hand holds the
        # handle; at 100 Hz substeps nothing in the scene moves 10 mm (the sum of two offsets) in one.
        return SimConfig(scene_config=SceneConfig(contact_offset=0.005))

    # ------------------------------------------------------------------ cameras
    @property
    def _default_sensor_configs(self):
        target = (*self.workspace.cup_center, 0.05)
        eyes = (DEPTH_CAMERA_EYE, SECOND_DEPTH_CAMERA_EYE)[: self.depth_cameras]
        return [CameraConfig(name, sapien_utils.look_at(eye=eye, target=target), width=128, height=96,
                             fov=np.deg2rad(54), near=0.05, far=3.0) for name, eye in zip(CAMERAS, eyes)]

    @property
    def _default_human_render_camera_configs(self):
        target = (self.workspace.robot_base[0] + 0.32, 0.0, 0.2)
        pose = sapien_utils.look_at(eye=RENDER_CAMERA_EYE, target=target)
        return CameraConfig("render_camera", pose, width=640, height=480, fov=1.0, near=0.01, far=10)

    # ------------------------------------------------------------------ loading
    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose(p=list(self.workspace.robot_base)))

    def _load_scene(self, options: dict):
        self.table_scene = TableSceneBuilder(self, robot_init_qpos_noise=self.workspace.robot_init_qpos_noise)
        self.table_scene.build()
        self.cup_spec = load_cup_spec(self._drawn_cup(options))
        self.cup = build_cup(self.scene, self.cup_spec, initial_pose=sapien.Pose(p=[*self.workspace.cup_center, 0.0]))
        self.grasp_marker = self._build_grasp_marker()
        self._hidden_objects.append(self.grasp_marker)

    def reset(self, seed=None, options=None):
        """ManiSkill's reset. A single start that names the shape of this env's set it was reached
        on (`initial_states` of one state with `cups`: a replayed failure, a demo frame) rebuilds the
        scene on that shape when the set drew another: a start only makes sense on its own mug. (A
        pool of many states instead serves the drawn shape's, `InitialStatePool.for_cup`.)"""
        options = dict(options or {})
        shape = self._start_shape(options.get("initial_states"))
        if shape is not None and shape != self.cup_spec.name:
            options.update(reconfigure=True, cup=shape)
        return super().reset(seed=seed, options=options)

    def _start_shape(self, states) -> str | None:
        """The shape of this env's set that a single requested start names, else None."""
        cups = states.get("cups") if isinstance(states, dict) else getattr(states, "cups", None)
        if len(self.cups) == 1 or cups is None or len(cups) != 1:
            return None
        return cups[0] if cups[0] in {folder.name for folder in self.cups} else None

    def _drawn_cup(self, options: dict):
        """The cup folder of this reconfiguration: the one a start asks for (`reset`), else a draw
        of the episode's seeded RNG (the first sub-scene's) from the set, the one cup otherwise."""
        if options.get("cup") is not None:
            return next(folder for folder in self.cups if folder.name == options["cup"])
        rng = getattr(self, "_batched_episode_rng", None)
        if len(self.cups) == 1 or rng is None:  # the constructor's first build comes before any seed
            return self.cups[0]
        return self.cups[int(rng[0].randint(len(self.cups)))]

    def _build_grasp_marker(self):
        """A line along the grasp axis from the pre-grasp point to the grasp point, plus a dot at
        the grasp point; visible to the human render camera, hidden from observations."""
        length = self.cup_spec.pregrasp_distance
        builder = self.scene.create_actor_builder()
        material = sapien.render.RenderMaterial(base_color=list(GRASP_MARKER_COLOR))
        # SAPIEN cylinders lie along x; the marker frame's x axis is the approach direction.
        builder.add_cylinder_visual(radius=0.003, half_length=length / 2, pose=sapien.Pose(p=[-length / 2, 0, 0]),
                                    material=material)
        builder.add_sphere_visual(radius=0.008, material=material)
        builder.initial_pose = sapien.Pose()
        return builder.build_kinematic(name="grasp_marker")

    # ------------------------------------------------------------------ episodes
    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            self.table_scene.initialize(env_idx)
            self._initialize_robot(env_idx)
            self._initialize_cup(env_idx)
            self._update_grasp_marker()

    def _initialize_robot(self, env_idx: torch.Tensor):
        b = len(env_idx)
        rest = torch.as_tensor(self.agent.keyframes["rest"].qpos, dtype=torch.float32)
        qpos = rest.repeat(b, 1)
        qpos[:, :6] += torch.randn((b, 6)) * self.workspace.robot_init_qpos_noise
        self.agent.reset(qpos)
        self.agent.robot.set_pose(sapien.Pose(p=list(self.workspace.robot_base)))

    def _initialize_cup(self, env_idx: torch.Tensor):
        b = len(env_idx)
        ws = self.workspace
        xyz = torch.zeros((b, 3))
        xyz[:, 0] = ws.robot_base[0] + _uniform(b, ws.cup_distance)
        xyz[:, 1] = ws.robot_base[1] + _uniform(b, ws.cup_lateral)
        xyz[:, 2] = 0.0005  # a hair above the table so the first contact is a gentle settle
        yaw = _uniform(b, ws.handle_yaw)
        quat = torch.stack([torch.cos(yaw / 2), torch.zeros(b), torch.zeros(b), torch.sin(yaw / 2)], dim=1)
        self.cup.set_pose(Pose.create_from_pq(xyz, quat))

    def render(self):
        """Move the grasp marker to the cup first: it is only drawn, so it is only updated here."""
        self._update_grasp_marker()
        return super().render()

    def _update_grasp_marker(self):
        grasp = grasp_pose_world(self.cup.pose, self.cup_spec)
        to_marker = Pose.create(sapien.Pose(q=euler2quat(0, -np.pi / 2, 0)), device=self.device)
        self.grasp_marker.set_pose(grasp * to_marker)

    # ------------------------------------------------------------------ queries
    def grasp_pose(self) -> Pose:
        """The TCP pose that grasps the handle, per env, in the world frame."""
        return grasp_pose_world(self.cup.pose, self.cup_spec)


def _uniform(n: int, bounds: tuple[float, float]) -> torch.Tensor:
    low, high = bounds
    return torch.rand(n) * (high - low) + low
