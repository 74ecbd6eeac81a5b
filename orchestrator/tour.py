"""A short tour of the parts: expert grasps, a recorded demo set, and Task 1 learned from it by the
distributed learner.

`rcgrasp tour` renders the workspace, drives `RCGrasp-Grasp-v1` with the privileged IK expert over
seeded episodes (success and the step at which each task completed: what the learned pipeline is
measured by), records demonstrations the way the paper did, through the teleop client and the
scripted operator over Zenoh, into `demos/`, and then trains Task 1's policy from them: a BC warm
start, then recurrent PPO on the env reward plus GAIL, with the learner in this process and two
rollout workers over Zenoh. It writes `summary.json`, `scene.png`, `grasp.png` (the end of the
first episode) and `learn/` (stats.jsonl, summary.json, learner.pt) to the output folder. The
paper's staged curriculum over all three tasks is `rcgrasp train`'s job.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from ms_rcgrasp.demos.dataset import format_summary
from ms_rcgrasp.render import render_scene, save_frame
from ms_rcgrasp.scripted import run_expert_episode
from ms_rcgrasp.tasks import CHAINED_ENV_ID
from ms_rcgrasp.teleop.record import record_demos
from ms_rcgrasp.transport import free_loopback_endpoint


def run_pipeline(out: str | Path, episodes: int = 5, demos: int = 5, seed: int = 0, learn_steps: int = 0,
                 workers: int = 2) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"[rcgrasp tour] rendering the workspace -> {out / 'scene.png'}", flush=True)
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
            print(f"[rcgrasp tour] episode {i + 1}/{episodes} seed {seed + i}: "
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
        print(f"[rcgrasp tour] recording {demos} demonstrations (teleop client + scripted operator over Zenoh) "
              f"-> {out / 'demos'}", flush=True)
        summary["demos"] = record_demos(out / "demos", episodes=demos, seed=seed, endpoint=free_loopback_endpoint())
        print(format_summary(summary["demos"]), flush=True)
        if learn_steps > 0:
            summary["learn"] = learn_task1(out, learn_steps, workers, seed)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"[rcgrasp tour] success {summary['success_rate']:.0%}, mean {summary['mean_steps']:.1f} steps per episode; "
          f"wrote {out / 'summary.json'}")
    return summary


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


def learn_task1(out: Path, steps: int, workers: int, seed: int) -> dict:
    """BC warm start + PPO on env reward and GAIL (weighted so GAIL's per-step reward does not
    swamp Task 1's progress terms) from the demos just recorded; returns the learner's summary."""
    from workers.launcher import train_distributed

    from ms_rcgrasp.rl.config import BCConfig, RewardMix, TrainConfig

    config = TrainConfig(demos=str(out / "demos"), bc=BCConfig(steps=300), mix=RewardMix(env=1.0, gail=0.05),
                         total_env_steps=steps, seed=seed)
    print(f"[rcgrasp tour] learning Task 1 from the demos: BC warm start, then PPO + GAIL for {steps} env steps "
          f"(learner here, {workers} rollout workers over Zenoh) -> {out / 'learn'}", flush=True)
    summary = train_distributed(config, workers=workers, out=out / "learn", listen=free_loopback_endpoint(),
                                run="main-job")
    print(f"[rcgrasp tour] Task 1 after {summary['env_steps']:.0f} env steps ({summary['time/env_steps_per_s']:.0f}/s): "
          f"return {summary.get('episode/return', float('nan')):.2f}, success rate "
          f"{summary.get('episode/success_rate', float('nan')):.0%} over the last {min(100, int(summary['episodes']))} "
          f"episodes", flush=True)
    return {k: v for k, v in summary.items() if not isinstance(v, dict)}
