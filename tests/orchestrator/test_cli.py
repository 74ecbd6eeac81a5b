"""The `rcgrasp` command: help lists the subcommands, and the main job runs end to end."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from orchestrator.cli import build_parser, train_config


def test_help_lists_every_subcommand_with_help_text():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == {"tour", "render", "teleop", "operator", "operator-web", "demos", "learn-task", "train",
                                "eval", "bench", "certs", "object"}
    for action in sub._choices_actions:
        assert action.help, f"subcommand {action.dest} has no help text"
    out = subprocess.run([sys.executable, "-m", "orchestrator", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for name in sub.choices:
        assert name in out.stdout


def test_unknown_benchmark_is_rejected():
    with pytest.raises(SystemExit):
        build_parser().parse_args(["bench", "nonexistent"])


def test_train_takes_the_seed_and_variant_from_the_command_line_over_the_preset():
    args = build_parser().parse_args(["train", "--preset", "family-centered", "--seed", "3", "--policy", "pose63",
                                      "--run-dir", "runs/x"])
    config = train_config(args)
    assert config.train.seed == 3 and config.train.policy_variant == "pose63"
    assert config.preset == "family-centered" and config.whole.env_steps == 491_520  # the rest is the preset's
    default = train_config(build_parser().parse_args(["train", "--preset", "family-centered", "--run-dir", "runs/x"]))
    assert default.train.seed == 0


def test_train_rejects_a_negative_seed_and_a_seed_for_a_resumed_run(tmp_path):
    with pytest.raises(SystemExit, match="--seed must be >= 0"):
        train_config(build_parser().parse_args(["train", "--seed", "-1", "--run-dir", "runs/x"]))
    args = build_parser().parse_args(["train", "--resume", str(tmp_path), "--seed", "2"])
    with pytest.raises(SystemExit, match="keeps the policy variant and seed"):
        args.func(args)


HANG_GUARD_S = 1800
"""only catches a hung tour (it takes 1-3 min alone): shared CI machines run it several times slower"""


@pytest.mark.slow
def test_the_tour_runs_the_chained_grasp(tmp_path):
    result = subprocess.run([sys.executable, "-m", "orchestrator", "tour", "--out", str(tmp_path), "--episodes", "2",
                             "--demos", "1", "--learn-steps", "1024"],
                            capture_output=True, text=True, timeout=HANG_GUARD_S)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["env"] == "RCGrasp-Grasp-v1" and len(summary["episodes"]) == 2
    for episode in summary["episodes"]:
        steps = episode["task_completion_step"]
        if episode["success"]:
            assert 0 < steps[0] < steps[1] < steps[2] == episode["steps"]
    assert summary["success_rate"] > 0
    assert (tmp_path / "scene.png").stat().st_size > 10_000 and (tmp_path / "grasp.png").stat().st_size > 10_000
    assert summary["demos"]["episodes"] == 1 and (tmp_path / "demos" / "episode_0000.mcap").is_file()
    learned = summary["learn"]  # Task 1 from the demo: BC warm start, then PPO + GAIL with 2 workers over Zenoh
    assert learned["env_steps"] >= 1024 and learned["updates"] >= 1
    assert (tmp_path / "learn" / "learner.pt").is_file() and (tmp_path / "learn" / "stats.jsonl").is_file()
