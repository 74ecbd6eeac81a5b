"""A demo set in ManiSkill's trajectory format (`.h5` + `.json`), through ManiSkill's own
`RecordEpisode`."""

from __future__ import annotations

import logging
from pathlib import Path

from .dataset import DemoSet

log = logging.getLogger("rcgrasp.demos")


def export_maniskill(folder: str | Path, out: str | Path) -> Path:
    """Write the set in ManiSkill's trajectory format (`.h5` + `.json`) with ManiSkill's own
    `RecordEpisode`, by replaying each episode's actions from its seed (the envs are deterministic),
    so ManiSkill's replay tool and baselines read the result. Replays that diverge are reported."""
    import gymnasium as gym
    import torch
    from mani_skill.utils.wrappers.record import RecordEpisode

    demos = DemoSet(folder)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env_id = demos.episodes[0].start["env"]
    env = RecordEpisode(gym.make(env_id, obs_mode="state", control_mode="pd_joint_vel", render_backend="cpu"),
                        output_dir=str(out), trajectory_name="rcgrasp_demos", save_video=False,
                        source_type="teleoperation", source_desc="ms_rcgrasp teleop client")
    diverged = []
    try:
        for episode in demos.episodes:
            env.reset(seed=int(episode.start["seed"]))
            info = {}
            for action in episode.array("action"):
                _, _, _, _, info = env.step(torch.as_tensor(action, dtype=torch.float32))
            if bool(info.get("success", [False])[0]) != episode.success:
                diverged.append(episode.path.name)
    finally:
        env.close()
    if diverged:
        log.warning("replay did not reproduce the recorded outcome of %s", diverged)
    return out / "rcgrasp_demos.h5"
