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
    """Largest contact force (N) on each monitored robot link, [B, n_links]."""

    with_cup: torch.Tensor
    with_env: torch.Tensor


class ContactMonitor:
    def __init__(self, scene: ManiSkillScene, links: list[Link], cup: Actor, env_actors: list[Actor],
                 timestep: float):
        self.scene = scene
        self.links = links
        self.cup = cup
        self.env_actors = env_actors
        self.timestep = timestep
        if not scene.gpu_sim_enabled:
            self._link_index = {link._objs[0].entity: i for i, link in enumerate(links)}
            self._cup_entity = cup._objs[0]
            self._env_entities = {actor._objs[0] for actor in env_actors}

    def measure(self) -> ContactForces:
        return self._measure_gpu() if self.scene.gpu_sim_enabled else self._measure_cpu()

    def _measure_cpu(self) -> ContactForces:
        n = len(self.links)
        with_cup, with_env = np.zeros(n, dtype=np.float32), np.zeros(n, dtype=np.float32)
        for contact in self.scene.px.get_contacts():
            a, b = contact.bodies[0].entity, contact.bodies[1].entity
            link = self._link_index.get(a)
            other = b
            if link is None:
                link, other = self._link_index.get(b), a
                if link is None:
                    continue
            if other is self._cup_entity or other == self._cup_entity:
                target = with_cup
            elif other in self._env_entities:
                target = with_env
            else:
                continue
            impulse = np.linalg.norm(np.sum([p.impulse for p in contact.points], axis=0)) if contact.points else 0.0
            target[link] = max(target[link], impulse / self.timestep)
        device = self.scene.device
        return ContactForces(torch.as_tensor(with_cup, device=device)[None], torch.as_tensor(with_env, device=device)[None])

    def _measure_gpu(self) -> ContactForces:
        def force(link, actor):
            return torch.linalg.norm(self.scene.get_pairwise_contact_forces(link, actor), dim=-1)

        with_cup = torch.stack([force(link, self.cup) for link in self.links], dim=1)
        with_env = torch.stack(
            [torch.stack([force(link, actor) for actor in self.env_actors], dim=0).amax(0) for link in self.links],
            dim=1,
        )
        return ContactForces(with_cup, with_env)
