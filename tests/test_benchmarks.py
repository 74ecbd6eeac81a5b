"""The benchmarks' figures in their short `--quick` modes: every field the README quotes is there
and comes from measured values."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from ms_rcgrasp.objects.mug_family import family

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _run(script: str, out: Path, *args: str) -> dict:
    done = subprocess.run([sys.executable, str(BENCHMARKS / script), "--quick", "--out", str(out), *args],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(out.read_text())


@pytest.mark.slow
def test_env_benchmark_reports_episode_rates_and_the_spread_over_rounds(tmp_path):
    result = _run("env_step.py", tmp_path / "env.json")
    spread = result["ratio_spread"]
    assert spread["rounds"] == 2 and spread["min"] <= result["ratio"] <= spread["max"]
    assert set(result["episode_ratios"]) == set(result["ratios"]) and result["episode_ratio"] > 0
    for env in result["state"].values():
        assert len(env["rounds"]["steps_per_s"]) == 2 and all(v > 0 for v in env["rounds"]["episode_steps_per_s"])
    cups = result["cup_set"]
    assert cups["rounds"] == 2 and cups["train"]["reset_ms"] > 0 and cups["default"]["reset_ms"] > 0
    assert cups["episode_rate_ratio"] == pytest.approx(cups["train"]["episode_steps_per_s"]
                                                       / cups["default"]["episode_steps_per_s"])


@pytest.mark.slow
def test_pipeline_benchmark_compares_equal_work_and_clocks_the_launch(tmp_path):
    result = _run("pipeline.py", tmp_path / "pipeline.json")
    rows = [result["distributed"], result["synchronous"], result["recurrent_ppo"]]
    assert all(row["gradient_steps_per_1k"] == pytest.approx(rows[0]["gradient_steps_per_1k"]) for row in rows)
    assert rows[0]["gradient_steps_per_1k"] == pytest.approx(1000 * 16 / 1024)  # 4 epochs x 4 minibatches, no stop
    dist = result["distributed"]
    assert dist["seconds_from_launch"] > dist["seconds"] and dist["steps_per_s_from_launch"] < dist["steps_per_s"]


@pytest.mark.slow
def test_perception_benchmark_scores_every_method_over_all_scenes_with_the_upright_reference(tmp_path):
    result = _run("perception.py", tmp_path / "perception.json")
    for name, method in result["methods"].items():
        assert method["scenes"] == 4
        # success, declined and confidently wrong partition the scenes
        assert method["success_rate"] + method["failure_rate"] + method["wrong_rate"] == pytest.approx(1.0), name
    assert "open3d_upright" in result["methods"] and "ours_minus_upright_success" in result["ratios"]


@pytest.mark.slow
def test_fault_drills_quick_mode_fuzzes_every_decoder_and_refuses_the_rogues(tmp_path, recorded_demos):
    result = _run("faults.py", tmp_path / "faults.json", "--demos", str(recorded_demos[0]))
    assert result["fuzz_inputs"] == 5 * 200 and result["fuzz_crashes"] == 0, result.get("fuzz_crash_examples")
    assert result["rogue_attempts"] == 5 and result["rogue_refused"] == 5
    assert result["learner_inputs"] == 100 and result["learner_update_crashes"] == 0 and result["learner_updates"] > 0
    assert result["forged_stats_accepted"] == 0 and result["forged_ids_accepted"] == 0
    assert result["learner_rejections"] >= 50, "three of every four inputs are hostile"


@pytest.mark.slow
def test_teleop_benchmark_measures_the_browser_page_through_the_bridge(tmp_path):
    result = _run("teleop.py", tmp_path / "teleop.json", "--endpoint", "tcp/127.0.0.1:17547")
    browser = result["browser"]
    assert browser["samples"] > 0 and 0 < browser["latency_p50_ms"] <= browser["latency_p99_ms"]
    assert browser["loop_hz"] > 0 and result["latency_p50_ms"] > 0


def test_evaluation_benchmark_times_one_process_against_two_on_the_same_episodes(tmp_path):
    result = _run("evaluation_processes.py", tmp_path / "evaluation.json")
    assert result["episodes"] == 6 and result["records_identical"] is True  # short episodes: nothing to carry over
    assert result["one_process"] == result["two_processes"]
    assert result["one_process_s"] > 0 and result["two_processes_s"] > 0 and result["helper_startup_s"] > 0
    assert result["speedup"] == pytest.approx(result["one_process_s"] / result["two_processes_s"], rel=0.01)
    assert 0 < result["helper_share"] < 1, "both processes played episodes"


@pytest.mark.slow
def test_update_cost_benchmark_times_the_presets_shape_against_the_pipelines(tmp_path, recorded_demos):
    result = _run("update_cost.py", tmp_path / "update_cost.json", "--demos", str(recorded_demos[0]))
    rows = result["rows"]
    assert [(r["batch_steps"], r["minibatches"], r["gail"]) for r in rows] == [(1024, 4, False), (1024, 2, False),
                                                                               (1024, 2, True)]
    assert all(r["seconds_per_update"] > 0 for r in rows) and rows[0]["vs_pipeline"] == 1.0
    for row in rows:  # the ratio is of the measured times, per env step
        assert row["vs_pipeline"] == pytest.approx(row["ms_per_env_step"] / rows[0]["ms_per_env_step"])
        assert row["ms_per_env_step"] == pytest.approx(1000 * row["seconds_per_update"] / row["batch_steps"])


@pytest.mark.slow
def test_generalization_benchmark_measures_the_expert_on_the_default_and_the_held_out_mugs(tmp_path):
    result = _run("generalization.py", tmp_path / "generalization.json")
    expert = result["rows"]["expert"]
    assert set(expert["cups"]) == {"default", "test"} and expert["commit"]
    assert expert["held_out_mugs"] == [params.name for params in family("test")], "the row names the mugs it ran on"
    for figures in expert["cups"].values():
        assert figures["episodes"] == 2 and 0.0 <= figures["success_rate"] <= 1.0
        assert sum(figures["outcomes"].values()) == 2
        assert sum(c["episodes"] for c in figures["by_cup"].values()) == 2, "the row says which mugs its episodes drew"


def test_learning_curves_draws_the_chosen_rows_and_names_a_missing_one(tmp_path):
    row = dict(experiment="fused", policy_variant="pose63", seed=0, commit="abc1234", env_steps=250_000,
               curve=[[130_000, 0.5, 0.5], [250_000, 0.8, 0.75]])
    results = tmp_path / "rows.json"
    results.write_text(json.dumps({"rows": {"a": row, "b": {**row, "commit": "def5678"}}}))
    script = [sys.executable, str(BENCHMARKS / "learning_curves.py"), "--results", str(results)]
    done = subprocess.run([*script, "--out", str(tmp_path / "one.png"), "--rows", "b"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "1 curves" in done.stdout and (tmp_path / "one.png").stat().st_size > 0
    missing = subprocess.run([*script, "--out", str(tmp_path / "x.png"), "--rows", "c"], capture_output=True, text=True)
    assert missing.returncode != 0 and "no rows ['c']" in missing.stderr
