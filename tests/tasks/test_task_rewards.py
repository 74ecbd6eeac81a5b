"""Scripted IK motions trigger each reward term and failure flag, and reach each task's success."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ms_rcgrasp.scripted import IKExpert, run_expert_episode
from ms_rcgrasp.tasks.rewards import ANGLE_PRECISION, CENTER_LENGTH, TASK_REWARDS

from .conftest import drive, offset

SEEDS = [0, 1, 2]


def _terms(history, name):
    return np.array([float(info["reward_terms"][name][0]) for _, info in history])


@pytest.mark.parametrize("env_id,task", [("RCGrasp-FaceGraspDirection-v1", 1), ("RCGrasp-ApproachGraspPoint-v1", 2),
                                         ("RCGrasp-CloseHand-v1", 3)])
@pytest.mark.parametrize("seed", SEEDS)
def test_expert_reaches_each_tasks_success(task_env, env_id, task, seed):
    env = task_env(env_id)
    result = run_expert_episode(env, seed)
    assert result["success"] and not result["fail"]
    info = result["info"]
    success_weight = TASK_REWARDS[task]().success
    assert float(info["reward_terms"][f"task{task}/success"][0]) == pytest.approx(success_weight)


def test_task1_progress_terms_reward_approaching(task_env):
    env = task_env("RCGrasp-FaceGraspDirection-v1")
    _, start = env.reset(seed=0)
    history = drive(env, lambda e: e.goal(1), steps=150)
    end = history[-1][1]
    assert end["success"].item()
    direction, position = _terms(history, "task1/direction_progress"), _terms(history, "task1/position_progress")
    weights = TASK_REWARDS[1]()
    # potential-based: each sum telescopes to weight * (distance at reset - distance at the end)
    for terms, weight, name in ((direction, weights.direction_progress, "direction_error"),
                                (position, weights.position_progress, "pregrasp_distance")):
        expected = weight * float(start["geometry"][name][0] - end["geometry"][name][0])
        assert expected > 0 and terms.sum() == pytest.approx(expected, rel=1e-4)
    assert _terms(history, "task1/success")[:-1].max() == 0.0


def test_task1_roll_and_orientation_terms_telescope(task_env):
    """The roll term pays for aligning the closing axis (Task 1's success needs it within 15
    degrees), the orientation potential for both angles; each sums to its potential's change."""
    env = task_env("RCGrasp-FaceGraspDirection-v1",
                   reward_weights={1: {"roll_progress": 10.0, "orientation_precision": 5.0}})
    _, start = env.reset(seed=1)
    history = drive(env, lambda e: e.goal(1), steps=150)
    end = history[-1][1]
    assert end["success"].item()
    g0, g1 = ({k: float(v[0]) for k, v in info["geometry"].items()} for info in (start, end))
    roll = _terms(history, "task1/roll_progress")
    assert roll.sum() == pytest.approx(10.0 * (g0["roll_error"] - g1["roll_error"]), rel=1e-4)
    potential = lambda g: sum(1 - np.tanh(g[k] / ANGLE_PRECISION) for k in ("direction_error", "roll_error"))  # noqa: E731
    orientation = _terms(history, "task1/orientation_precision")
    assert orientation.sum() == pytest.approx(5.0 * (potential(g1) - potential(g0)), rel=1e-3)
    assert g0["roll_error"] - g1["roll_error"] > 0.05, "the expert's motion did not roll the hand: nothing was checked"


TASK_ENVS = [("RCGrasp-FaceGraspDirection-v1", 1), ("RCGrasp-ApproachGraspPoint-v1", 2), ("RCGrasp-CloseHand-v1", 3)]


@pytest.mark.parametrize("env_id,task", TASK_ENVS)
def test_step_limit_fires_the_timeout_term(task_env, env_id, task):
    env = task_env(env_id, step_limit=5)
    env.reset(seed=0)
    infos = [env.step(torch.zeros(7))[4] for _ in range(5)]
    assert [bool(i["timeout"][0]) for i in infos] == [False] * 4 + [True]
    assert float(infos[-1]["reward_terms"][f"task{task}/timeout"][0]) == TASK_REWARDS[task]().timeout
    assert not infos[-1]["fail"][0], "the step limit truncates, it is not a failure"


@pytest.mark.parametrize("env_id,task", [("RCGrasp-FaceGraspDirection-v1", 1), ("RCGrasp-ApproachGraspPoint-v1", 2),
                                         ("RCGrasp-CloseHand-v1", 3)])
def test_pushing_into_the_table_is_an_environment_collision(task_env, env_id, task):
    # Task 3 holds the hand within 3 cm of the grasp point, 5.5 cm up, and the tilted hand reaches
    # 1.4 cm below its TCP: moved_away would end the push before the table does
    env = task_env(env_id, thresholds={"hold_distance": 0.1})
    env.reset(seed=1)
    history = drive(env, lambda e: offset(e.kinematics.tcp_pose(e.qpos()), [0, 0, -0.05]), steps=80)
    info = history[-1][1]
    assert info["collided_env"][0] and info["fail"][0]
    assert float(info["reward_terms"][f"task{task}/collision_env"][0]) == TASK_REWARDS[task]().collision_env


@pytest.mark.parametrize("env_id,task", [("RCGrasp-FaceGraspDirection-v1", 1), ("RCGrasp-ApproachGraspPoint-v1", 2)])
def test_hitting_the_cup_is_a_target_collision(task_env, env_id, task):
    env = task_env(env_id)
    env.reset(seed=2)

    def into_cup(expert):
        """Aim at the cup's body beside the handle, so the path misses the grasp point."""
        goal = expert.goal(2)
        beside = env.unwrapped.cup.pose.p[0].numpy() + [0, 0, 0.05] + 0.025 * goal[:3, 1]
        goal[:3, 3] = expert._base_inv()[:3, :3] @ beside + expert._base_inv()[:3, 3]
        return goal

    history = drive(env, into_cup, steps=120)
    info = history[-1][1]
    assert info["collided_target"][0] and info["fail"][0]
    assert float(info["reward_terms"][f"task{task}/collision_target"][0]) == TASK_REWARDS[task]().collision_target


@pytest.mark.parametrize("env_id,task", TASK_ENVS[:2])
def test_moving_far_from_the_cup_fails_with_too_far(task_env, env_id, task):
    env = task_env(env_id)
    env.reset(seed=0)
    up = np.eye(4)
    up[:3, 3] = [0.05, 0.0, 0.55]
    up[:3, :3] = np.diag([1.0, -1.0, -1.0])  # hand pointing down
    history = drive(env, lambda e: up, steps=120)
    info = history[-1][1]
    assert info["too_far"][0] and info["fail"][0]
    assert float(info["reward_terms"][f"task{task}/too_far"][0]) == TASK_REWARDS[task]().too_far


def test_task2_penalises_not_facing_the_grasp_direction(task_env):
    env = task_env("RCGrasp-ApproachGraspPoint-v1")
    env.reset(seed=0)
    tilt = np.eye(4)
    c, s = np.cos(0.6), np.sin(0.6)
    tilt[:3, :3] = [[1, 0, 0], [0, c, -s], [0, s, c]]
    start = IKExpert(env).kinematics.tcp_pose(IKExpert(env).qpos())
    history = drive(env, lambda e: start @ tilt, steps=40, until=lambda i: not i["keeps_facing"][0])
    assert not history[-1][1]["keeps_facing"][0]
    assert _terms(history, "task2/not_facing")[-1] == TASK_REWARDS[2]().not_facing
    assert _terms(history, "task2/not_facing")[0] == 0.0, "the scripted start faces the grasp direction"


def test_task2_approach_progress_is_positive_toward_the_grasp_point(task_env):
    env = task_env("RCGrasp-ApproachGraspPoint-v1")
    env.reset(seed=1)
    history = drive(env, lambda e: e.goal(2), steps=60)
    assert history[-1][1]["success"][0]
    assert _terms(history, "task2/approach_progress").sum() > 0


def test_task3_closing_progress_and_grasp(task_env):
    env = task_env("RCGrasp-CloseHand-v1")
    env.reset(seed=0)
    history = drive(env, lambda e: e.goal(3), gripper=-1.0, steps=40)
    info = history[-1][1]
    assert info["success"][0] and info["is_grasped"][0]
    assert _terms(history, "task3/closing_progress").sum() > 0


@pytest.mark.parametrize("short_mm,paid", [(0.0, (0.85, 1.0)), (8.0, (0.0, 0.1))])
def test_task3_centered_success_pays_for_a_grasp_at_the_grasp_point(task_env, short_mm, paid):
    """The hold lever: both grasps succeed, but one closed 8 mm short of the point earns almost
    nothing of `centered_success` (weight 0 by default, set here)."""
    weight = 50.0
    env = task_env("RCGrasp-CloseHand-v1", reward_weights={"3": {"centered_success": weight}})
    env.reset(seed=0)
    shift = np.eye(4)
    shift[2, 3] = -short_mm / 1000  # back along the hand's pointing axis
    history = drive(env, lambda e: e.goal(3) @ shift, gripper=-1.0, steps=40)
    assert history[-1][1]["success"][0]
    terms = _terms(history, "task3/centered_success")
    assert terms[:-1].sum() == 0.0, "paid at the success step only"
    assert paid[0] * weight <= terms[-1] <= paid[1] * weight


def test_task3_grasp_precision_telescopes_and_charges_a_hand_that_drifts_past_the_point(task_env):
    """Dense where `centered_success` is paid once: each step's term is the rise of the potential
    1 - tanh(d / CENTER_LENGTH), so a close that ends 8 mm past the point (as a hand arriving at
    speed does) sums to less than one that stays on it (weight 0 by default, set here)."""
    weight = 50.0
    sums = {}
    for past_mm in (0.0, 8.0):
        env = task_env("RCGrasp-CloseHand-v1", reward_weights={"3": {"grasp_precision": weight}})
        _, start = env.reset(seed=0)
        shift = np.eye(4)
        shift[2, 3] = past_mm / 1000  # on along the hand's pointing axis
        history = drive(env, lambda e: e.goal(3) @ shift, gripper=-1.0, steps=40)
        d0, d1 = float(start["geometry"]["grasp_distance"][0]), float(history[-1][1]["geometry"]["grasp_distance"][0])
        terms = _terms(history, "task3/grasp_precision")
        expected = weight * (np.tanh(d0 / CENTER_LENGTH) - np.tanh(d1 / CENTER_LENGTH))
        assert terms.sum() == pytest.approx(expected, rel=1e-3, abs=1e-4)
        sums[past_mm] = terms.sum()
    assert sums[0.0] > sums[8.0] + 0.3 * weight


def test_task2_with_a_handover_speed_hands_over_a_hand_that_has_slowed(task_env):
    """The expert reaches the point moving (about 0.1 m/s): by default that is Task 2's success;
    with `handover_speed` it succeeds only once the hand has slowed, nearer the point."""
    ended = {}
    for thresholds in ({}, {"handover_speed": 0.02}):
        env = task_env("RCGrasp-ApproachGraspPoint-v1", thresholds=thresholds)
        env.reset(seed=0)
        history = drive(env, lambda e: e.goal(2), steps=80, until=lambda i: bool(i["success"][0]))
        info = history[-1][1]
        assert info["success"][0]
        ended[bool(thresholds)] = (len(history), float(info["tcp_speed"][0]), float(info["geometry"]["grasp_distance"][0]))
    (steps, speed, distance), (slow_steps, slow_speed, slow_distance) = ended[False], ended[True]
    assert speed > 0.05 and slow_speed <= 0.02
    assert slow_steps > steps and slow_distance < distance


def test_task3_hand_moving_away_fails(task_env):
    env = task_env("RCGrasp-CloseHand-v1")
    env.reset(seed=0)
    history = drive(env, lambda e: offset(e.goal(3), [-0.1, 0, 0.08]), gripper=1.0, steps=40)
    info = history[-1][1]
    assert info["moved_away"][0] and info["fail"][0]
    assert float(info["reward_terms"]["task3/moved_away"][0]) == TASK_REWARDS[3]().moved_away


def test_chained_env_advances_its_task_index_and_books_each_task(task_env):
    env = task_env("RCGrasp-Grasp-v1")
    expert = IKExpert(env)
    obs, info = env.reset(seed=3)
    task, tasks, per_task = int(info["next_task"][0]), [], {1: 0.0, 2: 0.0, 3: 0.0}
    for _ in range(200):
        obs, reward, terminated, truncated, info = env.step(expert.act(task))
        per_task[int(info["task"][0])] += float(reward[0])
        tasks.append(int(info["task"][0]))
        task = int(info["next_task"][0])
        if terminated[0] or truncated[0]:
            break
    assert info["success"][0]
    assert sorted(set(tasks)) == [1, 2, 3] and tasks == sorted(tasks), "tasks run in order 1 -> 2 -> 3"
    steps = info["task_completion_step"][0].tolist()
    assert 0 < steps[0] < steps[1] < steps[2] == len(tasks)
    assert steps[0] == tasks.index(2) and steps[1] == tasks.index(3)
    np.testing.assert_allclose(info["task_return"][0].numpy(), [per_task[1], per_task[2], per_task[3]], rtol=1e-5,
                               atol=1e-5)


def test_reward_weight_change_applies_from_the_next_step(task_env):
    env = task_env("RCGrasp-FaceGraspDirection-v1")
    action = torch.full((7,), 0.2)
    env.reset(seed=4)
    base = float(env.step(action)[1][0])
    env.reset(seed=4)
    env.get_wrapper_attr("set_reward_weights")(1, step=-0.5, direction_progress=0.0)
    changed_info = env.step(action)
    terms = changed_info[4]["reward_terms"]
    assert float(terms["task1/step"][0]) == -0.5 and float(terms["task1/direction_progress"][0]) == 0.0
    env.reset(seed=4)
    direction_only = env.unwrapped.get_reward_weights()[1]
    assert direction_only["step"] == -0.5
    assert float(changed_info[1][0]) != pytest.approx(base)


def test_reward_weight_errors_name_the_problem(task_env):
    env = task_env("RCGrasp-ApproachGraspPoint-v1").unwrapped
    with pytest.raises(KeyError, match="no reward term"):
        env.set_reward_weights(2, colision_target=-1.0)
    with pytest.raises(ValueError, match="finite"):
        env.set_reward_weights(2, collision_target=float("nan"))
    with pytest.raises(KeyError, match="not part of this env"):
        env.set_reward_weights(1, step=-0.1)
    assert env.get_reward_weights()[2]["collision_target"] == TASK_REWARDS[2]().collision_target


def test_reward_weights_from_a_json_config_are_keyed_by_task_strings(task_env):
    """A run config's env kwargs come through JSON, which makes the task keys strings."""
    env = task_env("RCGrasp-ApproachGraspPoint-v1", reward_weights={"2": {"axis_progress": 200.0}}).unwrapped
    assert env.get_reward_weights()[2]["axis_progress"] == 200.0


def test_gripper_holds_the_lifted_cup_by_the_handle_without_jitter(task_env):
    env = task_env("RCGrasp-CloseHand-v1", terminate_on_failure=False)
    env.reset(seed=0)
    drive(env, lambda e: e.goal(3), gripper=-1.0, steps=40, until=lambda i: bool(i["success"][0]))
    raw = env.unwrapped
    lift_from = float(raw.cup.pose.p[0, 2])
    expert = IKExpert(env)
    lifted = offset(expert.goal(3), [0, 0, 0.06])
    for _ in range(30):  # success terminates the episode; keep stepping through it on purpose
        env.step(expert.action_to(lifted, -1.0))
    offsets = []
    for _ in range(20):  # hold still for one second
        env.step(expert.action_to(lifted, -1.0))
        offsets.append((raw.cup.pose.p[0] - raw.agent.tcp_pose.p[0]).numpy())
    assert float(raw.cup.pose.p[0, 2]) > lift_from + 0.04, "the cup must come up with the hand"
    assert raw.agent.is_grasping(raw.cup)[0]
    assert np.std(np.array(offsets), axis=0).max() < 1e-3, "the cup must not jitter in the hand"


def test_a_tightened_grasp_tolerance_judges_the_next_step(task_env):
    """The precision curriculum's env side: 8 mm short of the grasp point is Task 2's success at
    the default 12 mm, not once the tolerance is 5 mm; a bad change leaves the tolerances as they were."""
    env = task_env("RCGrasp-ApproachGraspPoint-v1")
    env.reset(seed=1)
    shift = np.eye(4)
    shift[2, 3] = -0.008
    env.get_wrapper_attr("set_thresholds")(grasp_distance=0.005)
    history = drive(env, lambda e: e.goal(2) @ shift, steps=60)
    assert not any(bool(info["success"][0]) for _, info in history)
    assert 0.006 < float(history[-1][1]["geometry"]["grasp_distance"][0]) < 0.010
    with pytest.raises(ValueError):
        env.get_wrapper_attr("set_thresholds")(grasp_distance=float("nan"))
    assert env.unwrapped.thresholds.grasp_distance == 0.005
    new = env.get_wrapper_attr("set_thresholds")(grasp_distance=0.012)
    assert new["grasp_distance"] == 0.012
    _, _, _, _, info = env.step(IKExpert(env).action_to(IKExpert(env).goal(2) @ shift, 1.0))
    assert info["success"][0]
