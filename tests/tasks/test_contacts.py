"""The one-pass CPU contact reading agrees with ManiSkill's own pairwise queries."""

from __future__ import annotations

import torch

from ms_rcgrasp.scripted import IKExpert


def test_finger_forces_and_grasp_flag_match_maniskill(task_env):
    env = task_env("RCGrasp-CloseHand-v1")
    raw = env.unwrapped
    grasped_steps = 0
    for seed in range(2):
        env.reset(seed=seed)
        expert = IKExpert(env)
        for _ in range(12):
            _, _, terminated, _, info = env.step(expert.act(3))
            ours = raw.contacts.measure()
            theirs = torch.stack([raw.scene.get_pairwise_contact_forces(link, raw.cup)
                                  for link in (raw.agent.finger1_link, raw.agent.finger2_link)], dim=1)
            torch.testing.assert_close(ours.fingers_cup, theirs, atol=1e-4, rtol=1e-4)
            assert bool(info["is_grasped"][0]) == bool(raw.agent.is_grasping(raw.cup)[0])
            grasped_steps += int(info["is_grasped"][0])
            for i, link in enumerate(raw.contacts.links):
                pair = torch.linalg.norm(raw.scene.get_pairwise_contact_forces(link, raw.cup), dim=-1)
                assert float(ours.with_cup[0, i]) >= float(pair[0]) - 1e-3
            if terminated[0]:
                break
    assert grasped_steps >= 2, "the expert's grasps must be seen"
