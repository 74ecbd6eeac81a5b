"""Env step rate of our four envs against ManiSkill's PickCube-v1, side by side in one process.

Each env steps with uniformly random `pd_joint_vel` actions on the CPU backend. Two figures per
env and round: the step rate alone (resets clocked apart: those of Tasks 2 and 3 solve IK for
their scripted starts, a cost PickCube has no counterpart for), and what training pays, episodes
of a fixed length (`--episode-steps`, 100) with their resets included. Rounds interleave the envs
so that machine noise hits all of them alike, and each round's ratios are against PickCube in
the same round; the headline is the median over rounds of the slowest env's ratio, with the
spread beside it. Last, the cost of a set of cups: the chained env on the default cup against the
same env drawing each episode's mug from the family's training split (`cup="train"`, a scene
rebuilt at every reset), in alternating fixed-length episodes.

    python benchmarks/env_step.py [--steps 1500] [--rounds 5] [--episodes 10]   (or: rcgrasp bench env)

writes benchmarks/results/env_step.json; the README's table quotes it.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import gymnasium as gym
import mani_skill.envs  # noqa: F401
import torch

import ms_rcgrasp  # noqa: F401
from ms_rcgrasp.results import write_results
from ms_rcgrasp.tasks import CHAINED_ENV_ID, TASK_ENV_IDS

REFERENCE = "PickCube-v1"
OURS = [*TASK_ENV_IDS.values(), CHAINED_ENV_ID]
RESULT = Path(__file__).resolve().parent / "results" / "env_step.json"


def make(env_id: str, obs_mode: str, **kwargs):
    return gym.make(env_id, obs_mode=obs_mode, control_mode="pd_joint_vel", render_backend="cpu", reward_mode="dense",
                    **kwargs)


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


def episodes(env, steps: int, count: int, seed: int) -> float:
    """Seconds for `count` episodes of `steps` random steps each, every reset included."""
    torch.manual_seed(seed)
    t0 = time.perf_counter()
    for k in range(count):
        env.reset(seed=seed * 1000 + k)
        for _ in range(steps):
            env.step(env.action_space.sample())
    return time.perf_counter() - t0


def measure(env_ids: list[str], obs_mode: str, steps: int, rounds: int, episode_steps: int = 0,
            episode_count: int = 0) -> dict[str, dict]:
    """Per env: totals over the rounds, and each round's step rate (and fixed-length episode rate)."""
    envs = {env_id: make(env_id, obs_mode) for env_id in env_ids}
    clocks = {env_id: PhysicsClock(env) for env_id, env in envs.items()}
    totals = {env_id: [0.0, 0.0, 0.0, 0, 0] for env_id in env_ids}
    per_round = {env_id: dict(steps_per_s=[], episode_steps_per_s=[]) for env_id in env_ids}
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
                per_round[env_id]["steps_per_s"].append(steps / step_s)
                line = f"  round {r + 1}/{rounds} {env_id:<32} {steps / step_s:8.1f} steps/s"
                if episode_count:
                    rate = episode_steps * episode_count / episodes(env, episode_steps, episode_count, seed=r + 1)
                    per_round[env_id]["episode_steps_per_s"].append(rate)
                    line += f"   {rate:8.1f} steps/s in {episode_steps}-step episodes"
                print(line, flush=True)
    finally:
        for env in envs.values():
            env.close()
    return {
        env_id: dict(steps_per_s=n / s, steps_per_s_with_resets=n / (s + rs), reset_ms=1000 * rs / max(k, 1),
                     resets=k, physics_ms=1000 * ps / n, task_code_ms=1000 * (s - ps) / n,
                     task_code_share=(s - ps) / s, rounds=per_round[env_id])
        for env_id, (s, ps, rs, k, n) in totals.items()
    }


def cup_set_cost(episode_steps: int, rounds: int) -> dict:
    """Reset time and steps/s in `episode_steps`-step episodes, default cup against the training set."""
    envs = {cup: make(CHAINED_ENV_ID, "state", cup=cup) for cup in ("default", "train")}
    resets = {cup: [] for cup in envs}
    rates = {cup: [] for cup in envs}
    try:
        for r in range(rounds):
            for cup, env in envs.items():
                t0 = time.perf_counter()
                env.reset(seed=7000 + r)
                reset_s = time.perf_counter() - t0
                for _ in range(episode_steps):
                    env.step(env.action_space.sample())
                resets[cup].append(1000 * reset_s)
                rates[cup].append(episode_steps / (time.perf_counter() - t0))
    finally:
        for env in envs.values():
            env.close()
    figures = {cup: dict(reset_ms=statistics.median(resets[cup]), episode_steps_per_s=statistics.median(rates[cup]))
               for cup in envs}
    return dict(figures, episode_steps=episode_steps, rounds=rounds,
                episode_rate_ratio=figures["train"]["episode_steps_per_s"] / figures["default"]["episode_steps_per_s"])


def round_ratios(state: dict, key: str) -> dict[str, list[float]]:
    """Each of our envs' rate over PickCube's in the same round."""
    reference = state[REFERENCE]["rounds"][key]
    return {env_id: [ours / ref for ours, ref in zip(state[env_id]["rounds"][key], reference)] for env_id in OURS}


def spread(values: list[float]) -> dict:
    return dict(median=statistics.median(values), min=min(values), max=max(values), rounds=len(values))


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500, help="steps per env per round (state mode)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=10, help="fixed-length episodes per env per round")
    parser.add_argument("--episode-steps", type=int, default=100)
    parser.add_argument("--pointcloud-steps", type=int, default=150)
    parser.add_argument("--quick", action="store_true", help="a short run of every measurement (tests)")
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args(argv)
    if args.quick:
        args.steps, args.rounds, args.episodes, args.episode_steps, args.pointcloud_steps = 60, 2, 1, 20, 10
    torch.set_num_threads(1)

    print(f"state mode: {args.rounds} rounds x ({args.steps} steps + {args.episodes} episodes of "
          f"{args.episode_steps} steps) per env")
    state = measure([REFERENCE, *OURS], "state", args.steps, args.rounds, args.episode_steps, args.episodes)
    print(f"pointcloud mode: 1 round x {args.pointcloud_steps} steps")
    cloud = measure([REFERENCE, CHAINED_ENV_ID], "pointcloud", args.pointcloud_steps, 1)
    print(f"a set of cups: {args.rounds * args.episodes} episodes of {args.episode_steps} steps, default cup and cup=train")
    cups = cup_set_cost(args.episode_steps, args.rounds * args.episodes)

    step_ratios = {env_id: spread(r) for env_id, r in round_ratios(state, "steps_per_s").items()}
    episode_ratios = {env_id: spread(r) for env_id, r in round_ratios(state, "episode_steps_per_s").items()}
    slowest = min(step_ratios, key=lambda e: step_ratios[e]["median"])
    slowest_episodes = min(episode_ratios, key=lambda e: episode_ratios[e]["median"])
    result = dict(
        ratio=step_ratios[slowest]["median"],
        ratio_spread=step_ratios[slowest],
        slowest_env=slowest,
        episode_ratio=episode_ratios[slowest_episodes]["median"],
        episode_ratio_spread=episode_ratios[slowest_episodes],
        slowest_env_in_episodes=slowest_episodes,
        ratios={env_id: r["median"] for env_id, r in step_ratios.items()},
        ratio_spreads=step_ratios,
        episode_ratios=episode_ratios,
        reference=REFERENCE,
        state=state,
        pointcloud=cloud,
        pointcloud_ratio=cloud[CHAINED_ENV_ID]["steps_per_s"] / cloud[REFERENCE]["steps_per_s"],
        cup_set=cups,
        config=dict(steps=args.steps, rounds=args.rounds, episodes=args.episodes, episode_steps=args.episode_steps,
                    control_mode="pd_joint_vel", sim_backend="physx_cpu", torch_threads=1),
        machine=dict(platform=platform.platform(), processor=platform.processor() or platform.machine()),
    )
    print()
    print(f"{'env':<32} {'steps/s':>9} {'x ' + REFERENCE + ' (median, range)':>32} {'in episodes':>22} "
          f"{'physics ms':>11} {'task ms':>8} {'reset ms':>9}")
    for env_id in [REFERENCE, *OURS]:
        s = state[env_id]
        r = step_ratios.get(env_id, dict(median=1.0, min=1.0, max=1.0))
        e = episode_ratios.get(env_id, dict(median=1.0, min=1.0, max=1.0))
        print(f"{env_id:<32} {s['steps_per_s']:9.1f} {r['median']:14.2f} ({r['min']:.2f}-{r['max']:.2f})"
              f"{e['median']:14.2f} ({e['min']:.2f}-{e['max']:.2f}) {s['physics_ms']:11.3f} {s['task_code_ms']:8.3f} "
              f"{s['reset_ms']:9.2f}")
    print(f"pointcloud: {CHAINED_ENV_ID} {cloud[CHAINED_ENV_ID]['steps_per_s']:.1f} steps/s, "
          f"{REFERENCE} {cloud[REFERENCE]['steps_per_s']:.1f} steps/s")
    print(f"cup=train: {cups['train']['reset_ms']:.0f} ms a reset (default cup {cups['default']['reset_ms']:.0f} ms), "
          f"{cups['episode_rate_ratio']:.2f}x the default cup's steps/s in {args.episode_steps}-step episodes")
    print(f"headline ratio (slowest of ours / {REFERENCE}, median of {args.rounds} rounds): {result['ratio']:.2f} "
          f"({slowest}, range {result['ratio_spread']['min']:.2f}-{result['ratio_spread']['max']:.2f}); in "
          f"{args.episode_steps}-step episodes with resets: {result['episode_ratio']:.2f} ({slowest_episodes})")
    write_results(args.out, result)
    return result


if __name__ == "__main__":
    main()
