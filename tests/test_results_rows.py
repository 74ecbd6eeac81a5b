"""The sample-efficiency benchmark refuses results rows that do not say what produced them."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    "sample_efficiency", Path(__file__).resolve().parents[1] / "benchmarks" / "sample_efficiency.py")
sample_efficiency = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sample_efficiency)


def _row(**changes) -> dict:
    row = dict(experiment="fused", policy_variant="pose63+rel", learned=True, seed=0, demos={"folder": "d"},
               commit="abc1234", env_steps=1_500_000, evaluation={"success_rate": 0.9}, test={"success_rate": 0.85})
    return {**row, **changes}


def test_a_complete_row_passes():
    assert sample_efficiency.check_row("fused", _row())["policy_variant"] == "pose63+rel"


def test_a_row_without_a_variant_is_rejected():
    row = _row()
    del row["policy_variant"]
    with pytest.raises(ValueError, match=r"lacks \['policy_variant'\]"):
        sample_efficiency.check_row("fused", row)


def test_a_residual_row_cannot_call_itself_learned():
    with pytest.raises(ValueError, match="contradicts"):
        sample_efficiency.check_row("fused", _row(policy_variant="residual", learned=True))
    with pytest.raises(ValueError, match="unknown policy variant"):
        sample_efficiency.check_row("fused", _row(policy_variant="plain"))


def test_a_row_without_its_seed_or_test_evaluation_is_rejected():
    with pytest.raises(ValueError, match="seed"):
        sample_efficiency.check_row("fused", _row(seed=None))
    with pytest.raises(ValueError, match="test"):
        sample_efficiency.check_row("fused", _row(test=None))
