"""A non-editable install of the wheel finds its assets and presets from any working directory."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

CHECK = """
import ms_rcgrasp, sys
from ms_rcgrasp.paths import ARM_URDF, CUP_DIR
assert ms_rcgrasp.__file__.startswith(sys.argv[1]), ms_rcgrasp.__file__
assert ARM_URDF.is_file() and (CUP_DIR / "cup_collision.obj").is_file() and (CUP_DIR / "cup.json").is_file()
import gymnasium as gym, mani_skill.envs
env = gym.make("Empty-v1", robot_uids="rcgrasp_arm", render_backend="cpu")
env.reset(seed=0)
import orchestrator, workers.rollout
from orchestrator.config import OrchestratorConfig
assert orchestrator.__file__.startswith(sys.argv[1]), orchestrator.__file__
assert [OrchestratorConfig.preset_config(name).preset for name in ("quick", "paper", "smoke")] == ["quick", "paper", "smoke"]
print("ok", env.action_space.shape)
"""


@pytest.mark.slow
def test_wheel_installs_and_finds_its_assets(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", str(ROOT),
                    "-w", str(wheels)], check=True, capture_output=True, timeout=300)
    (wheel,) = wheels.glob("ms_rcgrasp-*.whl")
    shipped = set(zipfile.ZipFile(wheel).namelist())
    modules = {str(p.relative_to(ROOT)) for top in ("ms_rcgrasp", "workers", "orchestrator") for p in (ROOT / top).rglob("*.py")}
    assets = {"ms_rcgrasp/" + str(p.relative_to(ROOT)) for p in (ROOT / "assets").rglob("*") if p.is_file()}
    assert modules - shipped == set(), "modules pyproject's package list leaves out of the wheel"
    assert assets and assets - shipped == set(), "top-level assets/ files missing from the wheel's ms_rcgrasp/assets"
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
                   check=True, capture_output=True, timeout=300)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target)}
    result = subprocess.run([sys.executable, "-c", CHECK, str(target)], cwd=elsewhere, env=env,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "ok (7,)" in result.stdout
