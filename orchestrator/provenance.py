"""Which code a run ran on: a result is only comparable with another on the same commit, and a
run resumed after a `git pull` ran on two."""

from __future__ import annotations

import subprocess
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
