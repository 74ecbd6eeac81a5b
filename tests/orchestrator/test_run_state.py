"""The run's typed state: a checkpoint's dict round-trips, an old one migrates, a foreign one is named."""

from __future__ import annotations

import pytest
import torch

from orchestrator.run_state import BASELINE_PHASES, FUSED_PHASES, RUN_STATE_VERSION, Phase, RunState


def test_a_state_round_trips_through_a_weights_only_checkpoint(tmp_path):
    state = RunState(phase=Phase.TASK2, total_steps=4096, commits=["abc"], pools={"2": "pools/task2.npz", "3": None},
                     thresholds={"2": {"grasp_distance": 0.006}}, progress=[dict(phase=Phase.TASK1, success_rate=0.5)])
    torch.save(dict(state=state.to_dict()), tmp_path / "c.pt")
    stored = torch.load(tmp_path / "c.pt", weights_only=True)["state"]  # plain values only: enums went in as names
    assert stored["version"] == RUN_STATE_VERSION and stored["phase"] == "task2" and type(stored["phase"]) is str
    assert stored["progress"][0]["phase"] == "task1" and type(stored["progress"][0]["phase"]) is str
    back = RunState.from_dict(stored)
    assert back == state and back.phase is Phase.TASK2


def test_a_version_1_state_resumes_with_the_newer_keys_at_their_start_values():
    """The first orchestrator's checkpoints held a dict without `version` and without the keys added later."""
    old = dict(phase="whole", total_steps=200_000, launches=2, switches=[], notes=["n"], pools={}, reward_weights={},
               thresholds={}, demos="demos", evaluation=None, commits=["a", "b"], wall_s=600.0)
    state = RunState.from_dict(old)
    assert state.phase is Phase.WHOLE and state.total_steps == 200_000 and state.commits == ["a", "b"]
    assert state.progress == [] and state.whole_start_steps is None and state.whole_best is None


@pytest.mark.parametrize("data, message", [
    (dict(phase="task1", learning_rate=3e-4), "keys this version does not know: \\['learning_rate'\\]"),
    (dict(phase="task9"), "task9"),
    (dict(version=99), "version 99"),
])
def test_a_state_this_commit_cannot_read_is_named(data, message):
    with pytest.raises(ValueError, match=message):
        RunState.from_dict(data)


def test_phases_say_what_they_train():
    assert [p.tasks for p in FUSED_PHASES if p.trains] == [(1,), (2,), (3,), (1, 2, 3)]
    assert [p for p in BASELINE_PHASES if p.trains] == [Phase.BASELINE] and Phase.BASELINE.tasks == (1,)
    assert Phase.TASK3.task == 3 and Phase.WHOLE.task is None and not Phase.EVAL.trains
    assert f"{Phase.EVAL_BEFORE_WHOLE}" == "eval-before-whole" == Phase("eval-before-whole")
