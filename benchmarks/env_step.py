"""Env step rate of our four envs against ManiSkill's PickCube-v1, side by side in one process.

Each env steps with uniformly random `pd_joint_vel` actions on the CPU backend and resets when
an episode ends. Step time and reset time are clocked separately (resets of Tasks 2 and 3 solve IK
for their scripted starts, a cost PickCube has no counterpart for); the headline ratio compares
step rates. Measurements interleave the envs in rounds so that machine noise hits all of them alike.

    python benchmarks/env_step.py [--steps 1500] [--rounds 3]      (or: rcgrasp bench env)

writes benchmarks/results/env_step.json; the README's table quotes it.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import gymnasium as gym
import mani_skill.envs  # noqa: F401
import torch

import ms_rcgrasp  # noqa: F401
from ms_rcgrasp.tasks import CHAINED_ENV_ID, TASK_ENV_IDS

REFERENCE = "PickCube-v1"
OURS = [*TASK_ENV_IDS.values(), CHAINED_ENV_ID]
RESULT = Path(__file__).resolve().parent / "results" / "env_step.json"


def make(env_id: str, obs_mode: str):
    return gym.make(env_id, obs_mode=obs_mode, control_mode="pd_joint_vel", render_backend="cpu", reward_mode="dense")


class PhysicsClock:
    """Times ManiSkill's `_step_action` (controller + physics substeps) inside each env step, so
    the rest of the step (evaluate, observations, rewards: the task code) can be told apart."""

    def __init__(self, env):
        self.seconds = 0.0
        base = env.unwrapped
        inner = base._step_action

        def timed(action):
            t0 = time.perf_counter()
            out = inner(action)
            self.seconds += time.perf_counter() - t0
            return out

        base._step_action = timed


def clock(env, physics: PhysicsClock, steps: int, seed: int) -> tuple[float, float, float, int]:
    """(seconds stepping, of which physics, seconds resetting, resets) over `steps` random actions."""
    torch.manual_seed(seed)
    env.reset(seed=seed)
    step_s = reset_s = 0.0
    resets = 0
    physics_start = physics.seconds
    for _ in range(steps):
        action = env.action_space.sample()
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        step_s += time.perf_counter() - t0
        if bool(terminated.any() or truncated.any()):
            t0 = time.perf_counter()
            env.reset()
            reset_s += time.perf_counter() - t0
            resets += 1
    return step_s, physics.seconds - physics_start, reset_s, resets


def measure(env_ids: list[str], obs_mode: str, steps: int, rounds: int) -> dict[str, dict]:
    envs = {env_id: make(env_id, obs_mode) for env_id in env_ids}
    clocks = {env_id: PhysicsClock(env) for env_id, env in envs.items()}
    totals = {env_id: [0.0, 0.0, 0.0, 0, 0] for env_id in env_ids}
    try:
        for r in range(rounds):
            for env_id, env in envs.items():
                step_s, physics_s, reset_s, resets = clock(env, clocks[env_id], steps, seed=r)
                t = totals[env_id]
                t[0] += step_s
                t[1] += physics_s
                t[2] += reset_s
                t[3] += resets
                t[4] += steps
                print(f"  round {r + 1}/{rounds} {env_id:<32} {steps / step_s:8.1f} steps/s", flush=True)
    finally:
        for env in envs.values():
            env.close()
    return {
        env_id: dict(steps_per_s=n / s, steps_per_s_with_resets=n / (s + rs), reset_ms=1000 * rs / max(k, 1),
                     resets=k, physics_ms=1000 * ps / n, task_code_ms=1000 * (s - ps) / n,
                     task_code_share=(s - ps) / s)
        for env_id, (s, ps, rs, k, n) in totals.items()
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500, help="steps per env per round (state mode)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--pointcloud-steps", type=int, default=150)
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    print(f"state mode: {args.rounds} rounds x {args.steps} steps per env")
    state = measure([REFERENCE, *OURS], "state", args.steps, args.rounds)
    print(f"pointcloud mode: 1 round x {args.pointcloud_steps} steps")
    cloud = measure([REFERENCE, CHAINED_ENV_ID], "pointcloud", args.pointcloud_steps, 1)

    reference = state[REFERENCE]["steps_per_s"]
    ratios = {env_id: state[env_id]["steps_per_s"] / reference for env_id in OURS}
    slowest = min(ratios, key=ratios.get)
    result = dict(
        ratio=ratios[slowest],
        slowest_env=slowest,
        ratios=ratios,
        reference=REFERENCE,
        state=state,
        pointcloud=cloud,
        pointcloud_ratio=cloud[CHAINED_ENV_ID]["steps_per_s"] / cloud[REFERENCE]["steps_per_s"],
        config=dict(steps=args.steps, rounds=args.rounds, control_mode="pd_joint_vel", sim_backend="physx_cpu",
                    torch_threads=1),
        machine=dict(platform=platform.platform(), processor=platform.processor() or platform.machine()),
    )
    print()
    print(f"{'env':<32} {'steps/s':>9} {'x ' + REFERENCE:>14} {'physics ms':>11} {'task ms':>8} {'reset ms':>9}")
    for env_id in [REFERENCE, *OURS]:
        s = state[env_id]
        ratio = s["steps_per_s"] / reference
        print(f"{env_id:<32} {s['steps_per_s']:9.1f} {ratio:14.2f} {s['physics_ms']:11.3f} {s['task_code_ms']:8.3f} "
              f"{s['reset_ms']:9.2f}")
    print(f"pointcloud: {CHAINED_ENV_ID} {cloud[CHAINED_ENV_ID]['steps_per_s']:.1f} steps/s, "
          f"{REFERENCE} {cloud[REFERENCE]['steps_per_s']:.1f} steps/s")
    print(f"headline ratio (slowest of ours / {REFERENCE}): {result['ratio']:.2f} ({slowest})")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
