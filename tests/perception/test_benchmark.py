"""`rcgrasp bench perception` runs end to end and writes the keys the README quotes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_the_perception_benchmark_writes_its_result(tmp_path):
    out = tmp_path / "perception.json"
    done = subprocess.run([sys.executable, "-m", "orchestrator", "bench", "perception", "--scenes", "3", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(out.read_text())
    assert {"median_trans_mm", "median_rot_deg", "failure_rate", "ms_per_estimate"} <= result.keys()
    assert set(result["methods"]) == {"ours", "ours_two_cameras", "ours_two_cameras_tracked", "ours_no_segmentation",
                                      "ours_two_cameras_no_segmentation", "open3d_reference", "open3d_upright"}
    assert result["methods"]["ours_two_cameras_tracked"]["scenes"] == 3 and result["move_m"] == 0.01
    assert result["methods"]["ours"]["scenes"] == 3 and 0.0 <= result["failure_rate"] <= 1.0
    assert "open3d reference / ours" in done.stdout and "tracked after a 1 cm move" in done.stdout
