"""Which code a run ran on: a result is only comparable with another on the same commit, and a
run resumed after a `git pull` ran on two."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parent.parent
RESULTS = "benchmarks/results"
"""tracked outputs, not code: each benchmark command rewrites its results file, so without this
exclusion every command after the first in one checkout read `+dirty` with no code changed"""


def source_commit(root: Path = SOURCE_ROOT) -> str:
    """The checkout's short commit, with `+dirty` when tracked files other than the benchmarks'
    results differ from it; `unknown` outside a git checkout (an installed wheel)."""
    def git(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True)

    try:
        head = git("rev-parse", "--short", "HEAD")
        if head.returncode != 0:
            return "unknown"
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".", f":(exclude){RESULTS}").stdout.strip()
    except OSError:  # no git on this machine
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty else "")


def commits_label(commits: list[str]) -> str:
    """A run's launches' commits, each once in launch order; `unknown` for a run from before they
    were kept."""
    return ", ".join(dict.fromkeys(commits)) or "unknown"


class LaunchLog:
    """`launches.jsonl`: one line per launch of a run, written when it starts, so that a launch
    killed before its first checkpoint still counts (the checkpoint's counter would forget it)."""

    def __init__(self, run_dir: Path):
        self.path = Path(run_dir) / "launches.jsonl"

    def append(self, commit: str, phase: str, total_steps: int) -> None:
        with open(self.path, "a") as f:
            f.write(json.dumps({"commit": commit, "phase": phase, "total_steps": total_steps, "time": time.time()}) + "\n")

    def count(self, without_log: int) -> int:
        """Launches logged; `without_log` for a run older than the log."""
        if not self.path.exists():
            return without_log
        return sum(1 for line in self.path.read_text().splitlines() if line.strip())
