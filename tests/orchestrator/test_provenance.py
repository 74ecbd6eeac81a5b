"""The commit a run records: clean, changed, and outside a checkout."""

from __future__ import annotations

import subprocess

from orchestrator.provenance import commits_label, source_commit


def _git(root, *args: str) -> str:
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=root, check=True,
                          capture_output=True, text=True).stdout.strip()


def test_a_clean_checkout_names_its_commit_and_a_changed_one_says_so(tmp_path):
    _git(tmp_path, "init", "-q")
    (tmp_path / "a.py").write_text("x = 1\n")
    _git(tmp_path, "add", "a.py")
    _git(tmp_path, "commit", "-qm", "a")
    head = _git(tmp_path, "rev-parse", "--short", "HEAD")
    (tmp_path / "untracked.txt").write_text("run output\n")  # outputs beside the code do not count
    assert source_commit(tmp_path) == head
    (tmp_path / "a.py").write_text("x = 2\n")
    assert source_commit(tmp_path) == head + "+dirty"


def test_a_rewritten_results_file_is_output_not_code(tmp_path):
    """The second benchmark command in one checkout rewrites the first one's results file."""
    results = tmp_path / "benchmarks" / "results"
    results.mkdir(parents=True)
    (results / "rows.json").write_text("{}\n")
    (tmp_path / "a.py").write_text("x = 1\n")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "commit", "-qm", "a")
    head = _git(tmp_path, "rev-parse", "--short", "HEAD")
    (results / "rows.json").write_text('{"rows": 1}\n')
    assert source_commit(tmp_path) == head
    (tmp_path / "a.py").write_text("x = 2\n")
    assert source_commit(tmp_path) == head + "+dirty"


def test_outside_a_checkout_the_commit_is_unknown(tmp_path):
    assert source_commit(tmp_path) == "unknown"


def test_a_resumed_runs_commits_read_once_each_in_order():
    assert commits_label(["a1", "a1", "b2", "a1"]) == "a1, b2"
    assert commits_label([]) == "unknown"
