"""Checkpoints: plain data that loads without running code, a backup kept, bad files named."""

from __future__ import annotations

import pickle
import random

import numpy as np
import pytest
import torch

from orchestrator import checkpoints


def _data(step: int) -> dict:
    return dict(state={"total_steps": step, "mean": np.float64(1.5), "window": [np.int64(3)]}, machines={1: {"points": [(1.0, 2.0)]}},
                task_learners={1: {"policy": {"w": torch.ones(2) * step}}}, rng=checkpoints.rng_state())


def test_a_checkpoint_round_trips_plain_and_restores_the_rngs(tmp_path):
    data = _data(1)
    data["state"] = checkpoints.plain(data["state"])
    checkpoints.save(tmp_path, data)
    expected = (torch.rand(3), np.random.rand(3), random.random())
    loaded = checkpoints.load(tmp_path)
    checkpoints.set_rng_state(loaded["rng"])
    again = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(expected[0], again[0]) and np.array_equal(expected[1], again[1]) and expected[2] == again[2]
    assert loaded["state"] == {"total_steps": 1, "mean": 1.5, "window": [3]} and type(loaded["state"]["mean"]) is float


def test_each_save_keeps_the_one_before_and_a_lone_backup_is_the_checkpoint(tmp_path):
    checkpoints.save(tmp_path, _data(1) | {"state": {"total_steps": 1}})
    checkpoints.save(tmp_path, _data(2) | {"state": {"total_steps": 2}})
    assert torch.load(tmp_path / checkpoints.BACKUP, weights_only=True)["state"]["total_steps"] == 1
    (tmp_path / checkpoints.CHECKPOINT).unlink()  # a kill between the two renames
    assert checkpoints.load(tmp_path)["state"]["total_steps"] == 1
    (tmp_path / "fresh").mkdir()
    assert checkpoints.load(tmp_path / "fresh") is None  # before the first checkpoint


def test_a_truncated_checkpoint_is_named_with_its_backup_and_left_alone(tmp_path):
    checkpoints.save(tmp_path, _data(1) | {"state": {"total_steps": 1}})
    checkpoints.save(tmp_path, _data(2) | {"state": {"total_steps": 2}})
    path = tmp_path / checkpoints.CHECKPOINT
    path.write_bytes(path.read_bytes()[:500])
    size = path.stat().st_size
    with pytest.raises(ValueError, match=r"not a readable checkpoint.*checkpoint\.prev\.pt"):
        checkpoints.load(tmp_path)
    assert path.stat().st_size == size and (tmp_path / checkpoints.BACKUP).is_file()


class _Boom:
    def __reduce__(self):
        return (print, ("this ran: a pickled checkpoint executed code",))


def test_a_checkpoint_that_would_run_code_is_refused_not_run(tmp_path, capsys):
    torch.save({"state": {}, "machines": {}, "task_learners": {}, "evil": _Boom()}, tmp_path / checkpoints.CHECKPOINT,
               pickle_module=pickle)
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        checkpoints.load(tmp_path)
    assert "this ran" not in capsys.readouterr().out


def test_a_foreign_file_is_not_a_checkpoint(tmp_path):
    torch.save({"weights": torch.zeros(2)}, tmp_path / checkpoints.CHECKPOINT)
    with pytest.raises(ValueError, match="not an rcgrasp checkpoint"):
        checkpoints.load(tmp_path)


def test_a_checkpoint_of_the_old_pickled_format_resumes_only_when_trusted(tmp_path):
    old = dict(state={"total_steps": 7}, machines={}, task_learners={},
               rng=dict(torch=torch.get_rng_state(), numpy=np.random.get_state(), python=random.getstate()))
    torch.save(old, tmp_path / checkpoints.CHECKPOINT)
    with pytest.raises(ValueError, match="--trust-checkpoint"):
        checkpoints.load(tmp_path)
    data = checkpoints.load(tmp_path, trust=True)
    expected = np.random.rand()
    checkpoints.set_rng_state(data["rng"])
    assert data["state"]["total_steps"] == 7 and np.random.rand() == expected
