"""The smoke preset end to end (all three tasks in stages, pools, the whole-motion stage, the
evaluation and the report) with real workers over Zenoh; and a run killed with SIGKILL mid-stage
resuming in the same stage with the checkpoint's counters and weights."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

from pathlib import Path

import pytest
import torch

from ms_rcgrasp.rl.variants import LEARNED_VARIANTS
from ms_rcgrasp.seeds import EVALUATION
from orchestrator.reporting import read_rows
from orchestrator.run import Orchestrator

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]


RUN_TIMEOUT_S = 480
"""below pytest-timeout's 600 s, so that a run that hangs is killed with its output in the failure"""


def _train(args: list[str], log: Path) -> subprocess.Popen:
    """`rcgrasp train ARGS` in its own process group, its output in `log` (a pipe nobody reads
    while the test polls would fill and stall the run)."""
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "orchestrator", "train", *args], stdout=out,
                                stderr=subprocess.STDOUT, text=True, start_new_session=True)
    proc.log_path = log
    return proc


def _finished(proc: subprocess.Popen, timeout_s: float = RUN_TIMEOUT_S) -> None:
    """Wait for the run; a failure with its output's tail if it did not exit 0 (or hung)."""
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        pytest.fail(f"the run did not end within {timeout_s} s; its output ends:\n{_tail(proc)}")
    assert proc.returncode == 0, _tail(proc)


def _tail(proc: subprocess.Popen, chars: int = 6000) -> str:
    return proc.log_path.read_text(errors="replace").replace("\r", "\n")[-chars:]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory, recorded_demos):
    """A finished smoke run whose demo set lies inside its run directory (as `make run` records it)."""
    run_dir = tmp_path_factory.mktemp("smoke") / "run"
    shutil.copytree(recorded_demos[0], run_dir / "demos")
    proc = _train(["--preset", "smoke", "--run-dir", str(run_dir), "--demos", str(run_dir / "demos")],
                  run_dir.parent / "train.log")
    _finished(proc)
    return run_dir


def test_smoke_preset_runs_the_whole_fused_pipeline(smoke_run):
    run_dir = smoke_run
    switches = [json.loads(line) for line in (run_dir / "switches.jsonl").read_text().splitlines()]
    for task in (1, 2, 3):  # every stage of every task, in order
        assert [(s["source"], s["target"]) for s in switches if s["task"] == task] == [
            ("gail", "gail+rl"), ("gail+rl", "rl+step"), ("rl+step", "done")]
    rows = read_rows(run_dir / "metrics.csv")
    assert {r["phase"] for r in rows} == {"task1", "task2", "task3", "whole"}
    assert {r["task"] for r in rows if r["phase"] == "whole"} >= {"1"}
    # a learned policy acted (no IK law among its inputs or in its action path), and the learner
    # did its work: updates applied to every task, the versions the workers acted advanced
    config = json.loads((run_dir / "config.json").read_text())
    assert config["train"]["policy_variant"] in LEARNED_VARIANTS
    stats = _stats_lines(run_dir)
    for task in (1, 2, 3):
        versions = [s["version"] for s in stats if s.get("task") == task]
        assert len(versions) >= 4 and versions == sorted(versions) and versions[-1] > versions[0]
        assert any(s.get("ppo/minibatch_steps", 0) > 0 for s in stats if s.get("task") == task)
    # Task 1's episodes also started at demo frames (the smoke preset's reverse curriculum), and
    # those episodes were counted apart from the stage rules' window
    assert any("curriculum/success_rate" in s and "curriculum/progress" in s for s in stats if s.get("task") == 1)
    report = (run_dir / "report.md").read_text()
    assert "Policy variant: **pose63+rel (learned" in report
    assert "## Stage switches" in report and "success rate" in report
    for name in ("reward.png", "steps.png", "success.png", "checkpoint.pt"):
        assert (run_dir / name).stat().st_size > 1000
    assert any((run_dir / "tensorboard").iterdir())
    checkpoint = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    # the step-penalty stage is RL only (the paper): no GAIL, no demo term, and the demo term stays off
    assert all(not tl["demo_term"] for tl in checkpoint["task_learners"].values())
    assert not any("reward/gail" in s for s in _stats_lines(run_dir) if s.get("task") == 1 and s["env_steps"] > _step_stage_start(switches, 1))
    state = checkpoint["state"]
    # Task 3's step stage widened the cloned hand's exploration (`step_min_std` 0.3, `step_max_std` 0.6 in the smoke preset)
    assert [n for n in state["notes"] if n.startswith("task 3") and "std bounded to [0.3, 0.6]" in n]
    assert state["phase"] == "done" and state["evaluation"]["episodes"] == 2
    # the per-task policies chained before the whole-motion stage, on the same seeds
    assert state["evaluation_before_whole"]["episodes"] == 2 and "before the whole-motion stage" in report
    evaluation = subprocess.run([sys.executable, "-m", "orchestrator", "eval", str(run_dir), "--episodes", "1",
                                 "--video"], capture_output=True, text=True, timeout=300)
    assert evaluation.returncode == 0, evaluation.stderr[-2000:]
    result = json.loads((run_dir / "eval.json").read_text())
    assert result["episodes"] == 1 and 0 < result["mean_steps"] <= 400
    assert result["videos"] and all(os.path.getsize(v) > 10_000 for v in result["videos"])


def _rcgrasp(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "orchestrator", *args], capture_output=True, text=True, timeout=300,
                          cwd=cwd, env={**os.environ, "PYTHONPATH": str(REPO)})


def test_a_run_directory_moved_elsewhere_evaluates_and_resumes_from_any_directory(smoke_run, tmp_path):
    moved = tmp_path / "shared" / "copy"
    shutil.copytree(smoke_run, moved)
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    resumed = _rcgrasp("train", "--resume", str(moved), cwd=elsewhere)  # finished: the report again
    assert resumed.returncode == 0 and "## Final evaluation" in resumed.stdout, resumed.stderr[-2000:]
    own = (moved / "eval.json").read_text() if (moved / "eval.json").exists() else None
    other = _rcgrasp("eval", str(moved), "--episodes", "2", "--seed-base", "777", "--out", str(tmp_path / "other.json"),
                     "--records", str(tmp_path / "records.jsonl"), cwd=elsewhere)
    assert other.returncode == 0, other.stderr[-2000:]
    result = json.loads((tmp_path / "other.json").read_text())
    assert result["first_seed"] == 777 and result["episodes"] == 2 and "records" not in result
    records = [json.loads(line) for line in (tmp_path / "records.jsonl").read_text().splitlines()]
    assert [r["seed"] for r in records] == [777, 778] and all("handovers" in r and r["outcome"] for r in records)
    shared = _rcgrasp("eval", str(moved), "--episodes", "2", "--seed-base", "777", "--processes", "2", "--out",
                      str(tmp_path / "shared.json"), cwd=elsewhere)
    assert shared.returncode == 0, shared.stderr[-2000:]
    both = json.loads((tmp_path / "shared.json").read_text())
    assert (both["first_seed"], both["episodes"], both.keys()) == (777, 2, result.keys()), "the same episodes, shared"
    zero = _rcgrasp("eval", str(moved), "--processes", "0", cwd=elsewhere)
    assert zero.returncode != 0 and "--processes" in zero.stderr and "Traceback" not in zero.stderr
    assert ((moved / "eval.json").read_text() if (moved / "eval.json").exists() else None) == own  # left alone
    shutil.rmtree(moved / "demos")  # evaluation needs no demo set ...
    plain = _rcgrasp("eval", str(moved), "--episodes", "1", cwd=elsewhere)
    assert plain.returncode == 0, plain.stderr[-2000:]
    assert json.loads((moved / "eval.json").read_text())["first_seed"] == EVALUATION.start
    broken = _rcgrasp("train", "--resume", str(moved), cwd=elsewhere)  # ... resuming does: one clear line
    assert broken.returncode != 0 and "demo set" in broken.stderr and "Traceback" not in broken.stderr
    missing = _rcgrasp("eval", str(tmp_path / "nothing"), cwd=elsewhere)
    assert missing.returncode != 0 and "not a run directory" in missing.stderr and "Traceback" not in missing.stderr


def test_a_run_evaluates_on_perceived_cup_poses_beside_the_simulators(smoke_run, tmp_path):
    """`rcgrasp eval --perceived` (both cameras, tracked every N steps) counts what the policy saw
    without an estimate; the perceived-grasp benchmark puts both sources in one row that names
    the run."""
    perceived = _rcgrasp("eval", str(smoke_run), "--episodes", "1", "--perceived", "--every", "5",
                         "--out", str(tmp_path / "p.json"), cwd=tmp_path)
    assert perceived.returncode == 0, perceived.stderr[-2000:]
    result = json.loads((tmp_path / "p.json").read_text())
    assert result["episodes"] == 1 and 0 <= result["unestimated_steps"] <= result["env_steps"]
    bad = _rcgrasp("eval", str(smoke_run), "--perceived", "--every", "-1", cwd=tmp_path)
    assert bad.returncode != 0 and "every" in bad.stderr and "Traceback" not in bad.stderr
    out = tmp_path / "perceived_grasp.json"
    bench = _rcgrasp("bench", "perceived-grasp", "--run", f"smoke={smoke_run}", "--quick", "--out", str(out), cwd=tmp_path)
    assert bench.returncode == 0, bench.stderr[-2000:]
    row = json.loads(out.read_text())["rows"]["smoke"]
    assert row["sim"]["episodes"] == row["perceived"]["episodes"] == 2 and row["cameras"] == 2
    assert row["commit"] and row["evaluated_at"] and row["policy_variant"] and "unestimated_steps" in row["perceived"]


def _step_stage_start(switches: list[dict], task: int) -> int:
    """The task's env steps when it entered the step-penalty stage."""
    return next(s["task_steps"] for s in switches if s["task"] == task and s["target"] == "rl+step")


def test_the_rl_only_baseline_trains_one_policy_on_the_undivided_motion(tmp_path, recorded_demos):
    run_dir = tmp_path / "rl-only"
    proc = _train(["--preset", "smoke", "--run-dir", str(run_dir), "--demos", str(recorded_demos[0]),
                   "--experiment", "rl-only"], tmp_path / "train.log")
    _finished(proc)
    rows = read_rows(run_dir / "metrics.csv")
    assert {r["phase"] for r in rows} == {"baseline"} and {r["task"] for r in rows} == {"1"}
    data = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    assert list(data["task_learners"]) == [1] and data["task_learners"][1]["mix"]["gail"] == 0.0
    assert data["state"]["evaluation"]["episodes"] == 2 and data["state"]["evaluation_before_whole"] is None


def _checkpoint(run_dir):
    try:
        return torch.load(run_dir / "checkpoint.pt", weights_only=True)
    except (FileNotFoundError, EOFError, RuntimeError):
        return None


def _stats_lines(run_dir) -> list[dict]:
    """The learner's per-update stats, oldest first (a line a kill cut short is skipped)."""
    lines = []
    for line in (run_dir / "stats.jsonl").read_text().splitlines():
        try:
            lines.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return lines


def _stats(run_dir, task: int, env_steps: int) -> list[dict]:
    """The stats lines of `task`'s update that reached `env_steps`."""
    return [s for s in _stats_lines(run_dir) if s.get("task") == task and s["env_steps"] == env_steps]


def test_a_run_killed_mid_stage_resumes_in_the_same_stage(tmp_path, recorded_demos):
    run_dir = tmp_path / "run"
    proc = _train(["--preset", "smoke", "--run-dir", str(run_dir), "--demos", str(recorded_demos[0])],
                  tmp_path / "train.log")
    deadline = time.monotonic() + 400
    try:
        while time.monotonic() < deadline:  # wait for a checkpoint inside Task 2 (not at a phase boundary)
            data = _checkpoint(run_dir)
            if (data and data["state"]["phase"] == "task2" and 2 in data["task_learners"]
                    and data["state"]["learner_episodes"]["episodes_seen"] > 0):
                break
            time.sleep(0.2)
        else:
            pytest.fail("no mid-Task-2 checkpoint appeared")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the orchestrator and everything it started
        proc.wait()
    saved = _checkpoint(run_dir)  # what is on disk after the kill: the last complete checkpoint
    saved_steps = saved["task_learners"][2]["env_steps"]
    episodes = saved["state"]["learner_episodes"]  # the success-rate window the stage rules read
    assert episodes["phase"] == "task2" and episodes["episodes_seen"] == _stats(run_dir, 2, saved_steps)[-1]["episodes"]
    with open(run_dir / "stats.jsonl", "a") as f:  # as if the killed launch had updated once more
        f.write(json.dumps(_stats(run_dir, 2, saved_steps)[-1]) + "\n")
    resumed = Orchestrator.resume(run_dir)
    assert resumed.state.phase == "task2" and resumed.state.total_steps == saved["state"]["total_steps"]
    assert resumed.machines[2].state() == saved["machines"][2]
    for task, learner_state in saved["task_learners"].items():
        tl = resumed.task_learners[task]
        assert (tl.version, tl.env_steps, tl.updates) == (learner_state["version"], learner_state["env_steps"],
                                                          learner_state["updates"])
        for name, value in learner_state["policy"].items():
            torch.testing.assert_close(tl.policy.state_dict()[name], value)
    proc = _train(["--resume", str(run_dir)], tmp_path / "resume.log")
    _finished(proc)
    switches = [json.loads(line) for line in (run_dir / "switches.jsonl").read_text().splitlines()]
    assert [s["target"] for s in switches if s["task"] == 1] == ["gail+rl", "rl+step", "done"]  # not redone
    assert [s["target"] for s in switches if s["task"] == 3][-1] == "done"
    # the resumed learner counts on from the checkpoint's episodes, not from 0
    first_after = _stats(run_dir, 2, saved_steps + 128)[-1]  # the smoke preset's 128-step batches
    assert first_after["episodes"] >= episodes["episodes_seen"] > 0
    # the lines the killed launch wrote after its checkpoint went at the resume: each update once
    updates = [(s["task"], s["env_steps"]) for s in _stats_lines(run_dir)]
    assert len(updates) == len(set(updates)) and (2, saved_steps) in updates
    final = torch.load(run_dir / "checkpoint.pt", weights_only=True)["state"]
    assert final["phase"] == "done" and final["launches"] == 2 and len(final["commits"]) == 2
    # the wall time of both launches up to their checkpoints: more than the first one's alone
    assert final["wall_s"] > saved["state"]["wall_s"] > 0
    assert "2 launch(es)" in (run_dir / "report.md").read_text()
    assert len((run_dir / "launches.jsonl").read_text().splitlines()) == 2


def test_a_run_killed_while_recording_demos_records_only_the_missing_ones(tmp_path, recorded_demos, monkeypatch):
    import orchestrator.demo_set as demo_set_module
    from orchestrator.config import OrchestratorConfig

    demos = tmp_path / "run" / "demos"
    demos.mkdir(parents=True)
    files = sorted(recorded_demos[0].glob("episode_*.mcap"))
    for path in files:
        (demos / path.name).write_bytes(path.read_bytes())
    cut = demos / files[-1].name  # the episode the kill cut off
    cut.write_bytes(cut.read_bytes()[:1000])
    calls = []
    monkeypatch.setattr(demo_set_module, "record_demos", lambda folder, **kwargs: calls.append(kwargs))
    config = OrchestratorConfig.from_dict({**json.loads(OrchestratorConfig.preset_config("smoke").to_json()),
                                           "demo_episodes": 5, "demo_seed": 100})
    orchestrator = Orchestrator(config, tmp_path / "run")
    demo_set_module.prepare_demo_set(orchestrator.run_dir, orchestrator.state, config, orchestrator.n_workers)
    assert [(c["episodes"], c["seed"]) for c in calls] == [(3, 102)]  # 2 complete of 5: 3 more, seeds from 102 on
    assert (demos / "unreadable" / cut.name).is_file() and not cut.exists()  # kept, out of the numbering
    assert orchestrator.state.demos == "demos"  # stored relative to the run folder, so the folder can move


def test_an_evaluation_switched_run_counts_its_evaluations_and_keeps_the_whole_stages_best(tmp_path, recorded_demos):
    """The quick preset's machinery on the smoke preset's budgets: every task switches on its
    deterministic progress evaluation, the whole stage selects its best evaluated policies, and
    the evaluations' and pools' env steps are in the run's total."""
    config = json.loads((REPO / "orchestrator" / "presets" / "smoke.json").read_text())
    for plan in config["tasks"]:
        plan.update(switch_on="evaluation", plateau_tolerance=100.0)
    config.update(progress={"every": 256, "episodes": 1}, whole={"env_steps": 768, "patience": 1},
                  eval_before_whole_episodes=0)
    config["train"]["env"] = {"kwargs": {"hold_test": {}}}
    path = tmp_path / "config.json"
    path.write_text(json.dumps(config))
    run_dir = tmp_path / "run"
    proc = _train(["--config", str(path), "--run-dir", str(run_dir), "--demos", str(recorded_demos[0])],
                  tmp_path / "train.log")
    _finished(proc)
    state = torch.load(run_dir / "checkpoint.pt", weights_only=True)["state"]
    progress = [json.loads(line) for line in (run_dir / "progress.jsonl").read_text().splitlines()]
    assert progress == state["progress"] and {p["phase"] for p in progress} >= {"task1", "task2", "task3", "whole"}
    assert all(p["counted"] and p["episodes"] == 1 and p["env_steps"] > 0 for p in progress)
    assert [p["env"] for p in progress if p["phase"] == "whole"][0] == "RCGrasp-Grasp-v1"
    switches = [json.loads(line) for line in (run_dir / "switches.jsonl").read_text().splitlines()]
    assert any(s["metric"] == "evaluation" for s in switches), "a success threshold of 0 fires at the first evaluation"
    data = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    learned = sum(tl["env_steps"] for tl in data["task_learners"].values())
    assert state["eval_steps"] == sum(p["env_steps"] for p in progress) and state["pool_steps"] > 0
    assert state["total_steps"] == learned + state["eval_steps"] + state["pool_steps"]
    best = state["whole_best"]
    assert best is not None and data["best_policies"] is not None
    assert state["evaluation_before_whole"]["note"] == "the whole stage's first progress evaluation"
    assert (run_dir / "curve.png").stat().st_size > 1000 and "curve.png" in (run_dir / "report.md").read_text()
