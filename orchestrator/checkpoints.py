"""The run's checkpoint on disk: written so that a kill never leaves none, read so that a file
that is not ours is an error and never code.

A checkpoint holds only tensors and plain Python values (dicts, lists, numbers, strings; the RNG
states converted), so it loads with `torch.load(weights_only=True)`, which refuses any pickled
object it does not know: a tampered or foreign file raises instead of running. Each save writes
beside the file and renames, keeping the one before as `checkpoint.prev.pt`; if the current one is
unreadable, the error names the previous one and touches neither.
"""

from __future__ import annotations

import os
import random
from enum import Enum
from pathlib import Path

import numpy as np
import torch

CHECKPOINT = "checkpoint.pt"
BACKUP = "checkpoint.prev.pt"


def plain(value):
    """`value` with numpy scalars and arrays made Python numbers and lists, enums their values (recursively)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(plain(v) for v in value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Enum):
        return value.value
    return value


def rng_state() -> dict:
    """torch's, numpy's and Python's global RNG states as tensors and plain values."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    return dict(torch=torch.get_rng_state(), python=random.getstate(),
                numpy=dict(kind=kind, keys=torch.as_tensor(keys.astype(np.int64)), pos=int(pos),
                           has_gauss=int(has_gauss), cached_gaussian=float(cached)))


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    if isinstance(n, tuple):  # a checkpoint from before this format (loaded with `trust`)
        np.random.set_state(n)
    else:
        np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"]))
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))


def save(run_dir: Path, data: dict) -> None:
    """Write beside, keep the current checkpoint as the backup, rename into place."""
    path, tmp = run_dir / CHECKPOINT, run_dir / (CHECKPOINT + ".tmp")
    torch.save(data, tmp)
    if path.exists():
        os.replace(path, run_dir / BACKUP)
    os.replace(tmp, path)


def load(run_dir: Path, trust: bool = False) -> dict | None:
    """The run's checkpoint, None before the first one. A kill between the two renames of `save`
    leaves only the backup, which is then the checkpoint. `trust` reads a checkpoint written
    before this format (pickled numpy): only for a run directory you made yourself, since a
    pickle can run code; the next checkpoint is written in the safe format."""
    path, backup = run_dir / CHECKPOINT, run_dir / BACKUP
    if not path.is_file():
        if not backup.is_file():
            return None
        path = backup
    try:
        data = torch.load(path, weights_only=not trust)
    except Exception as exc:  # truncated, tampered, foreign or pickled code: say which, touch nothing
        hint = (f"; the previous checkpoint is {backup.name}: move it to {CHECKPOINT} to resume from there"
                if path != backup and backup.is_file() else "")
        if not trust and "weights_only" in str(exc):
            hint += ("; a checkpoint written before the safe format (pickled numpy) resumes with --trust-checkpoint "
                     "if you made this run yourself")
        raise ValueError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {str(exc)[:200]}){hint}; "
                         "the run directory is left as it is") from None
    if not isinstance(data, dict) or not {"state", "machines", "task_learners"} <= set(data):
        raise ValueError(f"{path}: not an rcgrasp checkpoint (keys {sorted(data) if isinstance(data, dict) else type(data).__name__})")
    return data
