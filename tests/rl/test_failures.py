"""Failed episodes counted by the task they failed in, and why a timeout ran out of steps."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch

from ms_rcgrasp.rl.evaluation import _episode, _make
from ms_rcgrasp.rl.failures import TIMEOUT_KINDS, TimeoutWatch, failures_by_task, timeouts_by_task
from ms_rcgrasp.seeds import EVALUATION

LIMITS = torch.tensor([[-2.0, 2.0]] * 6 + [[0.0, 0.04]] * 2)


def _env(qpos: list[float], tcp=(0.0, 0.0, 0.3)) -> SimpleNamespace:
    """The few attributes of a ManiSkill env the watch reads: the arm's joints and the TCP."""
    robot = SimpleNamespace(get_qpos=lambda: torch.tensor([qpos + [0.02, 0.02]]), get_qlimits=lambda: LIMITS[None])
    agent = SimpleNamespace(arm_joint_names=[f"joint{i}" for i in range(1, 7)], robot=robot,
                            tcp_pose=SimpleNamespace(p=torch.tensor([tcp])))
    return SimpleNamespace(unwrapped=SimpleNamespace(agent=agent))


def _watched(env, steps: int = 20) -> TimeoutWatch:
    watch = TimeoutWatch()
    for _ in range(steps):
        watch.observe(env)
    return watch


def test_a_joint_commanded_into_its_limit_is_a_joint_limit_timeout():
    env = _env([0.0, 1.99, 0.0, 0.0, 0.0, 0.0])
    pushing = np.array([0, 0.3, 0, 0, 0, 0, -1.0])
    assert _watched(env).kind(env, pushing) == "joint_limit"
    assert _watched(env).kind(env, -pushing) == "stalled", "commanded away from the limit, the arm is just at rest"


def test_a_tcp_at_rest_is_stalled_and_one_that_moved_is_moving():
    env, watch = _env([0.0] * 6), TimeoutWatch()
    assert _watched(env).kind(env, np.zeros(7)) == "stalled"
    for x in np.linspace(0.0, 0.05, 20):
        watch.observe(_env([0.0] * 6, tcp=(x, 0.0, 0.3)))
    assert watch.kind(env, np.zeros(7)) == "moving"
    assert _watched(env, steps=5).kind(env, np.zeros(7)) == "moving", "too few steps to call it at rest"


def test_an_episode_that_runs_out_of_steps_says_why():
    env = _make(None, "RCGrasp-FaceGraspDirection-v1", {"max_episode_steps": 25})
    try:
        still = _episode(env, lambda obs, task, start: np.zeros(7, np.float32), EVALUATION.seed(0))
        turning = np.zeros(7, np.float32)
        turning[0] = 1.0
        moving = _episode(env, lambda obs, task, start: turning, EVALUATION.seed(1))
    finally:
        env.close()
    assert (still["outcome"], still["timeout_kind"]) == ("timeout", "stalled")
    assert (moving["outcome"], moving["timeout_kind"]) == ("timeout", "moving")
    assert {still["timeout_kind"], moving["timeout_kind"]} <= set(TIMEOUT_KINDS)


def test_failures_are_counted_by_the_task_they_happened_in():
    records = [dict(success=True, failed_in=None, outcome="success"),
               dict(success=False, failed_in=2, outcome="collided_target"),
               dict(success=False, failed_in=1, outcome="timeout", timeout_kind="joint_limit"),
               dict(success=False, failed_in=2, outcome="collided_target"),
               dict(success=False, failed_in=1, outcome="timeout", timeout_kind="stalled"),
               dict(success=False, failed_in=3, outcome="dropped")]
    assert failures_by_task(records) == {"1": {"timeout": 2}, "2": {"collided_target": 2}, "3": {"dropped": 1}}
    assert timeouts_by_task(records) == {"1": {"joint_limit": 1, "stalled": 1}}
