"""Config files that extend a preset or another file: what merges, what replaces, what is an error."""

from __future__ import annotations

import json

import pytest

from orchestrator.config import OrchestratorConfig
from orchestrator.config_files import merged, read_config_file


def write(path, data) -> str:
    path.write_text(json.dumps(data))
    return str(path)


def test_objects_merge_key_by_key_and_other_values_replace():
    base = {"whole": {"env_steps": 1, "keep": "last"}, "tasks": [], "schedules": [1, 2], "workers": 2}
    assert merged(base, {"whole": {"keep": "best"}, "schedules": [3], "workers": None}) == {
        "whole": {"env_steps": 1, "keep": "best"}, "tasks": [], "schedules": [3], "workers": None}


def test_tasks_merge_by_their_task_number_in_the_bases_order():
    base = {"tasks": [{"task": 1, "max_env_steps": 10}, {"task": 2, "max_env_steps": 20, "step_penalty": -0.1}]}
    out = merged(base, {"tasks": [{"task": 2, "max_env_steps": 99}]})
    assert out["tasks"] == [{"task": 1, "max_env_steps": 10}, {"task": 2, "max_env_steps": 99, "step_penalty": -0.1}]
    assert base["tasks"][1]["max_env_steps"] == 20  # the base is not edited


def test_a_file_extending_a_preset_is_that_preset_but_for_what_it_says(tmp_path):
    path = write(tmp_path / "mine.json", {"extends": "quick", "preset": "mine", "tasks": [{"task": 3, "max_env_steps": 5000}]})
    mine, quick = OrchestratorConfig.load(path), OrchestratorConfig.preset_config("quick")
    assert mine.plan(3).max_env_steps == 5000 and mine.plan(3).step_penalty == quick.plan(3).step_penalty
    mine.preset, mine.tasks[2].max_env_steps = quick.preset, quick.tasks[2].max_env_steps
    assert mine == quick


def test_a_file_extends_a_file_beside_it_and_its_chain_resolves(tmp_path):
    """A file that names no preset is labelled by its chain: its runs never pass for the preset's."""
    write(tmp_path / "base.json", {"extends": "smoke", "eval_episodes": 7})
    path = write(tmp_path / "top.json", {"extends": "base.json", "demo_episodes": 3})
    config = OrchestratorConfig.load(path)
    assert (config.eval_episodes, config.demo_episodes, config.preset) == (7, 3, "smoke+base+top")


def test_a_run_keeps_the_resolved_config_not_the_chain(tmp_path):
    path = write(tmp_path / "mine.json", {"extends": "goal", "eval_episodes": 10})
    saved = json.loads(OrchestratorConfig.load(path).to_json())
    assert "extends" not in saved and saved["whole"]["keep"] == "best" and saved["eval_episodes"] == 10


def test_a_loop_of_extends_is_an_error_naming_it(tmp_path):
    write(tmp_path / "a.json", {"extends": "b.json"})
    write(tmp_path / "b.json", {"extends": "a.json"})
    with pytest.raises(ValueError, match="loop: a.json -> b.json -> a.json"):
        read_config_file(tmp_path / "a.json")


@pytest.mark.parametrize("data, message", [
    ({"extends": "no-such-preset"}, "neither a preset nor a file"),
    ({"extends": 3}, "extends names a preset or a JSON file"),
    ([1, 2], "holds a JSON object"),
    ({"extends": "quick", "tasks": [{"max_env_steps": 1}]}, "needs its task number"),
])
def test_a_bad_extends_is_a_clear_error(tmp_path, data, message):
    with pytest.raises(ValueError, match=message):
        read_config_file(write(tmp_path / "bad.json", data))


def test_a_truncated_file_is_an_error_naming_it(tmp_path):
    (tmp_path / "cut.json").write_text('{"extends": "quick", "whole": {')
    with pytest.raises(ValueError, match="cut.json: not a config file"):
        OrchestratorConfig.load(tmp_path / "cut.json")


def test_a_missing_file_is_an_error_naming_it(tmp_path):
    """`--config` given JSON text instead of a file's path, say."""
    with pytest.raises(ValueError, match=r'\{"extends": "quick"\}: cannot read the config file \(No such file'):
        OrchestratorConfig.load(tmp_path / '{"extends": "quick"}')
