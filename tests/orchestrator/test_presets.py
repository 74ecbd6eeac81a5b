"""The shipped presets: learned policies by default, and the goal preset within the issue's budget."""

from __future__ import annotations

import json

import pytest

from ms_rcgrasp.rl.variants import policy_variant
from orchestrator.config import OrchestratorConfig


@pytest.mark.parametrize("name", ["smoke", "quick", "family", "family-goal", "family-centered", "goal", "goal-pools", "goal-precision", "paper"])
def test_every_shipped_preset_runs_a_learned_policy(name):
    """The IK hint and the residual are options a user names (`--policy`), never a preset's default."""
    assert policy_variant(OrchestratorConfig.preset_config(name).train.policy_variant).learned


def test_the_paper_preset_sees_what_the_papers_network_sees():
    assert OrchestratorConfig.preset_config("paper").train.policy_variant == "pose63"


def test_the_goal_preset_and_its_baselines_spend_the_same_budget():
    config = OrchestratorConfig.preset_config("goal")
    fused = sum(plan.max_env_steps for plan in config.tasks) + config.whole.env_steps
    assert fused <= 1_500_000 and config.baseline_env_steps == 1_500_000


def test_the_goal_preset_is_the_quick_preset_with_task_2_and_the_whole_stage_longer():
    """Its rows (issue 29's three seeds) measure what more training where the quick runs end
    short (Task 2 at its budget, the chain the whole stage starts from) buys the main job's
    curriculum, the whole stage judged on the evaluation seeds: nothing else differs."""
    quick, goal = (OrchestratorConfig.preset_config(n) for n in ("quick", "goal"))
    assert goal.tasks[1].max_env_steps >= 2 * quick.tasks[1].max_env_steps
    assert goal.whole.env_steps > 2 * quick.whole.env_steps and goal.whole.selects_best
    assert goal.whole.progress_episodes > quick.progress.episodes
    goal.preset, goal.whole, goal.baseline_env_steps = quick.preset, quick.whole, quick.baseline_env_steps
    goal.tasks[1].max_env_steps = quick.tasks[1].max_env_steps
    assert goal == quick


def test_the_family_goal_preset_is_the_family_preset_with_the_goal_presets_task_2_a_longer_whole_stage_and_pools_over_the_set():
    """Its row (issue 33 b at a larger budget): the goal preset's Task 2 budget, its selected whole
    stage at twice the budget (over the family the policy underfits the training mugs as much as
    the held-out ones), and pools large enough that most of the 64 training mugs have states of
    their own (a Task 2 or 3 episode on a mug the pool has none for starts from the scripted
    stand-in instead)."""
    family, family_goal, goal = (OrchestratorConfig.preset_config(n) for n in ("family", "family-goal", "goal"))
    assert family_goal.whole.env_steps == 2 * goal.whole.env_steps and family_goal.pool_episodes >= 3 * 64
    assert family_goal.whole.progress_every == 2 * goal.progress_every(phase_is_whole=True)
    family_goal.whole.env_steps, family_goal.whole.progress_every = goal.whole.env_steps, goal.whole.progress_every
    assert family_goal.whole == goal.whole
    assert family_goal.tasks[1] == goal.tasks[1] and family_goal.tasks[1].task == 2
    family_goal.preset, family_goal.whole, family_goal.pool_episodes = family.preset, family.whole, family.pool_episodes
    family_goal.tasks[1] = family.tasks[1]
    assert family_goal == family


def test_the_family_centered_preset_is_the_family_goal_preset_with_a_centred_bonus_a_mug_per_episode_and_a_slower_whole_stage():
    """Three levers against the family-goal rows: Task 3 paid at success for closing near the grasp
    point, which the whole stage's next-task reward passes on to Task 2; a training env that draws
    a new mug every episode, so one update's batch spans many shapes, not a few; and a whole stage
    at a third of the goal preset's learning rate, so that its policies move by what many batches
    over the family agree on."""
    centered, family_goal = (OrchestratorConfig.preset_config(n) for n in ("family-centered", "family-goal"))
    assert centered.train.env.kwargs["reward_weights"]["3"] == {"centered_success": 50.0}
    assert centered.train.env.kwargs["reconfiguration_freq"] == 1 < family_goal.train.env.kwargs["reconfiguration_freq"]
    del centered.train.env.kwargs["reward_weights"]["3"]
    centered.train.env.kwargs["reconfiguration_freq"] = family_goal.train.env.kwargs["reconfiguration_freq"]
    assert centered.whole.lr_factor == pytest.approx(family_goal.whole.lr_factor / 3)
    centered.whole.lr_factor = family_goal.whole.lr_factor
    centered.preset = family_goal.preset
    assert centered == family_goal


def test_the_pools_preset_is_the_goal_preset_with_tasks_2_and_3_started_from_more_end_states():
    """Its row measures one lever against the goal rows: Tasks 2 and 3 train and are evaluated
    from the pool's states alone, and 24 rollouts give them about 23 distinct starts (cup poses
    included) where the chained episodes have one per seed."""
    goal, pools = (OrchestratorConfig.preset_config(n) for n in ("goal", "goal-pools"))
    assert pools.pool_episodes >= 4 * goal.pool_episodes
    pools.preset, pools.pool_episodes = goal.preset, goal.pool_episodes
    assert pools == goal


def test_the_precision_preset_is_the_goal_preset_plus_tightenings():
    """Its row measures one lever against the goal rows: only schedules that tighten tolerances are
    added, after the goal preset's own, and nothing else differs."""
    goal, precision = (OrchestratorConfig.preset_config(n) for n in ("goal", "goal-precision"))
    added = []
    for plain, tight in zip(goal.tasks, precision.tasks):
        assert tight.schedules[:len(plain.schedules)] == plain.schedules
        added += tight.schedules[len(plain.schedules):]
        tight.schedules = plain.schedules
    assert added and all(s.thresholds and not s.weights for s in added)
    precision.preset = goal.preset
    assert precision == goal



def test_a_run_on_one_other_shape_carries_it_to_every_env_that_rolls_its_policies_out():
    data = json.loads(OrchestratorConfig.preset_config("smoke").to_json())
    data["train"]["env"]["kwargs"].update(cup="mug-a49c0ad7", target_frame="grasp")
    assert OrchestratorConfig.from_dict(data).train.scene_kwargs == {"cup": "mug-a49c0ad7", "target_frame": "grasp"}


def test_the_family_preset_is_the_quick_preset_over_the_training_mugs():
    """Its row (issue 33 b) measures one change against the main job: the object set, the target
    frame its grasp features need, and how often a training env redraws its mug."""
    quick, family = (OrchestratorConfig.preset_config(n) for n in ("quick", "family"))
    assert family.train.scene_kwargs == {"cup": "train", "target_frame": "grasp"}
    assert family.train.policy_for(1).target_frame == "grasp"
    extra = {k: family.train.env.kwargs.pop(k) for k in ("cup", "target_frame", "reconfiguration_freq")}
    assert extra["reconfiguration_freq"] > 1
    family.preset = quick.preset
    assert family == quick
