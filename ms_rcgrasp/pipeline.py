"""The main job until the learning pipeline lands: expert grasps and a recorded demonstration set.

`rcgrasp run` renders the workspace, drives `RCGrasp-Grasp-v1` with the privileged IK expert over
seeded episodes (success and the step at which each task completed: what the learned pipeline will
later be measured by), then records demonstrations the way the paper did, through the teleop
client and the scripted operator over Zenoh, into `demos/`. It writes `summary.json`, `scene.png`
and `grasp.png` (the end of the first episode) to the output folder. No learning happens here yet.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from .render import render_scene, save_frame
from .scripted import run_expert_episode
from .teleop.demos import format_summary, record_demos
from .tasks import CHAINED_ENV_ID


def run_pipeline(out: str | Path, episodes: int = 5, demos: int = 5, seed: int = 0) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"[rcgrasp run] rendering the workspace -> {out / 'scene.png'}", flush=True)
    render_scene(out / "scene.png", seed=seed)
    env = gym.make(CHAINED_ENV_ID, obs_mode="state", control_mode="pd_joint_vel", render_mode="rgb_array",
                   render_backend="cpu")
    rows = []
    try:
        for i in range(episodes):
            t0 = time.perf_counter()
            row = _episode(env, seed + i, snapshot=out / "grasp.png" if i == 0 else None)
            row["wall_s"] = round(time.perf_counter() - t0, 3)
            rows.append(row)
            print(f"[rcgrasp run] episode {i + 1}/{episodes} seed {seed + i}: "
                  f"{'success' if row['success'] else 'FAILED'} in {row['steps']} steps, "
                  f"tasks completed at steps {row['task_completion_step']}", flush=True)
    finally:
        env.close()
    summary = dict(
        env=CHAINED_ENV_ID,
        policy="scripted IK expert (privileged state; no learning)",
        episodes=rows,
        success_rate=float(np.mean([r["success"] for r in rows])),
        mean_steps=float(np.mean([r["steps"] for r in rows])),
    )
    if demos > 0:
        print(f"[rcgrasp run] recording {demos} demonstrations (teleop client + scripted operator over Zenoh) "
              f"-> {out / 'demos'}", flush=True)
        summary["demos"] = record_demos(out / "demos", episodes=demos, seed=seed, endpoint=free_local_endpoint())
        print(format_summary(summary["demos"]), flush=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"[rcgrasp run] success {summary['success_rate']:.0%}, mean {summary['mean_steps']:.1f} steps per episode; "
          f"wrote {out / 'summary.json'}")
    return summary


def free_local_endpoint() -> str:
    """A loopback endpoint on a free port, so `rcgrasp run` never collides with a running client."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def _episode(env, seed: int, snapshot: Path | None) -> dict:
    result = run_expert_episode(env, seed)
    if snapshot is not None:
        save_frame(env.render(), snapshot)
    info = result["info"]
    return dict(
        seed=seed,
        success=result["success"],
        steps=result["steps"],
        task_completion_step=info["task_completion_step"][0].tolist(),
        task_return=[round(x, 4) for x in info["task_return"][0].tolist()],
    )
