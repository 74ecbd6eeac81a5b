"""The paper's three tasks and the chained grasp, registered with ManiSkill: `RCGraspTaskEnv` with
a task sequence and a step limit each (ManiSkill's task-card docstrings below)."""

from __future__ import annotations

from mani_skill.utils.registration import register_env

from .grasp_env import RCGraspTaskEnv


def with_time_limit(env_kwargs: dict) -> dict:
    """`gym.make` kwargs whose `max_episode_steps` follows the env's `step_limit` (an explicit
    `max_episode_steps` wins). ManiSkill's time-limit wrapper truncates at the registered episode
    length (150 steps for Tasks 1 and 2), so a longer `step_limit` was otherwise cut there silently."""
    return {"max_episode_steps": env_kwargs.get("step_limit"), **env_kwargs}


def register_task_env(env_id: str):
    """ManiSkill's `register_env` with the class's own `default_step_limit` as the registered
    episode length, so the two cannot disagree (they were once written twice per task)."""
    def register(cls: type["RCGraspTaskEnv"]) -> type["RCGraspTaskEnv"]:
        return register_env(env_id, max_episode_steps=cls.default_step_limit)(cls)
    return register


@register_task_env("RCGrasp-FaceGraspDirection-v1")
class FaceGraspDirectionEnv(RCGraspTaskEnv):
    """**Task Description:** Task 1 of the paper: turn the hand toward the predetermined grasp
    direction and bring it onto the grasp axis in front of the cup's handle.

    **Randomizations:** those of the shared scene (cup position and yaw, arm noise around `rest`).

    **Success Conditions:** the hand's direction within `GraspThresholds.facing_angle` of the grasp
    direction, its closing axis within `roll_angle`, and the TCP within `axis_distance` of the grasp
    axis at `pregrasp_range` in front of the grasp point.

    **Failure Conditions:** collision with the cup or the environment; TCP beyond `too_far`.
    """

    task_sequence = (1,)
    default_step_limit = 150


@register_task_env("RCGrasp-ApproachGraspPoint-v1")
class ApproachGraspPointEnv(RCGraspTaskEnv):
    """**Task Description:** Task 2 of the paper: move the hand to the grasp point on the handle
    while it keeps facing the grasp direction (Task 1's constraint).

    **Randomizations:** the shared scene's, then the start state comes from an initial-state pool
    (end states of a learned Task 1 policy) or, without one, from IK to a noisy pre-grasp pose
    (`ScriptedStartNoise`).

    **Success Conditions:** the TCP within `GraspThresholds.grasp_distance` of the grasp point and
    the hand's direction within `keep_facing_angle` of the grasp direction.

    **Failure Conditions:** collision with the cup or the environment; TCP beyond `too_far`.
    """

    task_sequence = (2,)
    default_step_limit = 150


@register_task_env("RCGrasp-CloseHand-v1")
class CloseHandEnv(RCGraspTaskEnv):
    """**Task Description:** Task 3 of the paper: close the hand at the grasp point and hold the
    cup by its handle.

    **Randomizations:** the shared scene's, then the start state comes from an initial-state pool
    (end states of learned Task 1 + 2 policies) or from IK to a noisy grasp pose, hand open.

    **Success Conditions:** both fingers press on the handle as ManiSkill's `is_grasping` judges
    it, with the TCP within twice `grasp_distance` of the grasp point and the finger opening at
    most the handle's width plus `closed_margin`; with `hold_test=`, also the hold test's lift
    carries the cup (run when the hand closes, the scene then put back).

    **Failure Conditions:** collision with the environment; the TCP farther than `hold_distance`
    from the grasp point (the hand moved away from the cup); with `hold_test=`, a closed hand whose
    lift leaves the cup behind (`dropped`).
    """

    task_sequence = (3,)
    default_step_limit = 60


@register_task_env("RCGrasp-Grasp-v1")
class GraspEnv(RCGraspTaskEnv):
    """**Task Description:** the whole grasp: Tasks 1, 2 and 3 in order in one episode. The active
    task's conditions, rewards and failures apply; when it succeeds the next one becomes active.
    `info["task"]` is the task rewarded at this step, `info["next_task"]` and the observation's
    `task_index` the one the next action serves (the operator's task-state indicator); which
    policy acts is the caller's choice.

    **Randomizations:** the shared scene's; the arm starts near `rest` (Task 1's start).

    **Success Conditions:** Task 3's, reached after Tasks 1 and 2 in order.
    `info["task_completion_step"]` [B, 3] gives each task's completion step (-1 while pending) and
    `info["task_return"]` [B, 3] each task's running reward sum U(i).
    """

    task_sequence = (1, 2, 3)
    default_step_limit = 400
