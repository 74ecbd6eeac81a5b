"""Seeded evaluation of learned policies, optionally with a video.

Deterministic actions (the Gaussian's mean), each task's policy acting while the env's task index
says so (or the single policy of a baseline), on the seeds of a named range (`seeds.py`): the
*evaluation* range judges runs while presets are tuned, the *test* range only the final benchmark
rows, so every run is judged on the same episodes: the chained env for `rcgrasp eval`, a single
task's env for `rcgrasp learn-task --eval-episodes` (the 100-episode success window of training is too
noisy to rank two runs by). After each success of an env that ends with Task 3 the hold test
(`ms_rcgrasp.hold`) lifts the cup: `hold_rate` is the share of successes that carried it, and
`hold_placement` how far off the held and the dropped grasps closed (mean absolute offsets),
`hold_offsets` on which side (signed medians), `task3_handover` how fast and where Task 3 took
the hand over; `records=True` keeps each episode's record beside the summary;
`dropped_seeds` the successes it did not carry; `by_cup` the counts per shape drawn
(`evaluation_summary.py`);
`timeouts_by_task` why the timeouts ran out of steps (`failures.py`). The
video uses ManiSkill's own `RecordEpisode`. `evaluate_expert` scores the privileged IK expert
(`ms_rcgrasp.scripted`) on the same episodes: the reference a learned policy is read against.
"""

from __future__ import annotations

import multiprocessing as mp
from pathlib import Path
from typing import Callable

import gymnasium as gym
import numpy as np
import torch

from ..hold import HoldTest, grasp_placement, lift_and_check
from ..scripted import IKExpert
from ..seeds import EVALUATION, SeedRange
from ..tasks import CHAINED_ENV_ID
from ..tasks.grasp_env import TASK_FAILURES
from ..tasks.task_envs import with_time_limit
from .evaluation_summary import summarize
from .failures import TimeoutWatch
from .policy import RecurrentPolicy


def _outcome(info: dict) -> str:
    if bool(info["success"]):
        return "success"
    if bool(info["fail"]):  # the flags are raised in any task; only the running task's failures end it
        return next(k for k in TASK_FAILURES[int(info["task"])] if bool(info[k]))
    return "timeout"


def _make(video_dir: Path | None, env_id: str, env_kwargs: dict):
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper
    from mani_skill.utils.wrappers.record import RecordEpisode

    env = gym.make(env_id, obs_mode="state", control_mode="pd_joint_vel", render_backend="cpu",
                   render_mode="rgb_array" if video_dir else None, **with_time_limit(env_kwargs))
    if video_dir is not None:
        env = RecordEpisode(env, output_dir=str(video_dir), save_trajectory=False, save_video=True,
                            video_fps=20, info_on_video=False)
    return CPUGymWrapper(env)


Actor = Callable[[np.ndarray, int, bool], np.ndarray]
"""(observation, the task it serves, whether it starts that task's episode) -> action"""


def _episode(env, act: Actor, seed: int, single_policy: bool = False, hold: HoldTest | None = None) -> dict:
    """One seeded episode of `act`: the bookkeeping the learned policies and the expert share.
    With `hold`, a success of an env that ends with Task 3 is followed by the hold test."""
    obs, info = env.reset(seed=seed)
    task = 1 if single_policy else int(info["next_task"])
    start, steps, completed, unestimated = True, 0, 0, 0
    perceived = "target_estimated" in info  # `target_source="perceived"`: count what the policy saw
    started_unestimated = perceived and not bool(info["target_estimated"])
    watch, handovers, cup_at_start = TimeoutWatch(), {}, _cup_position(env)
    while True:
        action = act(obs, task, start)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        watch.observe(env)
        unestimated += int(perceived and not bool(info["target_estimated"]))
        next_task = 1 if single_policy else int(info["next_task"])
        completed += int(bool(info.get("task_success", False)))
        if terminated or truncated:
            sequence = env.unwrapped.task_sequence
            result = dict(success=bool(info["success"]), steps=steps, tasks_completed=completed, outcome=_outcome(info),
                          seed=seed, cup=env.unwrapped.cup_spec.name, task_steps=_task_steps(info),
                          failed_in=None if info["success"] else sequence[min(completed, len(sequence) - 1)],
                          handovers=handovers, cup_shift_mm=_cup_shift_mm(env, cup_at_start))
            if result["outcome"] == "timeout":
                result["timeout_kind"] = watch.kind(env, action)
            if perceived:
                result.update(unestimated_steps=unestimated, started_unestimated=started_unestimated)
            if hold is not None and result["success"] and sequence[-1] == 3:
                result["hold"] = lift_and_check(env, hold)
            return result
        if next_task != task:
            handovers[str(next_task)], cup_at_start = _handover(env, info), _cup_position(env)
        start, task = next_task != task, next_task


def _handover(env, info: dict) -> dict[str, float]:
    """How the hand was handed to the next task: its TCP speed (m/s) and where it stood against
    the grasp frame (`grasp_placement`), so a drop can be read against the handover before it."""
    placement = {k: round(v, 2) for k, v in grasp_placement(env.unwrapped).items()}
    return dict(tcp_speed=round(float(np.asarray(info["tcp_speed"])), 4), **placement)


def _cup_position(env) -> np.ndarray:
    return env.unwrapped.cup.pose.p[0].cpu().numpy().astype(np.float64)


def _cup_shift_mm(env, before: np.ndarray) -> float:
    """How far (mm) the cup moved during the task the episode ended in, before any lift: a hand
    that pushes the handle while its fingers close moves the grasp it is judged against."""
    return round(1000 * float(np.linalg.norm(_cup_position(env) - before)), 2)


def _task_steps(info: dict) -> list[int]:
    """Steps each completed task of the episode took (its completion step less the previous one's):
    where a chain's length goes, which one success count cannot say."""
    done = [int(c) for c in np.asarray(info.get("task_completion_step", [[]])).reshape(-1) if c >= 0]
    return np.diff([0, *done]).astype(int).tolist()


def policy_actor(policies: dict[int, RecurrentPolicy]) -> Actor:
    """Deterministic actions of each task's policy, its LSTM state fresh for this episode."""
    states = {t: p.initial_state(1) for t, p in policies.items()}

    @torch.no_grad()
    def act(obs: np.ndarray, task: int, start: bool) -> np.ndarray:
        action, _, _, states[task] = policies[task].act(torch.as_tensor(obs, dtype=torch.float32)[None],
                                                        torch.tensor([start]), states[task], deterministic=True)
        return action[0].clamp(-1, 1).numpy()
    return act


class SeededEvaluation:
    """One env kept for repeated evaluations of changing policies (the orchestrator's periodic
    deterministic evaluation: a new env per call costs about a second of gym.make), and moved to
    another env only when asked (`retarget`).

    With `processes` > 1, helper processes with an env each (`EvaluationProcess`) play a fixed
    round-robin share of the seeds beside this one, so the cores of paused workers are used and
    the records never depend on timing. They can differ from one process's in the last digits: a
    CPU PhysX scene carries solver state from one episode into the next (docs/learning.md)."""

    def __init__(self, env_id: str = CHAINED_ENV_ID, env_kwargs: dict | None = None, processes: int = 1):
        if processes < 1:
            raise ValueError(f"an evaluation needs processes >= 1, got {processes}")
        self.env_id, self.env_kwargs = env_id, dict(env_kwargs or {})
        self.helpers = [EvaluationProcess() for _ in range(processes - 1)]
        self.env = _make(None, env_id, self.env_kwargs)

    def retarget(self, env_id: str, env_kwargs: dict) -> None:
        """Evaluate on another env from now on (its helpers rebuild theirs with the next episodes)."""
        if (env_id, dict(env_kwargs)) != (self.env_id, self.env_kwargs):
            self.env.close()
            self.env_id, self.env_kwargs = env_id, dict(env_kwargs)
            self.env = _make(None, env_id, self.env_kwargs)

    def __call__(self, policies: dict[int, RecurrentPolicy], episodes: int, single_policy: bool = False,
                 seeds: SeedRange = EVALUATION, first: int = 0, hold: HoldTest | None = HoldTest(),
                 demo_mean_steps: float = 0.0, records: bool = False) -> dict:
        """The summary of the seeded episodes; with `records`, each episode's own record too (in
        seed order, under "records")."""
        for policy in policies.values():
            policy.eval()
        order = [seeds.seed(first + i) for i in range(episodes)]
        shares = [order[k::len(self.helpers) + 1] for k in range(len(self.helpers) + 1)]
        context = (self.env_id, self.env_kwargs, single_policy, hold)
        try:
            for helper, share in zip(self.helpers, shares[1:]):
                helper.submit(policies, share, context)
            played = {seed: _episode(self.env, policy_actor(policies), seed, single_policy, hold) for seed in shares[0]}
            for helper in self.helpers:
                played.update(helper.collect(block=True))
        except BaseException:
            for helper in self.helpers:  # nothing of this evaluation may reach the next one
                helper.drain()
            raise
        results = [played[seed] for seed in order]
        return summarize(results, self.env_id, demo_mean_steps, seeds, first) | {
            "thresholds": self.env_kwargs.get("thresholds", {})} | ({"records": results} if records else {})

    def close(self) -> None:
        for helper in self.helpers:
            helper.close()
        self.env.close()


class EvaluationProcess:
    """A helper process of `SeededEvaluation`: it plays the seeds it is sent, with the policies
    (their configs and weights, over a local pipe: nothing leaves the machine) and env sent before
    them, and answers each with the episode's record. It starts when created and says "ready"
    once its imports are done; what is sent before then waits in the pipe."""

    def __init__(self):
        context = mp.get_context("spawn")  # no fork of a parent holding a PhysX scene and torch threads
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_serve_episodes, args=(child,), daemon=True, name="rcgrasp-evaluation")
        self.process.start()
        child.close()
        self.ready, self.in_flight, self.played = False, 0, 0

    def submit(self, policies: dict[int, RecurrentPolicy], seeds: list[int], context: tuple) -> None:
        """Send the policies and env (`context`: env id, kwargs, single policy, hold test), then the seeds."""
        weights = {t: (p.config, {k: v.detach().cpu() for k, v in p.state_dict().items()}) for t, p in policies.items()}
        try:
            self.conn.send(("policies", weights, *context))
            for seed in seeds:
                self.conn.send(("episode", seed))
        except OSError:  # a broken pipe: the process is gone
            raise self._ended(len(seeds)) from None
        self.in_flight += len(seeds)

    def _ended(self, unplayed: int) -> RuntimeError:
        self.process.join(timeout=1)
        return RuntimeError(f"the evaluation process ended (exit code {self.process.exitcode}) with {unplayed} "
                            "episodes unplayed")

    def collect(self, block: bool) -> dict[int, dict]:
        """Records that have arrived, by seed; with `block`, wait for every one in flight."""
        records = {}
        while (block and self.in_flight) or self.conn.poll():
            try:
                kind, value = self.conn.recv()
            except (EOFError, OSError):
                raise self._ended(self.in_flight) from None
            if kind == "error":
                seed, reason = value
                self.in_flight -= seed is not None
                raise RuntimeError(f"the evaluation process failed: {reason}")
            if kind == "ready":
                self.ready = True
            else:
                records[value["seed"]] = value
                self.in_flight, self.played = self.in_flight - 1, self.played + 1
        return records

    def drain(self) -> None:
        """Wait out the seeds in flight, dropping their records (an evaluation that failed)."""
        while self.in_flight and self.process.is_alive():
            try:
                self.collect(block=True)
            except RuntimeError:
                pass

    def close(self) -> None:
        try:
            self.conn.send(None)
        except OSError:  # already gone
            pass
        self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.terminate()
        self.conn.close()


def _serve_episodes(conn) -> None:
    """`EvaluationProcess`'s loop, until None: one torch thread beside the parent's."""
    torch.set_num_threads(1)
    env, target, policies, single_policy, hold = None, None, {}, False, None
    conn.send(("ready", None))
    try:
        while (message := conn.recv()) is not None:
            seed = None
            try:
                if message[0] == "policies":
                    _, weights, env_id, env_kwargs, single_policy, hold = message
                    policies = {t: _policy(config, state) for t, (config, state) in weights.items()}
                    if (env_id, env_kwargs) != target:
                        if env is not None:
                            env.close()
                        env, target = _make(None, env_id, env_kwargs), (env_id, env_kwargs)
                else:
                    seed = message[1]
                    conn.send(("episode", _episode(env, policy_actor(policies), seed, single_policy, hold)))
            except Exception as exc:  # the parent raises it, with the reason
                conn.send(("error", (seed, f"{type(exc).__name__}: {exc}")))
    except EOFError:
        pass
    finally:
        if env is not None:
            env.close()


def _policy(config, state: dict) -> RecurrentPolicy:
    policy = RecurrentPolicy(config)
    policy.load_state_dict(state)
    return policy.eval()


def evaluate(policies: dict[int, RecurrentPolicy], episodes: int = 100, single_policy: bool = False,
             demo_mean_steps: float = 0.0, video_dir: str | Path | None = None, video_episodes: int = 3,
             env_id: str = CHAINED_ENV_ID, env_kwargs: dict | None = None, seeds: SeedRange = EVALUATION,
             first: int = 0, hold: HoldTest | None = HoldTest(), processes: int = 1, records: bool = False) -> dict:
    """`policies` by task (1, 2, 3; only the env's tasks are needed); `env_kwargs` as for `gym.make`
    (e.g. a run's `thresholds`); episodes `first` .. `first + episodes - 1` of the range `seeds`,
    shared among `processes` (`SeededEvaluation`); `records`: keep each episode's record."""
    env_kwargs = dict(env_kwargs or {})
    evaluation = SeededEvaluation(env_id, env_kwargs, processes)
    try:
        result = evaluation(policies, episodes, single_policy, seeds, first, hold, demo_mean_steps, records)
    finally:
        evaluation.close()
    videos = []
    if video_dir is not None:
        video_env = _make(Path(video_dir), env_id, env_kwargs)
        try:
            for i in range(min(video_episodes, episodes)):
                _episode(video_env, policy_actor(policies), seeds.seed(first + i), single_policy)
        finally:
            video_env.close()
        videos = sorted(str(p) for p in Path(video_dir).glob("*.mp4"))
    return result | {"videos": videos}


def evaluate_expert(episodes: int = 100, demo_mean_steps: float = 0.0, env_id: str = CHAINED_ENV_ID,
                    env_kwargs: dict | None = None, seeds: SeedRange = EVALUATION,
                    hold: HoldTest | None = HoldTest(), records: bool = False) -> dict:
    """`evaluate`'s figures for the privileged IK expert: it reads the true grasp pose and steers
    with the teleop client's Jacobian IK, with no learning and no demos."""
    env = _make(None, env_id, dict(env_kwargs or {}))
    try:
        expert = IKExpert(env)
        results = [_episode(env, lambda obs, task, start: expert.act(task).numpy(), seeds.seed(i), hold=hold)
                   for i in range(episodes)]
    finally:
        env.close()
    return summarize(results, env_id, demo_mean_steps, seeds, 0) | ({"records": results} if records else {})
