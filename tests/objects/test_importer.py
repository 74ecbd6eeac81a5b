"""`rcgrasp object import`: a user's mesh becomes a cup folder every env takes as `cup=DIR`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import trimesh

import ms_rcgrasp  # noqa: F401  (registers the envs)
from ms_rcgrasp.objects.cup import load_cup_spec
from ms_rcgrasp.objects.importer import ImportRequest, _decompose, import_object
from ms_rcgrasp.scripted import IKExpert

TILTED = (-0.866, 0.0, -0.5)  # the default cup's approach: from the robot's side, 30 deg down


@pytest.fixture
def plate(tmp_path) -> Path:
    """A 12 mm plate standing on its 70 mm edge: the fingers close across it near its +x end."""
    path = tmp_path / "plate.glb"
    trimesh.creation.box((0.07, 0.012, 0.09)).export(path)
    return path


def test_an_imported_object_stands_in_the_cup_frame_with_its_grasp(plate, tmp_path):
    data = import_object(ImportRequest(plate, (0.027, 0.0, 0.01), TILTED, tmp_path / "cup", mass=0.15))
    spec = load_cup_spec(tmp_path / "cup")
    assert spec.name == "cup" and spec.mass == pytest.approx(0.15) and spec.height == pytest.approx(0.09)
    assert np.allclose(spec.grasp_point, [0.027, 0.0, 0.055], atol=1e-6)  # moved with the mesh onto z = 0
    assert np.allclose(spec.approach_direction, np.array(TILTED) / np.linalg.norm(TILTED))
    assert np.allclose(spec.closing_axis, [0, 1, 0]) and spec.grasp_width == pytest.approx(0.012, abs=1e-5)
    assert data["density"] == pytest.approx(0.15 / (0.07 * 0.012 * 0.09))
    visual = trimesh.load(tmp_path / "cup" / "cup_visual.obj", force="mesh")
    assert visual.bounds[0][2] == pytest.approx(0.0, abs=1e-7)


def test_coacd_splits_what_is_not_convex():
    ring = trimesh.creation.torus(major_radius=0.03, minor_radius=0.008, major_sections=24, minor_sections=12)
    hulls = _decompose(ring, 0.05)
    assert len(hulls) > 4 and all(h.is_convex for h in hulls)
    assert sum(h.volume for h in hulls) == pytest.approx(ring.volume, rel=0.1)


@pytest.mark.parametrize("change, message", [
    (dict(grasp_point=(0.0, 0.1, 0.0)), "lies 94.0 mm off the object's surface"),
    (dict(closing_axis=(1.0, 0.0, 0.0)), "must be perpendicular"),
    (dict(grasp_direction=(0.0, 0.0, 0.0)), "not all zero"),
    (dict(mass=0.1, density=500.0), "not both"),
    (dict(scale=0.0), "must be positive"),
    (dict(grasp_direction=(0.0, 0.0, -1.0)), "vertical grasp direction needs --closing-axis"),
])
def test_a_grasp_that_cannot_be_is_named_and_nothing_is_written(plate, tmp_path, change, message):
    request = {**dict(mesh=plate, grasp_point=(0.027, 0.0, 0.01), grasp_direction=TILTED, out=tmp_path / "cup"), **change}
    with pytest.raises(ValueError, match=message):
        import_object(ImportRequest(**request))
    assert not (tmp_path / "cup").exists()


def test_meshes_the_tasks_cannot_use_are_named(tmp_path):
    open_box = trimesh.creation.box((0.05, 0.05, 0.05))
    open_box.update_faces(np.arange(len(open_box.faces)) > 1)  # one side open
    open_box.export(tmp_path / "open.stl")
    with pytest.raises(ValueError, match="not watertight"):
        import_object(ImportRequest(tmp_path / "open.stl", (0, 0, 0), TILTED, tmp_path / "a"))
    trimesh.creation.box((0.1, 0.1, 0.1)).export(tmp_path / "wide.ply")
    with pytest.raises(ValueError, match="100 mm wide along the closing axis"):
        import_object(ImportRequest(tmp_path / "wide.ply", (0, 0, 0), TILTED, tmp_path / "b"))
    (tmp_path / "notes.txt").write_text("not a mesh")
    with pytest.raises(ValueError, match="not a mesh format"):
        import_object(ImportRequest(tmp_path / "notes.txt", (0, 0, 0), TILTED, tmp_path / "c"))


def _box_handled_mug(path: Path) -> Path:
    """A cylinder with a box handle (a 12 mm bar on two arms), one closed mesh per part."""
    body = trimesh.creation.cylinder(radius=0.035, height=0.09, sections=32)
    body.apply_translation((0, 0, 0.045))
    bar = trimesh.creation.box((0.012, 0.012, 0.06))
    bar.apply_translation((0.058, 0, 0.045))
    arms = [trimesh.creation.box((0.03, 0.012, 0.01)) for _ in range(2)]
    arms[0].apply_translation((0.045, 0, 0.07))
    arms[1].apply_translation((0.045, 0, 0.02))
    trimesh.util.concatenate([body, bar, *arms]).export(path)
    return path


@pytest.mark.slow
def test_the_command_writes_a_folder_the_env_and_the_expert_grasp(plate, tmp_path):
    mug, out = _box_handled_mug(tmp_path / "mug.obj"), tmp_path / "my_mug"
    done = subprocess.run([sys.executable, "-m", "orchestrator", "object", "import", str(mug), "--grasp-point",
                           "0.058", "0", "0.045", "--grasp-direction", *map(str, TILTED), "--mass", "0.3",
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    data = json.loads((out / "cup.json").read_text())
    assert f"use it as cup={out}" in done.stdout and data["mass"] == 0.3 and data["collision"]["parts"] > 1
    assert data["grasp"]["grasp_width"] == pytest.approx(0.012, abs=1e-4)  # the bar, not the body
    env = gym.make("RCGrasp-Grasp-v1", obs_mode="state", control_mode="pd_joint_vel", cup=str(out))
    try:
        _, info = env.reset(seed=5)
        expert = IKExpert(env.unwrapped)
        for _ in range(300):
            _, _, terminated, truncated, info = env.step(expert.act(int(info["next_task"])).numpy())
            if bool(terminated) or bool(truncated):
                break
        assert bool(info["success"])
    finally:
        env.close()
    bad = subprocess.run([sys.executable, "-m", "orchestrator", "object", "import", str(plate), "--grasp-point", "0",
                          "0.1", "0", "--grasp-direction", "1", "0", "0", "--out", str(tmp_path / "x")],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 1 and "off the object's surface" in bad.stderr
