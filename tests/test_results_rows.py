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


def test_a_config_file_replaces_the_preset_and_names_the_rows(tmp_path):
    """`--config`: a preset with a lever to measure runs under the benchmark like a preset."""
    import json

    from orchestrator.config import OrchestratorConfig

    data = json.loads(OrchestratorConfig.preset_config("goal").to_json())
    data["preset"] = "goal+precision"
    data["tasks"][1]["schedules"].append({"when": "success_rate", "at": 0.8, "thresholds": {"grasp_distance": 0.006}})
    path = tmp_path / "goal_precision.json"
    path.write_text(json.dumps(data))
    config = sample_efficiency.preset_config("goal", "fused", "pose63", 3, path)
    assert config.preset == "goal+precision" and config.train.policy_variant == "pose63" and config.train.seed == 3
    assert config.plan(2).schedules[-1].thresholds == {"grasp_distance": 0.006}
    assert sample_efficiency.preset_config("goal", "fused", None, None).plan(2).schedules[-1].thresholds == {}
