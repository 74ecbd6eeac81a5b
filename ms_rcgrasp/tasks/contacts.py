"""Contact forces between the robot's links and the cup or the rest of the scene, once per step.

The tasks' collision terms need, every step, whether any arm link touches the cup or the
environment. ManiSkill's `get_pairwise_contact_forces` answers one pair per call and re-reads the
whole contact list each time on the CPU backend (about 60 us a call, 20 pairs a step); on the CPU we
therefore read PhysX's contact list once and classify it, and on the GPU we use ManiSkill's
batched pairwise queries, which are what that backend is built for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.link import Link


@dataclass
class ContactForces:
    """Largest contact force (N) on each monitored robot link, [B, n_links], and the net force
    vector the cup exerts on each finger, [B, 2, 3] (what `RCGraspArm.grasp_test` judges)."""

    with_cup: torch.Tensor
    with_env: torch.Tensor
    fingers_cup: torch.Tensor


class ContactMonitor:
    def __init__(self, scene: ManiSkillScene, links: list[Link], fingers: tuple[Link, Link], cup: Actor,
                 env_actors: list[Actor], timestep: float):
        self.scene = scene
        self.links = links
        self.fingers = fingers
        self.cup = cup
        self.env_actors = env_actors
        self.timestep = timestep
        if not scene.gpu_sim_enabled:
            self._link_index = {link._objs[0].entity: i for i, link in enumerate(links)}
            self._cup_entity = cup._objs[0]
            self._env_entities = {actor._objs[0] for actor in env_actors}
            self._finger_index = {finger._objs[0].entity: i for i, finger in enumerate(fingers)}

    def measure(self) -> ContactForces:
        return self._measure_gpu() if self.scene.gpu_sim_enabled else self._measure_cpu()

    def _measure_cpu(self) -> ContactForces:
        n = len(self.links)
        with_cup, with_env = np.zeros(n, dtype=np.float32), np.zeros(n, dtype=np.float32)
        fingers = np.zeros((2, 3), dtype=np.float32)
        for contact in self.scene.px.get_contacts():
            a, b = contact.bodies[0].entity, contact.bodies[1].entity
            link, other, sign = self._link_index.get(a), b, 1.0
            if link is None:
                link, other, sign = self._link_index.get(b), a, -1.0
                if link is None:
                    continue
            if other == self._cup_entity:
                target = with_cup
            elif other in self._env_entities:
                target = with_env
            else:
                continue
            if not contact.points:
                continue
            # same sign convention as ManiSkill's pairwise query: the force on the link's body
            force = sign * np.sum([p.impulse for p in contact.points], axis=0) / self.timestep
            target[link] = max(target[link], float(np.linalg.norm(force)))
            finger = self._finger_index.get(a if sign > 0 else b)
            if finger is not None and target is with_cup:
                fingers[finger] += force
        device = self.scene.device
        return ContactForces(torch.as_tensor(with_cup, device=device)[None], torch.as_tensor(with_env, device=device)[None],
                             torch.as_tensor(fingers, device=device)[None])

    def _measure_gpu(self) -> ContactForces:
        def force(link, actor):
            return torch.linalg.norm(self.scene.get_pairwise_contact_forces(link, actor), dim=-1)

        with_cup = torch.stack([force(link, self.cup) for link in self.links], dim=1)
        with_env = torch.stack(
            [torch.stack([force(link, actor) for actor in self.env_actors], dim=0).amax(0) for link in self.links],
            dim=1,
        )
        fingers = torch.stack([self.scene.get_pairwise_contact_forces(f, self.cup) for f in self.fingers], dim=1)
        return ContactForces(with_cup, with_env, fingers)
