"""The benchmarks' results files (`benchmarks/results/*.json`, quoted by the README's tables).

Written atomically: the sample-efficiency file collects rows from several commands of an hour or
more each, and a write cut short (a killed command, a full disk) must not lose the rows already
in it. Read with an error that names the file: a hand-edited or truncated file otherwise surfaced
as a bare JSONDecodeError in the middle of a benchmark."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Callable

from .config_dicts import read_json_object


def write_results(path: Path, result: dict) -> None:
    """Write beside, then rename into place, and say where the results went."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=1) + "\n")
    os.replace(tmp, path)
    print(f"wrote {path}")


def read_results(path: Path) -> dict:
    """An earlier command's results, or {} when there are none yet."""
    if not path.exists():
        return {}
    return read_json_object(path, "results file", hint="; fix or move it, nothing was overwritten")


def write_run_rows(path: Path, specs: list[str], row: Callable[[Path], dict]) -> dict:
    """Measure each `NAME=RUN_DIR` of `specs` with `row` into the file's `rows` under NAME, written
    after each run (a stopped command keeps what it measured); rows not named keep their entries."""
    result = read_results(path)
    rows = result.setdefault("rows", {})
    for spec in specs:
        name, _, folder = spec.partition("=")
        if not name or not folder:
            raise SystemExit(f"--run takes NAME=RUN_DIR, got {spec!r}")
        rows[name] = row(Path(folder))
        write_results(path, result)
    return result
