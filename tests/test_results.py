"""Results files: written whole or not at all, and a broken one named rather than overwritten."""

from __future__ import annotations

from pathlib import Path

import pytest

from ms_rcgrasp.results import read_results, write_results


def test_rows_round_trip_and_a_missing_file_is_no_rows(tmp_path):
    path = tmp_path / "results" / "rows.json"
    assert read_results(path) == {}
    write_results(path, {"rows": {"fused-seed0": {"commit": "abc1234"}}})
    assert read_results(path) == {"rows": {"fused-seed0": {"commit": "abc1234"}}}
    assert [p.name for p in path.parent.iterdir()] == ["rows.json"]  # no temporary file left beside it


def test_a_write_cut_short_keeps_the_earlier_rows(tmp_path, monkeypatch):
    path = tmp_path / "rows.json"
    write_results(path, {"rows": {"a": 1}})
    real_write = Path.write_text

    def disk_full(self, text, *args, **kwargs):  # half the text reaches the disk, then the write fails
        real_write(self, text[: len(text) // 2])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_text", disk_full)
    with pytest.raises(OSError):
        write_results(path, {"rows": {"a": 1, "b": 2}})
    monkeypatch.undo()
    assert read_results(path) == {"rows": {"a": 1}}


@pytest.mark.parametrize("text, problem", [('{"rows": {"a": ', "not a results file"), ("[1, 2]", "JSON object")])
def test_a_truncated_or_foreign_file_is_named_and_left_alone(tmp_path, text, problem):
    path = tmp_path / "rows.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=problem) as error:
        read_results(path)
    assert str(path) in str(error.value) and path.read_text() == text
